"""Outputs of an evaluation: the JSON of every number, Fig. 3/4-style plots, a Markdown
report, and side-by-side videos (real model-encoded track | synthetic)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from vsynth.evaluate.protocol import TIE
from vsynth.npzfile import atomic_path, atomic_write_bytes
from vsynth.synth.learned import LearnedConfig
from vsynth.video import write_video

__all__ = ["targets", "TARGETS", "write_json", "plot_correlation", "plot_rms", "plot_lips",
           "plot_learned_validation", "write_report", "side_by_side", "baseline_ratios",
           "summary_line"]

_MODES = ("shape", "separate", "combined")
_BASELINES = ("baseline_phone_mean", "baseline_nearest", "baseline_dominance",
              "baseline_phone_mean_pose")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON, atomically (NaN written as null)."""
    def clean(x):
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x
    atomic_write_bytes(path, json.dumps(clean(obj), indent=1, default=_json_default).encode())


def _rows(result: dict, mode: str, context: int) -> list[dict]:
    rows = [r for r in result["settings"] if r["setting"]["kind"] == "synth"
            and r["setting"]["mode"] == mode and r["setting"]["context"] == context
            and r["setting"]["label"] == f"{mode}_C{context}_n{r['setting']['n']}"]
    return sorted(rows, key=lambda r: r["setting"]["n"])


def _baseline(result: dict, label: str) -> dict | None:
    for r in result["settings"]:
        if r["setting"]["label"] == label:
            return r
    return None


