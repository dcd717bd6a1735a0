"""A whole evaluation: sweeps, baselines, JSON, plots, report and a side-by-side video."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from vsynth.evaluate.protocol import Evaluator, Setting, best_setting, default_settings
from vsynth.evaluate.report import (
    baseline_ratios,
    plot_correlation,
    plot_rms,
    side_by_side,
    summary_line,
    targets,
    write_json,
    write_report,
)
from vsynth.synth import SynthesisOptions

__all__ = ["evaluate_corpus", "diagnostics", "fill_pixels", "rewrite_report", "CRITERION"]

log = logging.getLogger(__name__)

#: How the best setting is chosen: highest mean mouth-parameter correlation on held-out data.
CRITERION = "corr_mouth3_mean"


def diagnostics(base: SynthesisOptions) -> list[Setting]:
    """Extra rows that show what each change to the paper's synthesis buys (C = 1):
    ``*_still`` without the pose-conditioned offset (a still head at the pooled mean), and
    ``paper_*`` the paper's raw cut-and-join (no centring, no cross-fade, smoothing 2), and
    ``oracle_*`` unit selection that looks at the answer (the method's ceiling)."""
    out = [Setting(f"oracle_separate_C1_n{n}", "oracle",
                   replace(base, mode="separate", n_best=n, context=1)) for n in (1, 10)]
    for n in (3, 10):
        out.append(Setting(f"separate_C1_n{n}_still", "synth",
                           replace(base, mode="separate", n_best=n, context=1,
                                   pose_offset=False)))
        out.append(Setting(f"paper_separate_C1_n{n}", "synth",
                           replace(base, mode="separate", n_best=n, context=1, centre=False,
                                   overlap=0.0, smoothing=2.0, pose_offset=False)))
    return out


def _setting_from(row: dict) -> Setting:
    s = row["setting"]
    o = SynthesisOptions(mode=s["mode"], n_best=s["n"], context=s["context"],
                         decay=s["decay"], smoothing=s["smoothing"], centre=s["centre"],
                         overlap=s["overlap"], pose_offset=s["pose_offset"])
    return Setting(s["label"], s["kind"], o)


def evaluate_corpus(model, train, test, out_dir, ns: Sequence[int] = range(1, 11),
                    modes: Sequence[str] = ("shape", "separate", "combined"),
                    contexts: Sequence[int] = (0, 1, 2), pixel_every: int = 10,
                    loo: int = 0, base: SynthesisOptions | None = None,
                    extra: Sequence[Setting] = (), video: str | None = None,
                    criterion: str = CRITERION, notes: str = "",
                    context_ns: Sequence[int] | None = None) -> dict:
    """Run the held-out sweep (and, with ``loo`` > 0, a leave-one-out sweep over that many
    training sentences), write ``results.json``, the plots, ``report.md`` and a video.

    Returns the bench summary of the best setting (plus ``ratios``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = base or SynthesisOptions()
    settings = default_settings(ns, modes, contexts, base=base, context_ns=context_ns) \
        + diagnostics(base) \
        + list(extra)
    results, everything = {}, {"model_id": model.model_id, "train": [s.name for s in train],
                               "test": [s.name for s in test] if test else []}
    runs = []
    if test:
        runs.append(("heldout", Evaluator(model, train, test, pixel_every)))
    if loo:
        step = max(1, len(train) // loo)
        names = [s.name for s in train[::step][:loo]]
        runs.append(("loo", Evaluator(model, train, None, pixel_every, loo_names=names)))
    for name, ev in runs:
        t0 = time.perf_counter()

        def report(i, n, s, name=name, t0=t0):
            if i == n or i % 10 == 0:
                log.info("%s: %d/%d sentences (%.0f s)", name, i, n, time.perf_counter() - t0)
        res = ev.run(settings, report)
        res["seconds"] = time.perf_counter() - t0
        plots = {"corr": out / f"corr_{name}.png", "rms": out / f"rms_{name}.png"}
        plot_correlation(res, plots["corr"])
        plot_rms(res, plots["rms"])
        for c in contexts:
            if c != 1:
                plot_correlation(res, out / f"corr_{name}_C{c}.png", context=c)
        results[name] = (res, plots)
        everything[name] = res
    main_name = next(iter(results))
    main = results[main_name][0]
    best = best_setting(main, criterion)
    fill_pixels(runs[0][1], main, best)
    line = summary_line(main, best)
    line["ratios"] = baseline_ratios(main, best)
    line["targets"] = targets(main, best)
    everything["best"] = {"criterion": criterion, "protocol": main_name,
                          "setting": best["setting"], "summary": line}
    if video:
        ev = runs[0][1]
        sent = next((s for s, _ in ev.tests if s.name == video), ev.tests[0][0])
        excl = next(e for s, e in ev.tests if s.name == sent.name)
        syn = ev.synthetic_track(_setting_from(best), sent, excl)
        vpath = out / f"side_by_side_{sent.name}.mp4"
        side_by_side(vpath, model, sent.params, syn, ev.cb.fps)
        everything["video"] = str(vpath)
    write_json(out / "results.json", everything)
    write_report(out / "report.md", results, best, notes)
    return line


def fill_pixels(ev: Evaluator, result: dict, row: dict) -> None:
    """Give a row swept without pixel errors (C != 1) its pixel errors, in place."""
    if np.isfinite(row["summary"]["rms_pixels_face"]["mean"]) or not ev.pixel_every:
        return
    st = replace(_setting_from(row), pixels=True)
    again = ev.run([st])["settings"][0]
    for k in ("rms_pixels_face", "rms_pixels_mouth"):
        row["per_sentence"][k] = again["per_sentence"][k]
        row["summary"][k] = again["summary"][k]
    log.info("pixel errors added for %s", row["setting"]["label"])


def rewrite_report(out_dir, notes: str | None = None, criterion: str = CRITERION) -> dict:
    """Redraw the plots and rewrite ``report.md`` of a finished run from its results.json."""
    import json

    from vsynth.evaluate.report import _nan
    out = Path(out_dir)
    everything = json.loads((out / "results.json").read_text())
    results = {}
    for name in ("heldout", "loo"):
        if name in everything:
            res = everything[name]
            for r in res["settings"]:
                r["summary"] = _nan(r["summary"])
            plots = {"corr": out / f"corr_{name}.png", "rms": out / f"rms_{name}.png"}
            plot_correlation(res, plots["corr"])
            plot_rms(res, plots["rms"])
            results[name] = (res, plots)
    main = next(iter(results.values()))[0]
    best = best_setting(main, criterion)
    if notes is None:
        old = (out / "report.md").read_text().split("\n## ")[0].splitlines()[2:]
        notes = "\n".join(old)
    write_report(out / "report.md", results, best, notes)
    line = summary_line(main, best)
    line["ratios"], line["targets"] = baseline_ratios(main, best), targets(main, best)
    return line
