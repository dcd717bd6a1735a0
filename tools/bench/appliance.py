#!/usr/bin/env python3
"""Benchmark the appliance end to end for a fixed number of frames.

The mock camera plays real GRID clips (``--data DIR``: the folder holding ``grid_s1``) at
720x576, 25 fps, into ``vsynth-capture``; packets go over UDP on loopback (or a pty
serial pair paced at 19200 baud with ``--transport serial``) to ``vsynth-receive``,
which renders to a ``null:`` sink (``--output`` for a file). Both run as processes, as
on the box. The last line printed is JSON::

    {"frames": ..., "fps_sustained": ..., "latency_ms_p50": ..., "latency_ms_p99": ...,
     "sender_cpu_ms_per_frame": ..., "dropped": ..., "concealed": ...}

``frames`` camera frames taken by the sender; ``fps_sustained`` the sender's processing
rate; ``sender_cpu_ms_per_frame`` the CPU time of the whole sender process (all threads,
from the first frame on) per frame: one core keeps up with 25 fps while it is under 40 ms;
latency from the camera timestamp to the rendered frame; ``dropped`` frames the
sender never coded (queue drops + frames the camera produced that were never read);
``concealed`` receiver ticks shown interpolated, held or decaying.

If the model (``--model``, default the bundled one) has no tracker calibration, one is
made first from a few dlib-labelled GRID frames (needs the ``dlib`` extra).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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
    return 0


def run_pipeline(clips: Path, model: Path, frames: int, transport: str = "udp",
                 output: str = "null:", camera_options: str = "n=4&fps=25") -> dict | None:
    """Sender (mock camera on ``clips``) -> link -> receiver, as processes; the result keys
    of the module docstring, or None (with the logs on stderr) if a process failed."""
    with tempfile.TemporaryDirectory(prefix="vsynth-bench-") as d:
        tmp = Path(d)
        line = None
        if transport == "serial":
            sys.path.insert(0, str(REPO))
            from tests.firmware_host.ptyline import Line

            line = Line(tmp)
            rx_link = f"serial://{line.b_link}?baud=19200"
            tx_link = f"serial://{line.a_link}?baud=19200"
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            s.close()
            rx_link, tx_link = f"udp://@:{port}", f"udp://127.0.0.1:{port}"
        camera = f"mock://?clips={clips}&{camera_options}"
        key = tmp / "link.key"      # authentication on, as shipped: one key for both ends
        from firmware_host.daemon.keyfile import create_key_file

        create_key_file(key)
        rx = _spawn("firmware_host.receive",
                    ["--link", rx_link, "--key-file", str(key), "--output", output,
                     "--model", str(model),
                     "--idle-exit", "1.0", "--stats-file", str(tmp / "rx.json")],
                    tmp / "rx.log")
        time.sleep(3.0)
        tx = _spawn("firmware_host.capture",
                    ["--camera", camera, "--link", tx_link, "--key-file", str(key),
                     "--model", str(model),
                     "--max-frames", str(frames), "--stats-file", str(tmp / "tx.json")],
                    tmp / "tx.log")
        try:
            tx.wait(frames / 25 * 4 + 60)
            rx.wait(120)
        except subprocess.TimeoutExpired as e:
            sys.stderr.write(f"timed out: {e}\n")
            for name in ("tx.log", "rx.log"):
                sys.stderr.write(f"--- {name}\n" + (tmp / name).read_text()[-3000:])
            return None
        finally:
            for proc in (tx, rx):
                if proc.poll() is None:
                    proc.kill()
            if line is not None:
                line.close()
        if tx.returncode or rx.returncode:
            sys.stderr.write((tmp / "tx.log").read_text()[-3000:])
            sys.stderr.write((tmp / "rx.log").read_text()[-3000:])
            return None
        st = json.loads((tmp / "tx.json").read_text())
        sr = json.loads((tmp / "rx.json").read_text())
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
    result = {"frames": st["taken"], "fps_sustained": round(st["fps_sustained"], 2),
              "latency_ms_p50": round(sr.get("latency_ms_p50", float("nan")), 1),
              "latency_ms_p99": round(sr.get("latency_ms_p99", float("nan")), 1),
              # the whole sender process (camera thread, tracking, coding, link writer)
              "sender_cpu_ms_per_frame": round(st.get("process_cpu_ms_per_frame",
                                                      st["cpu_ms_per_frame"]), 2),
              "dropped": st["queue_dropped"] + st["camera_dropped"],
              "concealed": sr["concealed"], "undecodable": st.get("undecodable", 0)}
    return result


if __name__ == "__main__":
    raise SystemExit(main())
