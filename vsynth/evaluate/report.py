"""Outputs of an evaluation: the JSON of every number, Fig. 3/4-style plots, a Markdown
report, and side-by-side videos (real model-encoded track | synthetic)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from vsynth.evaluate.protocol import TIE
from vsynth.npzfile import atomic_path, atomic_write_bytes

__all__ = ["targets", "TARGETS", "write_json", "plot_correlation", "plot_rms", "write_report",
           "side_by_side", "baseline_ratios", "summary_line"]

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
            pm = _baseline(result, "baseline_phone_mean")
            if pm:
                ax.axhline(pm["summary"][key]["mean"], color="r", ls="--", lw=1,
                           label="phone mean")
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
    """Our error / each baseline's error (and correlation differences) for one setting."""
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


def summary_line(result: dict, row: dict) -> dict:
    """The bench's one-line JSON object for a setting."""
    s = row["summary"]
    pm = _baseline(result, "baseline_phone_mean")
    return {"sentences": len(result["sentences"]), "mode": row["setting"]["mode"],
            "n": row["setting"]["n"], "context": row["setting"]["context"],
            "corr_mouth3_mean": s["corr_mouth3_mean"]["mean"],
            "corr_shape5_mean": s["corr_shape5_mean"]["mean"],
            "corr_app5_mean": s["corr_app5_mean"]["mean"],
            "rms_landmarks_face_px": s["rms_landmarks_face_px"]["mean"],
            "rms_landmarks_mouth_px": s["rms_landmarks_mouth_px"]["mean"],
            "rms_pixels_face": s["rms_pixels_face"]["mean"],
            "rms_pixels_mouth": s["rms_pixels_mouth"]["mean"],
            "baseline_phone_mean_rms_landmarks_mouth_px":
                pm["summary"]["rms_landmarks_mouth_px"]["mean"] if pm else None,
            "baseline_phone_mean_corr_mouth3_mean":
                pm["summary"]["corr_mouth3_mean"]["mean"] if pm else None}


#: The issue's targets on held-out sentences: (metric, comparison, threshold).
TARGETS = (("corr_mouth3_mean", ">=", 0.85), ("corr_shape5_mean", ">=", 0.60),
           ("rms_landmarks_mouth_px / baseline_phone_mean", "<=", 0.80))


def targets(result: dict, row: dict) -> list[dict]:
    """Each target with the best setting's value and whether it is met."""
    out = []
    pm = _baseline(result, "baseline_phone_mean")
    for key, op, thr in TARGETS:
        if "/" in key:
            v = row["summary"]["rms_landmarks_mouth_px"]["mean"] / \
                pm["summary"]["rms_landmarks_mouth_px"]["mean"] if pm else float("nan")
        else:
            v = row["summary"][key]["mean"]
        ok = bool(v >= thr) if op == ">=" else bool(v <= thr)
        out.append({"target": f"{key} {op} {thr}", "value": float(v), "met": ok})
    return out


def _fmt(x, d=3):
    return "—" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


def _nan(x):
    """JSON null back to NaN, recursively."""
    if x is None:
        return float("nan")
    if isinstance(x, dict):
        return {k: _nan(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan(v) for v in x]
    return x


def write_report(path, results: dict, best: dict, notes: str = "") -> None:
    """A Markdown report embedding the plots (relative names) and the tables.

    ``results`` maps a protocol name to ``(result, {"corr": png, "rms": png})``; ``best``
    is the chosen setting's row from the main (first) result.
    """
    keys = ["corr_mouth3_mean", "corr_mouthw3_mean", "corr_shape5_mean", "corr_app5_mean",
            "corr_all_mean",
            "rms_landmarks_face_px", "rms_landmarks_mouth_px", "rms_pixels_face",
            "rms_pixels_mouth", "rms_landmarks_mouth_px_take"]
    head = ["mouth-3 r", "mouth-3 r (within-take PCA)", "shape-5 r", "app-5 r", "all r",
            "lm face px", "lm mouth px", "pix face", "pix mouth", "lm mouth px (oracle take mean)"]
    lines = ["# vsynth objective evaluation", "", notes, ""]
    for name, (res, plots) in results.items():
        lines += [f"## {name}: {res['protocol']}, {len(res['sentences'])} test sentences, "
                  f"codebook of {res['n_codebook_sentences']} sentences", ""]
        for p in plots.values():
            lines += [f"![{Path(p).stem}]({Path(p).name})", ""]
        lines += ["| setting | " + " | ".join(head) + " |",
                  "|---|" + "---|" * len(head)]
        for r in res["settings"]:
            s = r["summary"]
            lines.append(f"| {r['setting']['label']} | " + " | ".join(
                _fmt(s[k]["mean"]) for k in keys) + " |")
        lines.append("")
    res0 = next(iter(results.values()))[0]
    lines += ["## Best setting and baseline ratios", "",
              f"Best: `{best['setting']['label']}` ({json.dumps(best['setting'])}); the "
              f"synthesiser's default is kept when it is within {TIE} of the best.", "",
              "| baseline | lm face | lm mouth | pix face | pix mouth | baseline mouth-3 r | "
              "baseline shape-5 r |", "|---|---|---|---|---|---|---|"]
    for lab, d in baseline_ratios(res0, best).items():
        lines.append(f"| {lab} | " + " | ".join(_fmt(d[k]) for k in (
            "rms_landmarks_face_px", "rms_landmarks_mouth_px", "rms_pixels_face",
            "rms_pixels_mouth", "corr_mouth3_mean_baseline", "corr_shape5_mean_baseline"))
            + " |")
    lines += ["", "## Targets (best setting, first protocol)", "", "| target | value | met |",
              "|---|---|---|"]
    for t in targets(res0, best):
        lines.append(f"| {t['target']} | {_fmt(t['value'])} | {'yes' if t['met'] else 'no'} |")
    lines.append("")
    atomic_write_bytes(path, "\n".join(lines).encode())


def side_by_side(path, model, real: np.ndarray, synth: np.ndarray, fps: float = 25.0,
                 size: tuple[int, int] | None = None, label: bool = True) -> Path:
    """An MP4 of the real track rendered through the model beside the synthetic track."""
    import cv2

    from vsynth.video import write_video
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
