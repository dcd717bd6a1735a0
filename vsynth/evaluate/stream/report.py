"""The measurement run behind ``tools/bench/codec.py``: stream curve, codecs, plots, JSON.

:func:`run_stream` measures the parameter stream on held-out clips (coding fitted on
other clips' tracks); :func:`write_report` pools the video-codec encodings, derives the
comparison numbers, writes ``results.json`` and the PNG plots, and returns the summary.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vsynth.evaluate.stream.coding import StreamCoding, fit_coding
from vsynth.evaluate.stream.compare import interpolate_rate, pool, summarise_setting
from vsynth.evaluate.stream.ratequality import (
    Channel,
    Clip,
    bauds_that_fit,
    clip_quality,
    evaluate_coding,
    lossy_playout,
)
from vsynth.evaluate.stream.sensitivity import luma, render_jacobian, render_metric
from vsynth.evaluate.stream.videocodec import SETTINGS
from vsynth.npzfile import atomic_write_bytes

__all__ = ["load_clips", "run_stream", "write_report", "plot_rate_quality", "plot_codecs",
           "IMPAIRMENTS"]

#: Link impairments the stream is measured under: (packet loss, mean burst length, bit
#: error rate of the framed serial stream).
IMPAIRMENTS = ((0.05, 1, 0.0), (0.1, 1, 0.0), (0.2, 1, 0.0),
               (0.05, 4, 0.0), (0.1, 4, 0.0), (0.2, 4, 0.0),
               (0.0, 1, 1e-4), (0.0, 1, 1e-3))


def _log(*a) -> None:
    import sys
    print(*a, file=sys.stderr, flush=True)


def load_clips(names: list[str], data: Path, tracks: Path,
               background: np.ndarray | None = None) -> list[Clip]:
    """Held-out clips: track, source luma and background (``background``, e.g. the
    speaker's own, which the receiver has with the model; default the first frame)."""
    from vsynth.fit import load_track
    from vsynth.video import read_frames
    out = []
    for n in names:
        t = load_track(tracks / f"{n}.npz")
        fr = read_frames(data / "video" / f"{n}.mpg")
        k = min(len(fr), len(t.params))
        bg = fr[0].copy() if background is None else background
        out.append(Clip(n, np.asarray(t.params[:k], np.float32), np.asarray(t.landmarks[:k]),
                        luma(fr[:k]), bg))
    return out


def run_stream(a, held: list[str], rest: list[str], curve: tuple, operating: float) -> dict:
    """Fit the stream coding, measure its rate-quality curve and the operating point.

    ``a`` carries ``data``, ``tracks``, ``model``, ``train``, ``out`` and
    ``keyframe_interval``, ``bundle``, ``quant_offset``, ``calibrate_tracks`` and optionally
    ``target_loss``, ``quality_clips`` (the command-line arguments).  With
    ``target_loss`` the operating point is the coarsest step whose PSNR loss on
    ``quality_clips`` *training* clips is at most ``target_loss`` dB; otherwise the
    ``operating`` rate.
    """
    from vsynth.fit import load_track
    from vsynth.model import load_model
    from vsynth.render import Renderer
    from vsynth.paths import default_model_path

    model = load_model(a.model or default_model_path())
    train_names = getattr(a, "train_names", None)
    if train_names is None:
        avail = [n for n in rest if (a.tracks / f"{n}.npz").is_file()]
        step = max(1, len(avail) // max(1, a.train))
        train_names = avail[::step][: a.train]
    train = [np.asarray(load_track(a.tracks / f"{n}.npz").params, np.float32)
             for n in train_names]
    _log(f"stream: {len(train)} training tracks, {len(held)} held-out clips")
    bg = getattr(a, "background", None)
    clips = load_clips(held, a.data, a.tracks, bg)
    G = render_metric(model, render_jacobian(model))
    kw = {"keyframe_interval": a.keyframe_interval, "offset": a.quant_offset}
    cal = train[: a.calibrate_tracks]
    # Calibrate on a subset (the range coder is pure Python); same basis and spreads.
    coding = fit_coding(model, train, bitrate=operating, G=G, bundle=a.bundle,
                        calibrate_tracks=cal, **kw)
    factor = coding.build["bitrate"] / operating
    renderer = Renderer(model, size=clips[0].size)
    refs: dict = {}
    points = []
    for b in curve:
        c = coding if b == operating else coding.with_build(
            bitrate=b * factor, bitrate_requested=float(b)).trained(train)
        r = evaluate_coding(model, clips, c, bundle=a.bundle, refs=refs, renderer=renderer)
        r["target_bps"] = float(b)
        points.append(r)
        _log(f"  target {b:6.0f}: payload {r['payload_bps']:7.1f} bit/s, loss "
             f"{r['psnr_loss_db']:.3f} dB, +{r['landmark_rms_added_px']:.3f} px")
    target_loss = getattr(a, "target_loss", None)
    if target_loss:
        # The operating point by quality, set on training clips (never the held-out ones):
        # the coarsest step whose PSNR loss there is at most the target.
        qnames = train_names[:: max(1, len(train_names) // max(1, a.quality_clips))]
        qclips = load_clips(qnames[: a.quality_clips], a.data, a.tracks, bg)
        qrefs: dict = {}

        def on_train(t: float) -> tuple[StreamCoding, dict]:
            c = coding.with_build(bitrate=float(t)).trained(train)
            return c, evaluate_coding(model, qclips, c, bundle=a.bundle, refs=qrefs,
                                      renderer=renderer, wire_bundles=())

        lo, hi = np.log2(coding.build["bitrate"]) - 1.5, np.log2(coding.build["bitrate"]) + 1.0
        for _ in range(7):
            mid = 0.5 * (lo + hi)
            if on_train(2 ** mid)[1]["psnr_loss_db"] <= target_loss:
                hi = mid
            else:
                lo = mid
        coding, qr = on_train(2 ** hi)
        coding = coding.with_build(bitrate_requested=round(qr["payload_bps"], 1)).trained(train)
        _log(f"  operating point on {len(qclips)} training clips: payload "
             f"{qr['payload_bps']:.1f} bit/s, loss {qr['psnr_loss_db']:.3f} dB")
        op = evaluate_coding(model, clips, coding, bundle=a.bundle, refs=refs,
                             renderer=renderer)
        op["target_bps"] = round(qr["payload_bps"], 1)
        op["set_on_training_clips"] = {"clips": qnames[: a.quality_clips],
                                       "target_loss_db": float(target_loss),
                                       "payload_bps": qr["payload_bps"],
                                       "psnr_loss_db": qr["psnr_loss_db"]}
        points.append(op)
        _log(f"  operating point on the held-out clips: payload {op['payload_bps']:.1f} "
             f"bit/s, loss {op['psnr_loss_db']:.3f} dB")
    else:
        op = next(p for p in points if p["target_bps"] == operating)
    # The deployment default (periodic keyframes every 2 s) at the same step.
    dep = coding.with_build(keyframe_interval=50).trained(train)
    op_kf50 = evaluate_coding(model, clips, dep, bundle=a.bundle, refs=refs,
                              renderer=renderer, wire_bundles=(1, 4))
    # Per-parameter coding (no metric whitening, no decorrelation), same rate target.
    diag = fit_coding(model, train, bitrate=operating, G=G, metric="diag",
                      basis="identity", bundle=a.bundle, calibrate_tracks=cal,
                      momentum=False, **kw)
    op_diag = evaluate_coding(model, clips, diag, bundle=a.bundle, refs=refs,
                              renderer=renderer, wire_bundles=())
    # Unquantised rendering's own mouth motion against the source (the ceiling).
    unq = [clip_quality(model, renderer, c, c.params, refs.setdefault(c.name, {}))
           for c in clips]
    from vsynth.evaluate.stream.metrics import motion_summary
    unq_motion = motion_summary([u["motion"] for u in unq], [u["source_motion"] for u in unq])
    # Impaired links, back channel on: packet loss (independent and in bursts of 4) and
    # bit errors on the framed serial stream.
    impairments = []
    for loss, burst, ber in getattr(a, "impairments", IMPAIRMENTS):
        shown_loss, stats = [], []
        for i, c in enumerate(clips):
            shown, st = lossy_playout(coding, c.params, Channel(loss, burst, ber, seed=i),
                                      bundle=a.bundle)
            q = clip_quality(model, renderer, c, shown, refs.setdefault(c.name, {}))
            shown_loss.append(q["psnr_loss_db"])
            stats.append(st)
        impairments.append({"loss": loss, "burst": burst, "ber": ber,
                            "psnr_loss_db": float(np.mean(shown_loss)), "per_clip": shown_loss,
                            "playout": {k: int(sum(st.get(k, 0) for st in stats))
                                        for k in stats[0]}})
        _log(f"  loss {loss:.0%} burst {burst} ber {ber:g}: PSNR loss "
             f"{impairments[-1]['psnr_loss_db']:.2f} dB")
    model.extras.update(coding.to_extras())
    out_model = Path(a.out) / "model_with_stream_coding.npz"
    model.save(out_model, float16=True)   # as the bundled model (its id is kept)
    return {"points": points, "operating": op, "operating_keyframe_50": op_kf50,
            "operating_per_parameter": op_diag, "unquantised_motion": unq_motion,
            "impairments": impairments,
            "loss10": next((m for m in impairments
                            if (m["loss"], m["burst"], m["ber"]) == (0.1, 1, 0.0)), None),
            "coding": {"table_hash": coding.table.hash, "model_id": coding.table.model_id,
                       "build": coding.build, "table_info": coding.table.info,
                       "bundle": a.bundle, "train_clips": len(train),
                       "calibration_clips": len(cal), "model_file": str(out_model)},
            "held": held}


def _pool_codecs(codec_res: dict, held: list[str], our_mouth_psnr: float) -> dict:
    out = {}
    for name, modes in codec_res.items():
        s = SETTINGS[name]
        sweep = []
        for q in s.qualities:
            rows = [modes[str(q)][c] for c in held if c in modes.get(str(q), {})]
            if len(rows) == len(held):
                sweep.append(dict(pool(rows), quality=int(q)))
        abr_rows = [modes["abr"][c] for c in held if c in modes.get("abr", {})]
        abr = pool(abr_rows) if len(abr_rows) == len(held) else None
        if not sweep:
            continue
        out[name] = dict(summarise_setting(sweep, abr, our_mouth_psnr), kind=s.kind,
                         encoder=s.encoder, options=s.options)
    return out


def plot_rate_quality(path: Path, stream: dict) -> None:
    """Payload / wire rate against PSNR loss and added landmark error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pts = sorted(stream["points"], key=lambda p: p["payload_bps"])
    x = [p["payload_bps"] for p in pts]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(x, [p["psnr_loss_db"] for p in pts], "o-", label="payload")
    for b in ("1", "4"):
        ax[0].plot([p["wire_bps"][b] for p in pts], [p["psnr_loss_db"] for p in pts], ".--",
                   label=f"on the wire, {b} frame(s)/packet")
    op = stream["operating"]
    ax[0].plot([op["payload_bps"]], [op["psnr_loss_db"]], "r*", ms=14, label="operating point")
    ax[0].axhline(0.5, color="grey", lw=0.8)
    ax[0].axvline(1300, color="grey", lw=0.8)
    ax[0].set_xlabel("bit/s at 25 fps")
    ax[0].set_ylabel("face-region PSNR loss vs unquantised (dB)")
    ax[0].set_xscale("log")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    ax[1].plot(x, [p["landmark_rms_added_px"] for p in pts], "o-")
    ax[1].set_xlabel("payload bit/s at 25 fps")
    ax[1].set_ylabel("added landmark RMS (px)")
    ax[1].set_xscale("log")
    ax[1].grid(alpha=0.3)
    fig.suptitle(f"face-parameter stream, {len(stream['held'])} held-out GRID s1 clips")
    fig.tight_layout()
    _save_fig(fig, path)


def plot_codecs(path: Path, codecs: dict, ours: dict) -> None:
    """Rate against mouth-box PSNR and frozen share, per codec setting, and our point."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for name, c in codecs.items():
        sw = sorted(c["sweep"], key=lambda p: p["bps"])
        x = [p["bps"] for p in sw]
        ls = "-" if c["kind"] == "offline" else "--"
        ax[0].plot(x, [p["psnr_mouth_db"] for p in sw], "o" + ls, label=name, ms=3)
        ax[1].plot(x, [p["mouth_frozen_frac"] for p in sw], "o" + ls, label=name, ms=3)
        ax[2].plot(x, [p["mouth_motion_ratio"] for p in sw], "o" + ls, label=name, ms=3)
    for i, k in enumerate(("psnr_mouth_db", "mouth_frozen_frac", "mouth_motion_ratio")):
        ax[i].plot([ours["payload_bps"]], [ours[k]], "r*", ms=14, label="parameter stream")
        ax[i].set_xscale("log")
        ax[i].set_xlabel("bit/s at 25 fps")
        ax[i].grid(alpha=0.3)
    ax[0].set_ylabel("mouth-box PSNR vs source (dB)")
    ax[1].set_ylabel("frozen-mouth share of moving transitions")
    ax[1].axhline(0.05, color="grey", lw=0.8)
    ax[2].set_ylabel("mouth motion ratio (decoded / source)")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    _save_fig(fig, path)


def _save_fig(fig, path: Path) -> None:
    import io

    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_report(out: Path, stream: dict, codec_res: dict, held: list[str]) -> dict:
    """Pool, derive the comparison, write ``results.json`` and the plots; print tables.

    Returns
    -------
    dict
        ``{"summary": ..., "stream": ..., "codecs": ...}``; ``summary`` has the keys of
        the issue's last-line JSON.
    """
    out = Path(out)
    op = stream["operating"]
    codecs = _pool_codecs(codec_res, held, op["psnr_mouth_db"])
    floors = [c["floor_bps"] for c in codecs.values()]
    crf_floors = [min(p["bps"] for p in c["sweep"]) for c in codecs.values()]
    alive = [c["mouth_alive_bps"] for c in codecs.values() if c["mouth_alive_bps"]]
    bundle = str(stream["coding"]["bundle"])
    wire = op["wire_bps"].get(bundle, op["wire_bps"]["1"])
    summary = {
        "payload_bps": op["payload_bps"], "wire_bps": wire,
        "psnr_loss_db": op["psnr_loss_db"],
        "landmark_rms_added_px": op["landmark_rms_added_px"],
        "mouth_motion_ratio": op["mouth_motion_ratio"],
        "mouth_frozen_frac": op["mouth_frozen_frac"],
        "codec_floor_bps_min": min(floors) if floors else None,
        "floor_ratio": min(floors) / op["payload_bps"] if floors else None,
        "codec_mouth_alive_bps_min": min(alive) if alive else None,
        "mouth_alive_ratio": min(alive) / op["payload_bps"] if alive else None,
        "psnr_loss_db_at_10pct_loss": (stream["loss10"] or {}).get("psnr_loss_db"),
        "wire_bps_by_frames_per_packet": op["wire_bps"],
        "payload_bps_for_0p5db": interpolate_rate(
            [dict(p, neg_loss=-p["psnr_loss_db"], bps=p["payload_bps"])
             for p in stream["points"]], "neg_loss", -0.5, above=True),
        "codec_floor_crf_bps_min": min(crf_floors) if crf_floors else None,
        "floor_ratio_crf": min(crf_floors) / op["payload_bps"] if crf_floors else None,
        "codecs": {n: {"floor_bps": c["floor_bps"],
                       "mouth_motion_ratio": c["mouth_motion_ratio"],
                       "mouth_frozen_frac": c["mouth_frozen_frac"],
                       "bps_for_our_mouth_psnr": c["bps_for_our_mouth_psnr"]}
                   for n, c in codecs.items()}}
    bauds = {b: bauds_that_fit(v) for b, v in op["wire_bps"].items()}
    report = {"summary": summary, "stream": stream, "codecs": codecs, "serial_bauds": bauds}
    atomic_write_bytes(out / "results.json",
                       json.dumps(report, indent=1, default=_jsonable).encode())
    plot_rate_quality(out / "rate_quality.png", stream)
    if codecs:
        plot_codecs(out / "codecs.png", codecs, op)
    _print(stream, codecs, bauds)
    return report


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o))


def _print(stream: dict, codecs: dict, bauds: dict) -> None:
    print("parameter stream (held-out clips): target -> payload, wire (1/2/4 frames a "
          "packet), PSNR loss, PSNR vs unquantised, added landmark RMS, mouth motion, frozen")
    for p in sorted(stream["points"], key=lambda p: p["payload_bps"]):
        w = p["wire_bps"]
        print(f"  {p['target_bps']:6.0f}  {p['payload_bps']:7.1f} bit/s "
              f"({p['payload_bits_per_frame']:5.1f} b/f)  wire {w['1']:6.0f} {w['2']:6.0f} "
              f"{w['4']:6.0f}  loss {p['psnr_loss_db']:6.3f} dB  vs-unq "
              f"{p['psnr_vs_unquantised_db']:5.2f} dB  +{p['landmark_rms_added_px']:.3f} px  "
              f"motion {p['mouth_motion_ratio']:.3f}  frozen {p['mouth_frozen_frac']:.3f}")
    op = stream["operating"]
    print(f"operating point: payload {op['payload_bps']:.1f} bit/s, wire {op['wire_bps']}, "
          f"loss {op['psnr_loss_db']:.3f} dB, +{op['landmark_rms_added_px']:.3f} px, "
          f"face {op['psnr_face_decoded_db']:.2f} dB (unquantised "
          f"{op['psnr_face_unquantised_db']:.2f}), mouth box {op['psnr_mouth_db']:.2f} dB, "
          f"face box {op['psnr_facebox_db']:.2f} dB")
    k = stream["operating_keyframe_50"]
    print(f"  with a keyframe every 50 frames: payload {k['payload_bps']:.1f} bit/s, wire "
          f"{k['wire_bps']}, loss {k['psnr_loss_db']:.3f} dB")
    d = stream["operating_per_parameter"]
    print("  per-parameter coding (steps D/w_k, no decorrelation or momentum; "
          "the 1300 bit/s calibration): payload "
          f"{d['payload_bps']:.1f} bit/s, loss {d['psnr_loss_db']:.3f} dB")
    print(f"  unquantised rendering: mouth motion {stream['unquantised_motion']}")
    for m in stream["impairments"]:
        print(f"  loss {m['loss']:.0%} (bursts of {m['burst']}), bit errors {m['ber']:g}: "
              f"PSNR loss {m['psnr_loss_db']:.2f} dB, playout {m['playout']}")
    print(f"  serial 8N1 rates that carry the stream: {bauds}")
    print("video codecs (pooled over the clips): floor bit/s [mode], face/mouth PSNR there, "
          "motion ratio, frozen share; rate for <= 5% frozen; rate for our mouth PSNR")
    for n, c in codecs.items():
        a, e = c["mouth_alive_bps"], c["bps_for_our_mouth_psnr"]
        print(f"  {n:<14} {c['floor_bps']:8.0f} [{c['floor_mode']}] "
              f"{c['floor_psnr_face_db']:5.2f}/{c['floor_psnr_mouth_db']:5.2f} dB  "
              f"motion {c['mouth_motion_ratio']:.3f} frozen {c['mouth_frozen_frac']:.3f}  "
              f"alive {'n/a' if a is None else f'{a:.0f}'}  "
              f"equal-mouth {'n/a' if e is None else f'{e:.0f}'}")
