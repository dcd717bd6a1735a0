"""The report of a study: a table like the paper's Table 1, JSON, CSV of answers, a chart."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

from vsynth.errors import VsynthError
from vsynth.npzfile import atomic_write_bytes

from .stats import summarise
from .store import DB_NAME, AnswerStore
from .study import Study, load_study

__all__ = ["CSV_COLUMNS", "format_report", "answers_csv", "plot_report", "write_report"]

CSV_COLUMNS = ["viewer", "position", "clip", "sentence", "kind", "mode", "answer", "correct",
               "shown_at", "answered_at", "elapsed_ms", "replays", "watched"]


def _f(x: float, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _p(x: float, fmt: str) -> str:
    s = _f(x, fmt)
    return s if s == "-" else s + "%"


def format_report(summary: dict, study: Study) -> str:
    """The report as plain text."""
    lines = [f"Turing test, study {study.study_id}: {len(study.sentences)} sentences, "
             f"{len(study.order)} clips, {summary['n_viewers']} viewers, "
             f"{summary['n_answers']} answers",
             "",
             "Per mode: real clips + that mode's synthetic clips (as Table 1 of the paper)",
             f"{'mode':<12}{'n':>6}{'% correct':>11}{'95% CI':>17}{'chi2':>10}{'p':>11}"
             f"{'synth. detected':>18}"]
    for m, d in summary["modes"].items():
        s = d["synthetic"]
        lines.append(f"{m:<12}{d['n']:>6}{_p(d['pct'], '.2f'):>11}"
                     f"{'[' + _f(d['ci_low'], '.1f') + ', ' + _f(d['ci_high'], '.1f') + ']':>17}"
                     f"{_f(d['chi2'], '.4f'):>10}{_f(d['p'], '.3g'):>11}"
                     f"{_p(s['pct'], '.1f'):>11} of {s['n']}")
    r = summary["real"]
    lines += [f"{'real clips':<12}{r['n']:>6}{_p(r['pct'], '.2f'):>11}"
              f"{'[' + _f(r['ci_low'], '.1f') + ', ' + _f(r['ci_high'], '.1f') + ']':>17}"
              f"{_f(r['chi2'], '.4f'):>10}{_f(r['p'], '.3g'):>11}   (judged real)",
              "",
              "Per viewer: % correct overall and per mode"]
    modes = list(summary["modes"])
    lines.append(f"{'viewer':<18}{'n':>5}{'overall':>9}" + "".join(f"{m:>11}" for m in modes))
    for v, d in summary["viewers"].items():
        lines.append(f"{v[:16]:<18}{d['n']:>5}{_p(d['pct'], '.1f'):>9}"
                     + "".join(f"{_p(d['modes'][m], '.1f'):>11}" for m in modes))
    a = summary["agreement"]
    lines += ["",
              f"Consistency: viewer % correct mean {_f(a['viewer_pct_mean'], '.1f')}, "
              f"sd {_f(a['viewer_pct_sd'], '.1f')}; do viewers differ? chi2 "
              f"{_f(a['viewers_differ_chi2'], '.3f')}, p {_f(a['viewers_differ_p'], '.3g')}; "
              f"agreement across viewers (Fleiss' kappa) {_f(a['fleiss_kappa'], '.3f')}"]
    if summary["n_unwatched"]:
        lines.append(f"Note: {summary['n_unwatched']} answers were given to clips the "
                     "browser could not play to the end")
    return "\n".join(lines) + "\n"


def answers_csv(rows: list[dict]) -> str:
    """Raw answers as CSV text (one row per judgement)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**{k: r.get(k) for k in CSV_COLUMNS},
                    "kind": "real" if r["real"] else "synthetic",
                    "mode": r["mode"] or "", "correct": int(r["correct"])})
    return buf.getvalue()


def plot_report(summary: dict, path: str | os.PathLike) -> None:
    """Bar chart of % correct per mode with 95% intervals and the 50% chance line."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    modes = list(summary["modes"])
    fig = Figure(figsize=(max(4.0, 1.6 * len(modes) + 1.5), 3.6), dpi=100)
    ax = fig.add_subplot()
    pct = [summary["modes"][m]["pct"] for m in modes]
    lo = [p - summary["modes"][m]["ci_low"] for p, m in zip(pct, modes, strict=True)]
    hi = [summary["modes"][m]["ci_high"] - p for p, m in zip(pct, modes, strict=True)]
    bars = ax.bar(modes, pct, yerr=[lo, hi], capsize=6, color="#4c72b0")
    ax.axhline(50, color="k", ls="--", lw=1, label="chance")
    for b, m in zip(bars, modes, strict=True):
        d = summary["modes"][m]
        ax.annotate(f"{_f(d['pct'], '.1f')}%\nχ²={_f(d['chi2'], '.2f')}\np={_f(d['p'], '.2g')}",
                    (b.get_x() + b.get_width() / 2, 2), ha="center", va="bottom",
                    color="white", fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("% correct (real vs synthetic)")
    ax.set_title(f"Turing test: {summary['n_viewers']} viewers, {summary['n_answers']} answers",
                 fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def write_report(study_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None,
                 plot: bool = True) -> tuple[dict, str, dict[str, Path]]:
    """Compute and write a study's report.

    Writes ``report.txt``, ``report.json``, ``answers.csv`` and ``report.png`` into
    ``out_dir`` (default ``<study>/report``).

    Returns
    -------
    summary : dict
        See :func:`~vsynth.evaluate.turing.stats.summarise`.
    text : str
    paths : dict of str to Path
    """
    study = load_study(study_dir)
    if not (study.path / DB_NAME).is_file():
        raise VsynthError(f"{study.path / DB_NAME}: no answers yet (run 'vsynth turing serve')")
    rows = AnswerStore(study).answers()
    summary = summarise(rows, study.modes)
    text = format_report(summary, study)
    out = Path(out_dir) if out_dir is not None else study.path / "report"
    paths = {"text": out / "report.txt", "json": out / "report.json",
             "csv": out / "answers.csv"}
    atomic_write_bytes(paths["text"], text.encode())
    atomic_write_bytes(paths["json"], json.dumps(_jsonable(summary), indent=1).encode())
    atomic_write_bytes(paths["csv"], answers_csv(rows).encode())
    if plot and summary["modes"]:
        paths["png"] = out / "report.png"
        plot_report(summary, paths["png"])
    return summary, text, paths


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, float) and math.isnan(x):
        return None
    return x