def _savefig(fig, path) -> None:
    tmp, final = atomic_path(path, ".png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    os.replace(tmp, final)


def plot_correlation(result: dict, path, context: int = 1) -> None:
    """Fig. 3 style: mean correlation vs n, per parameter, one panel row per parameter
    group (full-face shape 1-5, appearance 1-5, mouth 1-3), one column per mode."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    groups = [("shape", 5, "full-face shape"), ("app", 5, "appearance"), ("mouth", 3, "mouth")]
    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True, sharey=True)
    for j, mode in enumerate(_MODES):
        rows = _rows(result, mode, context)
        if not rows:
            continue
        n = [r["setting"]["n"] for r in rows]
        for i, (g, k, title) in enumerate(groups):
            ax = axes[i, j]
            for p in range(1, k + 1):
                ax.plot(n, [r["summary"][f"corr_{g}{p}"]["mean"] for r in rows], "o-", ms=3,
                        label=f"{p}")
            key = f"corr_{g}{k}_mean"
            mean = [r["summary"][key]["mean"] for r in rows]
            lo = [r["summary"][key]["lo"] for r in rows]
            hi = [r["summary"][key]["hi"] for r in rows]
            ax.plot(n, mean, "k-", lw=2.5, label="mean")
            ax.fill_between(n, lo, hi, color="k", alpha=0.12)
            for lab, col, name in (("baseline_phone_mean", "r", "phone mean"),
                                   ("learned", "g", "learned")):
                b = _baseline(result, lab)
                if b:
                    ax.axhline(b["summary"][key]["mean"], color=col, ls="--", lw=1.2,
                               label=name)
            ax.set_title(f"{title} — {mode}", fontsize=10)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel("correlation")
            if i == 2:
                ax.set_xlabel("n (examples blended)")
    for ax in (axes[0, :], axes[2, :]):
        for a in ax:
            if a.lines:
                a.legend(fontsize=7, ncol=2)
                break
    fig.suptitle(f"Correlation of real and synthetic trajectories ({result['protocol']}, "
                 f"{len(result['sentences'])} sentences, C = {context}; band: 95% CI of mean)")
    _savefig(fig, path)
    plt.close(fig)


def plot_rms(result: dict, path, context: int = 1) -> None:
    """Fig. 4 style: RMS landmark (face, mouth) and pixel (face, mouth) error vs n."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    styles = {"shape": ":", "separate": "-", "combined": "--"}
    for mode in _MODES:
        rows = _rows(result, mode, context)
        if not rows:
            continue
        n = [r["setting"]["n"] for r in rows]
        for ax, keys in ((axes[0], (("rms_landmarks_face_px", "*", "face"),
                                    ("rms_landmarks_mouth_px", "+", "mouth"))),
                         (axes[1], (("rms_pixels_face", "o", "face"),
                                    ("rms_pixels_mouth", "s", "mouth")))):
            for key, marker, what in keys:
                ax.plot(n, [r["summary"][key]["mean"] for r in rows], styles[mode],
                        marker=marker, ms=5, label=f"{what}, {mode}")
    for lab, col in (("baseline_phone_mean", "r"), ("baseline_dominance", "m")):
        b = _baseline(result, lab)
        if b:
            for ax, key in ((axes[0], "rms_landmarks_mouth_px"), (axes[1], "rms_pixels_mouth")):
                ax.axhline(b["summary"][key]["mean"], color=col, ls="-.", lw=1,
                           label=f"mouth, {lab[9:]}")
    axes[0].set_ylabel("RMS landmark error (pixels)")
    axes[1].set_ylabel("RMS pixel error (0-255)")
    for ax in axes:
        ax.set_xlabel("n (examples blended)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"RMS errors ({result['protocol']}, {len(result['sentences'])} sentences, "
                 f"C = {context})")
    _savefig(fig, path)
    plt.close(fig)


def baseline_ratios(result: dict, row: dict) -> dict:
    """Our error / each baseline's error (and the baselines' correlations) for one row."""
    out = {}
    for lab in _BASELINES:
        b = _baseline(result, lab)
        if b is None:
            continue
        d = {}
        for key in ("rms_landmarks_face_px", "rms_landmarks_mouth_px", "rms_pixels_face",
                    "rms_pixels_mouth"):
            bv, v = b["summary"][key]["mean"], row["summary"][key]["mean"]
            d[key] = float(v / bv) if bv and np.isfinite(bv) and np.isfinite(v) else None
        for key in ("corr_mouth3_mean", "corr_shape5_mean", "corr_app5_mean"):
            d[f"{key}_baseline"] = b["summary"][key]["mean"]
        out[lab] = d
    return out


def summary_line(result: dict, row: dict, unit_row: dict, ms_per_3s: float) -> dict:
    """The bench's one-line JSON object: the default mode's held-out figures beside the
    paper's unit selection (its validation-chosen setting) and the like-for-like baseline."""
    s = row["summary"]
    pose = _baseline(result, "baseline_phone_mean_pose")
    setting = row["setting"]
    return {"sentences": len(result["sentences"]),
            "mode": setting["mode"],
            "corr_mouth3_mean": s["corr_mouth3_mean"]["mean"],
            "corr_shape5_mean": s["corr_shape5_mean"]["mean"],
            "rms_landmarks_mouth_px": s["rms_landmarks_mouth_px"]["mean"],
            "baseline_phone_mean_pose_rms_landmarks_mouth_px":
                pose["summary"]["rms_landmarks_mouth_px"]["mean"] if pose else None,
            "unit_selection_corr_mouth3_mean": unit_row["summary"]["corr_mouth3_mean"]["mean"],
            "mouth_amplitude_ratio": s["mouth_amplitude_ratio"]["mean"],
            "bilabial_gap_ratio": s["bilabial_gap_ratio"]["mean"],
            "av_lag_ms": s["av_lag_ms"]["mean"],
            "ms_per_3s_sentence": ms_per_3s,
            "unit_selection_setting": unit_row["setting"]["label"]}


#: The issue's targets on held-out sentences: (name, test of the bench line).
TARGETS = (
    ("corr_mouth3_mean >= 0.85", lambda v: v["corr_mouth3_mean"] >= 0.85),
    ("corr_mouth3_mean >= unit_selection_corr_mouth3_mean + 0.05",
     lambda v: v["corr_mouth3_mean"] >= v["unit_selection_corr_mouth3_mean"] + 0.05),
    ("corr_shape5_mean >= 0.60", lambda v: v["corr_shape5_mean"] >= 0.60),
    ("rms_landmarks_mouth_px <= 0.8 x baseline_phone_mean_pose_rms_landmarks_mouth_px",
     lambda v: v["rms_landmarks_mouth_px"]
     <= 0.8 * v["baseline_phone_mean_pose_rms_landmarks_mouth_px"]),
    ("0.9 <= mouth_amplitude_ratio <= 1.1", lambda v: 0.9 <= v["mouth_amplitude_ratio"] <= 1.1),
    ("bilabial_gap_ratio <= 1.2", lambda v: v["bilabial_gap_ratio"] <= 1.2),
    ("abs(av_lag_ms) <= 20", lambda v: abs(v["av_lag_ms"]) <= 20),
    ("ms_per_3s_sentence <= 50", lambda v: v["ms_per_3s_sentence"] <= 50),
    # issue 28: the audio-driven mode, speech frames only, the machine Turing test
    ("audio_corr_mouth3_mean >= 0.80", lambda v: v["audio_corr_mouth3_mean"] >= 0.80),
    ("audio_corr_mouth3_speech >= corr_mouth3_speech + 0.05",
     lambda v: v["audio_corr_mouth3_speech"] >= v["corr_mouth3_speech"] + 0.05),
    ("corr_mouth3_speech >= unit_selection_corr_mouth3_speech + 0.03",
     lambda v: v["corr_mouth3_speech"] >= v["unit_selection_corr_mouth3_speech"] + 0.03),
    ("discriminator_acc_audio <= 0.65", lambda v: v["discriminator_acc_audio"] <= 0.65),
    ("discriminator_acc_text <= 0.70", lambda v: v["discriminator_acc_text"] <= 0.70),
    ("abs(audio_av_lag_ms) <= 20", lambda v: abs(v["audio_av_lag_ms"]) <= 20),
    ("audio_ms_per_3s_sentence <= 100", lambda v: v["audio_ms_per_3s_sentence"] <= 100),
)


def targets(line: dict) -> list[dict]:
    """Each target with whether the bench line meets it."""
    out = []
    for name, test in TARGETS:
        try:
            ok = bool(test(line))
        except (TypeError, KeyError):
            ok = False
        out.append({"target": name, "met": ok})
    return out


def _fmt(x, d=3):
    return "—" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


def _ci(s: dict, d=3) -> str:
    if not np.isfinite(s["mean"]):
        return "—"
    return f"{s['mean']:.{d}f} [{s['lo']:.{d}f}, {s['hi']:.{d}f}]"


def _nan(x):
    """JSON null back to NaN, recursively."""
    if x is None:
        return float("nan")
    if isinstance(x, dict):
        return {k: _nan(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan(v) for v in x]
    return x


_COLS = [("corr_mouth3_mean", "mouth-3 mean r"), ("corr_mouth1", "m1 r"),
         ("corr_mouth2", "m2 r"), ("corr_mouth3", "m3 r"),
         ("corr_shape5_mean", "shape-5 r"), ("corr_app5_mean", "app-5 r"),
         ("rms_landmarks_mouth_px", "lm mouth px"), ("rms_pixels_mouth", "pix mouth"),
         ("mouth_amplitude_ratio", "amplitude ratio"), ("bilabial_gap_ratio", "bilabial gap ratio"),
         ("av_lag_ms", "lag ms")]
_KEY_ROWS = ("learned", "blend", "baseline_phone_mean_pose", "baseline_phone_mean",
             "oracle_separate_C1_n10")


def _table(rows: list[dict], cols=_COLS) -> list[str]:
    out = ["| setting | " + " | ".join(h for _, h in cols) + " |", "|---|" + "---|" * len(cols)]
    for r in rows:
        s = r["summary"]
        out.append(f"| {r['setting']['label']} | " + " | ".join(
            _fmt(s[k]["mean"]) if isinstance(s.get(k), dict) else _fmt(s.get(k)) for k, _ in cols)
            + " |")
    return out


def write_report(path, everything: dict, plots: dict, notes: str = "") -> None:
    """A Markdown report of a run (:func:`vsynth.evaluate.run.evaluate_corpus`'s
    ``results.json`` content): what validation chose and why, the held-out table, the key
    rows with 95 % intervals, the targets, the repeatability ceiling, the contact sheets
    and the timing.

    ``plots`` maps a name to a PNG path (embedded by file name, relative to the report).
    """
    lines = (["# vsynth objective evaluation", "", notes, ""] + _validation_section(
        everything["validation"], plots) + _heldout_section(everything, plots)
        + _targets_section(everything) + _machine_section(everything)
        + _ceiling_section(everything.get("repeatability", {}))
        + _sheets_section(plots) + _timing_section(everything.get("timing", {})) + [""])
    atomic_write_bytes(path, "\n".join(lines).encode())


def _images(plots: dict, names) -> list[str]:
    return [x for n in names if n in plots for x in (f"![{n}]({Path(plots[n]).name})", "")]


def _validation_section(val: dict, plots: dict) -> list[str]:
    us, le = val["unit_selection"], val["learned"]
    blend = val.get("blend", {})
    cv = blend.get("cv", {})
    lines = ["## Chosen on validation (the test sentences never enter)", "",
             f"The {len(val['fit']) + len(val['validation'])} training sentences were split "
             f"into {len(val['fit'])} fit and {len(val['validation'])} validation sentences "
             f"(every 5th by name). With a codebook and models built from the fit sentences "
             f"only, every setting was scored on the validation sentences by "
             f"`{val['criterion']}`:", "",
             f"- unit selection: `{us['label']}` ({_fmt(us.get('score'))}) of the sweep over "
             f"mode x n x C and its smoothing (the synthesiser's default setting is kept "
             f"unless another beats it by more than {TIE});",
             f"- learned model: `{le['label']}` ({_fmt(le['score'])} after its post-settings); "
             "its take-mean model "
             + ("none (the codebook's pose-conditioned mean)" if le.get("offset_ridge") is None
                else f"ridge {le['offset_ridge']:g}") + ", by the mouth landmark error; output "
             f"gain {le['gain']:.2f} and closure strength {le['closure_strength']:.2f}, "
             "chosen to bring the amplitude and bilabial gap ratios closest to 1;",
             f"- blend of the two: the learned model's share "
             f"{_fmt(blend.get('weight'))} ({_fmt(blend.get('score'))} over all "
             f"{cv.get('folds')} folds of the split, each sentence validating once and the "
             f"learned model trained again on each fold's fit sentences);",
             f"- default mode (what `vsynth say` uses): **{val['default_mode']}** — of unit "
             f"selection ({_fmt(cv.get('unit_selection'))} over the folds), the learned model "
             f"({_fmt(cv.get('learned'))}) and the blend, in that order, each replaces the one "
             f"before when it beats it by more than {TIE}.", ""]
    vrows = [r for r in val["rows"]
             if r["kind"] in ("synth", "synth_smoothing", "phone_mean", "dominance")]
    vrows = sorted(vrows, key=lambda r: -np.nan_to_num(
        r["summary"]["corr_mouth3_mean"]["mean"], nan=-9))
    lrows = [r for r in val["rows"] if r["kind"] == "learned"]
    vcols = [(k, h) for k, h in _COLS if k not in ("corr_app5_mean", "rms_pixels_mouth")]
    for title, rows in (("Unit selection and baselines on validation (best first, top 12)",
                         vrows[:12]), ("Learned models on validation (every checkpoint)",
                                       lrows)):
        lines += [f"### {title}", ""] + _table([{"setting": {"label": r["label"]},
                                                 "summary": r["summary"]} for r in rows],
                                                vcols) + [""]
    return lines + _images(plots, ("validation", "learned_validation"))


def _heldout_section(everything: dict, plots: dict) -> list[str]:
    res, us = everything["heldout"], everything["validation"]["unit_selection"]
    lines = [f"## Held-out test: {len(res['sentences'])} sentences never in the codebook or "
             f"the training of any model (codebook of {res['n_codebook_sentences']})", ""]
    lines += _images(plots, ("corr", "rms", "lips"))
    keys = [r for r in res["settings"] if r["setting"]["label"] in _KEY_ROWS
            or r["setting"]["label"] == us["label"]]
    ci_cols = [("corr_mouth3_mean", "mouth-3 mean r"), ("corr_shape5_mean", "shape-5 r"),
               ("rms_landmarks_mouth_px", "lm mouth px"),
               ("rms_landmarks_mouth_px_take", "lm mouth px, take's own mean (oracle)"),
               ("mouth_amplitude_ratio", "amplitude ratio"),
               ("bilabial_gap_ratio", "bilabial gap ratio"), ("av_lag_ms", "lag ms")]
    lines += ["### Key rows, mean [95 % interval] over sentences", "",
              "| setting | " + " | ".join(h for _, h in ci_cols) + " |",
              "|---|" + "---|" * len(ci_cols)]
    for r in keys:
        lines.append(f"| {r['setting']['label']} | " + " | ".join(
            _ci(r["summary"][k], 1 if k == "av_lag_ms" else 3) for k, _ in ci_cols) + " |")
    return lines + ["", "### Every row (rows other than the two chosen ones are diagnostics: "
                    "nothing is chosen from them)", ""] + _table(res["settings"]) + [""]


def _machine_section(everything: dict) -> list[str]:
    """Speech-only key rows, the machine Turing test and the within-take bound."""
    res = everything["heldout"]
    lines = ["## Speech frames only (inside phones that are not pauses)", "",
             "| setting | mouth-3 r | mouth-3 r, speech | lm mouth px, speech | amplitude, "
             "speech |", "|---|---|---|---|---|"]
    for r in res["settings"]:
        lab = r["setting"]["label"]
        if lab in _KEY_ROWS or lab.startswith("audio") or lab.endswith("_raw") \
                or lab == everything["validation"]["unit_selection"]["label"]:
            s = r["summary"]
            lines.append(f"| {lab} | {_ci(s['corr_mouth3_mean'])} | "
                         f"{_ci(s.get('corr_mouth3_mean_speech', _NAN))} | "
                         f"{_ci(s.get('rms_landmarks_mouth_px_speech', _NAN))} | "
                         f"{_ci(s.get('mouth_amplitude_ratio_speech', _NAN))} |")
    lines += ["", "`*_raw` rows: the learned models before any output gain or lip-closure "
              "rule (gain 1, no closure), so their amplitude and bilabial ratios are not met "
              "by construction.", ""]
    tm = everything.get("turing_machine") or {}
    if tm:
        lines += ["## Machine Turing test (1 s windows of mouth parameters and their first "
                  "and second differences; trained on validation, tested held-out; 0.5 is "
                  "chance)", "", "| mode | logistic | MLP 64 | best |", "|---|---|---|---|"]
        for mode, r in tm.items():
            lines.append(f"| {mode} | {_ci(r['logistic']['accuracy'])} | "
                         f"{_ci(r['mlp64']['accuracy'])} | {r['best']['classifier']} |")
        lines.append("")
    wts = everything.get("within_take") or {}
    if wts:
        lines += ["## Within-take bound", "",
                  "Each held-out take's track against a second track of the same take: "
                  "mouth-3 agreement r and the bound sqrt(r), mean [95 % interval] over "
                  "takes. The other fitter shares the appearance model's own errors (so "
                  "its bound sees fitting noise only); dlib's landmarks share none but are "
                  "noisier (so its sqrt(r) falls below the true bound). The cross-take "
                  "repeatability below is a reference figure, not a bound.", "",
                  "| second track | takes | r | r, speech | bound | bound, speech |",
                  "|---|---|---|---|---|---|"]
        for k, wt in wts.items():
            lines.append(f"| {k} | {wt['takes']} | {_ci(wt['agreement'])} | "
                         f"{_ci(wt['agreement_speech'])} | {_ci(wt['bound'])} | "
                         f"{_ci(wt['bound_speech'])} |")
        lines.append("")
    return lines


_NAN = {"mean": float("nan"), "lo": float("nan"), "hi": float("nan"), "n": 0}


def _targets_section(everything: dict) -> list[str]:
    line, res = everything["line"], everything["heldout"]
    lines = ["## Bench line and targets", "", "```", json.dumps(line), "```", "",
             "| target | met |", "|---|---|"]
    lines += [f"| {t['target']} | {'yes' if t['met'] else 'no'} |" for t in targets(line)]
    lines += ["", "Baseline ratios of the default mode (our error / baseline error):", "",
              "| baseline | lm face | lm mouth | pix face | pix mouth |", "|---|---|---|---|---|"]
    main = next(r for r in res["settings"] if r["setting"]["label"] == everything["default"])
    for lab, d in baseline_ratios(res, main).items():
        lines.append(f"| {lab} | " + " | ".join(_fmt(d[k]) for k in (
            "rms_landmarks_face_px", "rms_landmarks_mouth_px", "rms_pixels_face",
            "rms_pixels_mouth")) + " |")
    return lines


def _ceiling_section(rep: dict) -> list[str]:
    if not rep.get("pairs"):
        return []
    labs = [k for k in rep if isinstance(rep[k], list) and k not in ("take", "ceiling")]
    lines = ["", "## How repeatable is the real mouth? (the ceiling of phone-driven "
             "synthesis)", "",
             f"{rep['pairs']} pairs of a test sentence's three-word span and another training "
             "take of the same words (same phones), the other take warped phone by phone onto "
             "the test take's timing; mouth-parameter correlation over the span's frames, and "
             "each chosen setting's over the same spans. If takes are a common trajectory plus "
             "independent variation, the common trajectory (the best a prediction from phones "
             "can do) scores about sqrt(take-to-take).", "",
             "| over the same spans | mouth-1 r | mouth-2 r | mouth-3 r | mean |",
             "|---|---|---|---|---|"]
    for lab, name in [("take", "another real take"), ("ceiling", "sqrt(take-to-take)")] \
            + [(k, k) for k in labs]:
        lines.append(f"| {name} | " + " | ".join(_fmt(v) for v in rep[lab])
                     + f" | {_fmt(rep[f'{lab}_mean'])} |")
    return lines


def _sheets_section(plots: dict) -> list[str]:
    sheets = [p for k, p in plots.items() if k.startswith("sheet_")]
    if not sheets:
        return []
    return ["", "## Contact sheets of mouths (held-out sentences)", "",
            "Columns: bilabial closures (the real track's smallest opening at each /p b m/) "
            "and the widest openings. Rows: the recorded video, the real track rendered "
            "through the model, then each synthetic track, all at the real head pose and "
            "composited into the recorded frame.", ""] + [
        f"![{Path(p).stem}]({Path(p).name})\n" for p in sheets]


def _timing_section(timing: dict) -> list[str]:
    if not timing:
        return []
    return ["", "## Synthesis time", "",
            "CPU time (`time.process_time`) of `Synthesiser.trajectory` for each test "
            "sentence, scaled to 3 s of speech; median over sentences:", ""] + [
        f"- {k}: {_fmt(v, 1)} ms" for k, v in timing.items()]


def plot_lips(result: dict, labels: Sequence[str], path) -> None:
    """The new mouth metrics of some rows, mean and 95 % interval: amplitude ratio,
    bilabial gap ratio (target bands shaded) and audio-visual lag."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for lab in labels for r in result["settings"] if r["setting"]["label"] == lab]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    spec = (("mouth_amplitude_ratio", "amplitude ratio (synthetic / real opening std)",
             (0.9, 1.1)), ("bilabial_gap_ratio", "bilabial gap ratio (at /p b m/)", (0, 1.2)),
            ("av_lag_ms", "audio-visual lag (ms; + = synthetic late)", (-20, 20)))
    y = np.arange(len(rows))
    for ax, (key, title, band) in zip(axes, spec, strict=True):
        m = np.array([r["summary"][key]["mean"] for r in rows], np.float64)
        lo = np.array([r["summary"][key]["lo"] for r in rows], np.float64)
        hi = np.array([r["summary"][key]["hi"] for r in rows], np.float64)
        ax.axvspan(*band, color="g", alpha=0.12, label="target")
        ax.errorbar(m, y, xerr=[m - lo, hi - m], fmt="o", capsize=3)
        ax.set_yticks(y, [r["setting"]["label"] for r in rows], fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Mouth amplitude, lip closure and lag ({result['protocol']}, "
                 f"{len(result['sentences'])} sentences; bars: 95% CI of the mean)")
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)


def plot_learned_validation(rows: list[dict], path, criterion: str = "corr_mouth3_mean") -> None:
    """The validation criterion of every learned configuration against its epochs."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 5))
    curves: dict[str, list] = {}
    for r in rows:
        cfg = r["setting"].get("learned")
        if r["kind"] != "learned" or not cfg:
            continue
        key = LearnedConfig.from_dict(dict(cfg, epochs=0)).label().replace("_e0", "")
        epochs = cfg["epochs"] if cfg["kind"] == "mlp" else 0
        curves.setdefault(key, []).append((epochs, r["summary"][criterion]["mean"]))
    for key, pts in curves.items():
        pts = sorted(pts)
        if len(pts) == 1:
            ax.axhline(pts[0][1], ls="--", lw=1, label=key)
        else:
            ax.plot(*zip(*pts, strict=True), "o-", ms=3, label=key)
    ax.set_xlabel("epochs")
    ax.set_ylabel(f"{criterion} (validation)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Learned models on validation (dashed: ridge regression)")
    _savefig(fig, path)
    plt.close(fig)


def side_by_side(path, model, real: np.ndarray, synth: np.ndarray, fps: float = 25.0,
                 size: tuple[int, int] | None = None, label: bool = True) -> Path:
    """An MP4 of the real track rendered through the model beside the synthetic track."""
    size = tuple(size or model.settings.get("image_size", (288, 360)))

    def frames():
        for a, b in zip(real, synth, strict=True):
            fa, fb = model.render(a, size=size), model.render(b, size=size)
            if label:
                for img, text in ((fa, "real (model-encoded)"), (fb, "synthetic")):
                    cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                                (255, 255, 255), 1, cv2.LINE_AA)
            yield np.concatenate([fa, fb], 1)
    return write_video(path, frames(), fps)
