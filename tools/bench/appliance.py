#!/usr/bin/env python3
"""Benchmark the appliance end to end for a fixed number of frames.

The mock camera plays real GRID clips (``--data DIR``: the folder holding ``grid_s1``) at
720x576, 25 fps, into ``vsynth-capture``; packets go over UDP on loopback (or a pty
serial pair paced at 19200 baud with ``--transport serial``) to ``vsynth-receive``,
which renders to a ``null:`` sink (``--output`` for a file). Both run as processes, as
on the box, with the shipped ``systemd/*.toml`` (paths, key, link and camera overridden).
The last line printed is JSON::

    {"frames": ..., "fps_sustained": ..., "latency_ms_p50": ..., "latency_ms_p99": ...,
     "sender_cpu_ms_per_frame": ..., "dropped": ..., "concealed": ...}

``frames`` camera frames taken by the sender; ``fps_sustained`` the sender's processing
rate; ``sender_cpu_ms_per_frame`` the CPU time of the whole sender process (all threads,
from the first frame on) per frame: one core keeps up with 25 fps while it is under 40 ms;
latency from the camera timestamp to the rendered frame; ``dropped`` frames the
sender never coded (queue drops + frames the camera produced that were never read);
``concealed`` receiver ticks shown interpolated, held or decaying between the first and
the last good frame: on this perfect link there must be none, and the bench fails (exit 1,
saying so) when there are.

If the model (``--model``, default the bundled one) has no tracker calibration, one is
made first from a few dlib-labelled GRID frames (needs the ``dlib`` extra).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def _model(args, tmp: Path) -> Path:
    sys.path.insert(0, str(REPO))
    from vsynth.fit import FAILURE_KEY
    from vsynth.model import load_model
    from vsynth.paths import default_model_path

    path = Path(args.model) if args.model else default_model_path()
    model = load_model(path)
    if FAILURE_KEY in model.extras:
        return path
    sys.path.insert(0, str(REPO / "tools" / "box"))
    from calibrate_on_box import calibrate_tracker, label_frames

    from vsynth.corpus import list_clips
    from vsynth.video import read_frames

    clips = list_clips(Path(args.data) / "grid_s1")[::64]
    images, shapes = label_frames([f for c in clips for f in read_frames(c.video)[[5, 40]]])
    calibrate_tracker(model, images, shapes, "project-out-ic")
    out = tmp / "model.npz"
    model.save(out, float16=True)
    return out


def _spawn(module, argv, log):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", module, *argv], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=open(log, "w"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="the shared data folder (with grid_s1/)")
    p.add_argument("--frames", type=int, default=250, help="camera frames (default 250)")
    p.add_argument("--transport", choices=["udp", "serial"], default="udp")
    p.add_argument("--model", help="face model (default: the bundled speaker)")
    p.add_argument("--output", default="null:", help="receiver output (default null:)")
    a = p.parse_args(argv)
    clips = Path(a.data) / "grid_s1"
    if not (clips / "video").is_dir():
        print(f"no GRID clips under {clips}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="vsynth-bench-") as d:
        model = _model(a, Path(d))
        result = run_pipeline(clips, model, a.frames, a.transport, a.output,
                              "n=4&width=720&height=576&fps=25")
    if result is None:
        return 1
    print(json.dumps(result))
    if result["concealed"]:
        print(f"FAIL: {result['concealed']} frames concealed on a perfect link (the playout "
              "buffer does not fit the stream)", file=sys.stderr)
        return 1
    return 0


def run_pipeline(clips: Path, model: Path, frames: int, transport: str = "udp",
                 output: str = "null:", camera_options: str = "n=4&fps=25") -> dict | None:
    """Sender (mock camera on ``clips``) -> link -> receiver, as processes with the shipped
    configurations; the result keys of the module docstring, or None (with the logs on
    stderr) if a process failed."""
    sys.path.insert(0, str(REPO))
    from firmware_host.recording import load_stream
    from tools.harness.daemons import Link, run_daemons

    with tempfile.TemporaryDirectory(prefix="vsynth-bench-") as d:
        tmp = Path(d)
        try:
            run = run_daemons(tmp, model, f"mock://?clips={clips}&{camera_options}", frames,
                              Link(transport), receive={"output": {"url": output}})
        except RuntimeError as e:
            sys.stderr.write(f"{e}\n")
            return None
        st, sr = run.capture, run.receive
        _, display = load_stream(tmp / "display.npz")
    print(f"sender: {st['camera_frames']} camera frames, {st['processed']} processed, "
          f"{st['queue_dropped']} queue drops, {st['camera_dropped']} never read, "
          f"{st['coded']} coded, {st['tracking_lost']} tracking lost; tracking+coding CPU "
          f"{st['cpu_ms_per_frame']:.1f} ms/frame (p50 "
          f"{st.get('cpu_ms_p50', 0):.1f} p99 {st.get('cpu_ms_p99', 0):.1f}), whole process "
          f"{st.get('process_cpu_ms_per_frame', 0):.1f} ms/frame", file=sys.stderr)
    print(f"receiver: {sr['frames_received']} received, {sr['lost_frames']} lost, "
          f"{sr['ticks']} rendered, playout {sr['playout']}, render "
          f"{sr['render_ms_per_frame']:.1f} ms/frame, load average {os.getloadavg()[0]:.1f}",
          file=sys.stderr)
    return {"frames": st["taken"], "fps_sustained": round(st["fps_sustained"], 2),
            "latency_ms_p50": round(sr.get("latency_ms_p50", float("nan")), 1),
            "latency_ms_p99": round(sr.get("latency_ms_p99", float("nan")), 1),
            # the whole sender process (camera thread, tracking, coding, link writer)
            "sender_cpu_ms_per_frame": round(st.get("process_cpu_ms_per_frame",
                                                    st["cpu_ms_per_frame"]), 2),
            "dropped": st["queue_dropped"] + st["camera_dropped"],
            "concealed": concealed_while_flowing(display),
            "undecodable": st.get("undecodable", 0)}


def concealed_while_flowing(display: dict) -> int:
    """Ticks interpolated, held or decaying between the first and the last good frame
    shown (a perfect link must have none; the sender's end is not a loss)."""
    state = display["state"].astype(int)
    good = np.flatnonzero(state == 1)
    if not len(good):
        return 0
    return int(np.isin(state[good[0]:good[-1] + 1], (2, 3, 4)).sum())


if __name__ == "__main__":
    raise SystemExit(main())
