"""Statistics and report: Table 1's numbers, known-accuracy viewers, CSV and chart."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from turing_clips import sentence_clips

from vsynth.cli import EXIT_DATA, main
from vsynth.evaluate.turing import (
    AnswerStore,
    chi2_vs_chance,
    expected_accuracy,
    fleiss_kappa,
    simulate_viewers,
    summarise,
    wilson_interval,
    write_report,
    write_study,
)


def test_chi2_reproduces_table_1():
    # 12 viewers x 20 sequences = 240 judgements per mode; 71.67% correct = 172 of 240
    chi2, p = chi2_vs_chance(172, 240)
    assert chi2 == pytest.approx(45.067, abs=1e-3) and p < 0.001
    chi2, p = chi2_vs_chance(145, 240)  # 60.42%: the paper prints 10.4232
    assert chi2 == pytest.approx(10.417, abs=1e-3) and p < 0.01
    chi2, p = chi2_vs_chance(120, 240)
    assert chi2 == 0 and p == pytest.approx(1.0)
    assert all(math.isnan(x) for x in chi2_vs_chance(0, 0))


@pytest.mark.parametrize("k,n", [(172, 240), (0, 10), (10, 10), (3, 7)])
def test_wilson_interval_bounds_solve_the_score_equation(k, n):
    lo, hi = wilson_interval(k, n)
    z, phat = 1.959963984540054, k / n
    for p in (lo, hi):
        if 1e-9 < p < 1 - 1e-9:  # |phat - p| = z sqrt(p (1 - p) / n) at both bounds
            assert abs(phat - p) == pytest.approx(z * math.sqrt(p * (1 - p) / n), rel=1e-9)
    assert lo <= phat <= hi
    zz = z * z  # closed forms at the edges: k = 0 and k = n
    assert wilson_interval(0, 10) == pytest.approx((0.0, zz / (10 + zz)), abs=1e-12)
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + zz), 1.0), abs=1e-12)


def test_fleiss_kappa_textbook_example():
    # Fleiss (1971) as in most textbooks: 10 items, 14 raters, 5 categories, kappa 0.210
    counts = [[0, 0, 0, 0, 14], [0, 2, 6, 4, 2], [0, 0, 3, 5, 6], [0, 3, 9, 2, 0],
              [2, 2, 8, 1, 1], [7, 7, 0, 0, 0], [3, 2, 6, 3, 0], [2, 5, 3, 2, 2],
              [6, 5, 2, 1, 0], [0, 2, 2, 3, 7]]
    assert fleiss_kappa(np.array(counts)) == pytest.approx(0.2099, abs=1e-4)
    assert fleiss_kappa(np.array([[3, 0], [0, 3]])) == pytest.approx(1.0)


def _row(viewer, clip, real, mode, said_real):
    return {"viewer": viewer, "clip": clip, "real": real, "mode": mode,
            "answer": "real" if said_real else "synthetic", "correct": said_real == real,
            "watched": 1}


def test_summarise_counts_real_and_mode_clips():
    rows = [_row("a", "r1", True, None, True), _row("a", "x1", False, "shape", False),
            _row("a", "y1", False, "combined", True), _row("b", "r1", True, None, False),
            _row("b", "x1", False, "shape", False), _row("b", "y1", False, "combined", True)]
    s = summarise(rows, ["shape", "combined"])
    assert (s["modes"]["shape"]["n"], s["modes"]["shape"]["correct"]) == (4, 3)
    assert (s["modes"]["combined"]["n"], s["modes"]["combined"]["correct"]) == (4, 1)
    assert s["modes"]["shape"]["synthetic"]["pct"] == 100
    assert s["real"]["pct"] == 50
    assert s["viewers"]["a"]["pct"] == pytest.approx(200 / 3)
    assert s["viewers"]["b"]["modes"]["shape"] == 50
    # clip r1 split 1:1, x1 and y1 unanimous
    assert s["agreement"]["fleiss_kappa"] == pytest.approx(fleiss_kappa([[1, 1], [0, 2],
                                                                         [2, 0]]))


def test_simulated_viewers_are_recovered(tmp_path):
    """12 viewers x 10 sentences, known accuracies: the report's rows recover them."""
    study = write_study(tmp_path / "study", sentence_clips(10, eye_y=None), seed=2)
    acc, real = {"shape": 0.7167, "separate": 0.5292, "combined": 0.6042}, 0.6
    simulate_viewers(study, AnswerStore(study, synchronous="NORMAL"), 12, acc, real, seed=11)
    summary, text, paths = write_report(study.path)
    want = expected_accuracy(acc, real, study)
    for m, d in summary["modes"].items():
        assert d["n"] == 12 * 20 and d["n_viewers"] == 12
        assert d["ci_low"] <= want[m] <= d["ci_high"], m
        s = d["synthetic"]
        assert s["n"] == 120 and s["ci_low"] <= 100 * acc[m] <= s["ci_high"], m
        assert (d["chi2"], d["p"]) == pytest.approx(chi2_vs_chance(d["correct"], d["n"]))
    r = summary["real"]
    assert r["n"] == 120 and r["ci_low"] <= 60 <= r["ci_high"]
    assert summary["modes"]["shape"]["p"] < 0.001
    # the stored answers are exactly what the CSV says, and the report counts them
    rows = list(csv.DictReader(paths["csv"].open()))
    assert len(rows) == 12 * 40
    for m, d in summary["modes"].items():
        sel = [x for x in rows if x["kind"] == "real" or x["mode"] == m]
        assert d["correct"] == sum(int(x["correct"]) for x in sel)
    assert all((x["answer"] == "real") == (x["kind"] == "real") for x in rows
               if x["correct"] == "1")
    js = json.loads(paths["json"].read_text())
    assert js["modes"]["shape"]["n"] == 240
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "shape" in text and "Fleiss" in text
    # rerunning the simulation with the same seed is refused, not duplicated
    with pytest.raises(Exception, match="already exists"):
        simulate_viewers(study, AnswerStore(study), 1, acc, real, seed=11)


def test_cli_report_and_simulate(study, tmp_path, capsys, caplog):
    assert main(["turing", "report", str(study.path)]) == EXIT_DATA
    assert "no answers yet" in caplog.text
    AnswerStore(study).close()  # a database without answers reports zeros
    assert main(["turing", "report", str(study.path), "-o", str(tmp_path / "empty")]) == 0
    assert "0 answers" in capsys.readouterr().out
    assert main(["turing", "simulate", str(study.path), "--viewers", "3", "--accuracy",
                 "shape=1,separate=1,combined=1", "--real-accuracy", "1"]) == 0
    out = tmp_path / "rep"
    assert main(["turing", "report", str(study.path), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "100.00%" in text and "24 answers" in text
    assert {p.name for p in out.iterdir()} == {"report.txt", "report.json", "answers.csv",
                                              "report.png"}
