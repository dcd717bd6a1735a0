"""The report of ``tools/bench/codec.py --refit``: pooled codecs, comparison numbers, plots, JSON.

:func:`write_report` takes the stream's measurements
(:func:`vsynth.pipelines.stream.run_stream`) and the video-codec encodings, pools the
encodings, derives the comparison numbers, writes ``results.json`` and the PNG plots, and
returns the summary.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vsynth.evaluate.stream.compare import interpolate_rate, pool, summarise_setting
from vsynth.evaluate.stream.ratequality import bauds_that_fit
from vsynth.evaluate.stream.videocodec import SETTINGS
from vsynth.npzfile import atomic_write_bytes

__all__ = ["write_report", "plot_rate_quality", "plot_codecs"]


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
