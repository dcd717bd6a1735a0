#!/usr/bin/env python3
"""Soak the appliance with every recording on, killing each daemon three times.

``vsynth-capture`` (mock camera on the GRID clips of ``--data DIR``, 720x576, 25 fps)
sends over UDP on loopback (authenticated: a fresh 0600 key file) to ``vsynth-receive``
(output ``file:`` MP4, as on the box); the sender records its parameters and camera
frames, the receiver its parameters, in 60 s segments under a temporary folder. Within
``--kill-window`` (by default 10-60 % of ``--minutes``), each daemon is killed with
SIGKILL three times at random moments (``--seed``) and restarted at once, as
``Restart=always`` would; the rest runs undisturbed, and both are stopped with SIGTERM at
the end. For an hours-long soak, kill early (``--kill-window 0.02,0.15``) so that the last
processes run long. RSS (``/proc/PID/status``) is sampled every 2 s; ``--plot PNG``
draws it. The last line printed is JSON::

    {"minutes": M, "kills": 6, "recordings_readable": 1.0, "frames_recorded_ratio": ...,
     "overwritten": 0, "rss_growth_mb_per_hour_sender": ...,
     "rss_growth_mb_per_hour_receiver": ..., "recovery_s_max": ..., ...}

``recordings_readable``: the fraction of recording files (after the restarts' recovery)
that load completely; ``frames_recorded_ratio``: the smaller of (rows in the receiver's
parameter recordings / frames it received) and (frames in the sender's video recordings /
frames it processed), the counts taken from each process's last systemd STATUS line
(at most a second old at a kill, so the ratio can slightly exceed 1); ``overwritten``:
recording files changed or removed after they were finished; ``rss_growth_*``: the
least-squares slope of the per-minute minimum RSS over the last (undisturbed) process of
each daemon, after ``--warmup`` seconds (``rss_growth_all_samples``: of every sample);
``recovery_s_max``: the longest time from a kill to the restarted
daemon's READY (link open and frames flowing).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from appliance import REPO, _model  # noqa: E402
from live_view import free_port, key_file  # noqa: E402

KINDS = ("sender", "receiver")


class Manager:
    """A service manager's notify socket: READY times and the last STATUS line."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.2)
        self.ready_at: float | None = None
        self.status = ""
        self._stop = False
        threading.Thread(target=self._loop, daemon=True).start()

    def _loop(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096).decode(errors="replace")
            except OSError:
                continue
            for line in data.splitlines():
                k, _, v = line.partition("=")
                if k == "READY" and self.ready_at is None:
                    self.ready_at = time.monotonic()
                elif k == "STATUS":
                    self.status = v

    def close(self) -> None:
        self._stop = True
        self.sock.close()


class Daemon:
    """One daemon kind, restarted after every kill; RSS samples of each process."""

    def __init__(self, kind: str, argv: list[str], folder: Path) -> None:
        self.kind, self.argv, self.folder = kind, argv, folder
        self.runs: list[dict] = []
        self.proc = None
        self.mgr = None

    def start(self) -> None:
        n = len(self.runs)
        self.mgr = Manager(self.folder / f"{self.kind}{n}.sock")
        env = {**os.environ, "PYTHONPATH": str(REPO), "NOTIFY_SOCKET": self.mgr.path,
               "OMP_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "2"}   # as the units set
        module = "firmware_host.capture" if self.kind == "sender" else "firmware_host.receive"
        self.proc = subprocess.Popen([sys.executable, "-m", module, *self.argv], cwd=REPO,
                                     env=env, stdout=subprocess.DEVNULL,
                                     stderr=open(self.folder / f"{self.kind}{n}.log", "w"))
        self.runs.append({"started": time.monotonic(), "rss": [], "mgr": self.mgr})

    def sample(self) -> None:
        try:
            text = Path(f"/proc/{self.proc.pid}/status").read_text()
        except OSError:
            return
        m = re.search(r"VmRSS:\s+(\d+) kB", text)
        if m:
            self.runs[-1]["rss"].append((time.monotonic(), int(m.group(1)) / 1024))

    def kill(self) -> float:
        self.proc.send_signal(signal.SIGKILL)
        t = time.monotonic()
        self.proc.wait(10)
        self.runs[-1]["killed"] = t
        return t

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(120)

    def counted(self, pattern: str) -> int:
        """The sum over runs of a number from each run's last STATUS line."""
        total = 0
        for r in self.runs:
            m = re.search(pattern, r["mgr"].status)
            total += int(m.group(1)) if m else 0
        return total


def _slope_mb_per_hour(samples, warmup: float, window: float | None = 60.0) -> float | None:
    """RSS growth (MB/h) of one process after ``warmup`` s: the least-squares slope of the
    minimum RSS in each ``window`` seconds (None: of every sample). The floor, because RSS
    saw-tooths by a few MB as recording files and buffers are opened and freed: over a
    short run the phase of that saw-tooth, not a leak, decides the slope of every sample,
    while a leak raises the floor."""
    import numpy as np

    if not samples:
        return None
    t0 = samples[0][0]
    pts = np.array([(t - t0, v) for t, v in samples if t - t0 >= warmup])
    if window is not None and len(pts):
        k = ((pts[:, 0] - pts[0, 0]) // window).astype(int)
        pts = np.array([pts[k == i][np.argmin(pts[k == i, 1])] for i in np.unique(k)])
    if len(pts) < 5:
        return None
    return float(np.polyfit(pts[:, 0] / 3600.0, pts[:, 1], 1)[0])


def _plot_rss(daemons: dict, t0: float, warmup: float, path) -> None:
    """RSS (MB) against minutes since the start, one line per process, the part the slope
    is fitted on drawn thicker; kills are where a line ends."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsynth.npzfile import atomic_path

    fig, axes = plt.subplots(len(daemons), 1, figsize=(9, 5), sharex=True)
    for ax, (kind, x) in zip(axes, daemons.items(), strict=True):
        for i, r in enumerate(x.runs):
            t = [(s[0] - t0) / 60 for s in r["rss"]]
            v = [s[1] for s in r["rss"]]
            last = i == len(x.runs) - 1
            ax.plot(t, v, lw=1.4 if last else 0.8, color="C0" if last else "C7")
            if last and t:
                ax.axvline(t[0] + warmup / 60, color="C3", lw=0.6, ls="--")
        settled = [s[1] for r in x.runs for s in r["rss"] if s[0] - r["started"] > 30]
        if settled:   # the first seconds (imports) would squash the scale
            ax.set_ylim(min(settled) - 5, max(settled) + 5)
        ax.set_ylabel(f"{kind} RSS (MB)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("minutes (dashed: end of the last process's warm-up)")
    fig.tight_layout()
    tmp, final = atomic_path(path, ".png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, final)


def _signature(paths) -> dict:
    out = {}
    for p in paths:
        st = p.stat()
        out[p.name] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def _readable(path: Path) -> int | None:
    """Frames (video) or rows (parameters) in a recording; None if it does not load."""
    try:
        if path.suffix == ".mp4":
            from vsynth.video import iter_frames

            return sum(1 for _ in iter_frames(path))
        from firmware_host.recording import load_stream

        return len(load_stream(path)[1]["index"])
    except Exception:
        return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="the shared data folder (with grid_s1/)")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--kills", type=int, default=3, help="kills of each daemon (3)")
    p.add_argument("--warmup", type=float, default=60.0,
                   help="seconds of each process's life left out of the RSS fit (60)")
    p.add_argument("--kill-window", default="0.1,0.6", metavar="A,B",
                   help="kills fall between these fractions of the run (0.1,0.6)")
    p.add_argument("--plot", metavar="PNG", help="draw RSS over time for every process")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", help="face model (default: the bundled speaker)")
    p.add_argument("--keep", action="store_true", help="keep the recordings folder")
    a = p.parse_args(argv)
    try:
        lo, hi = (float(x) for x in a.kill_window.split(","))
    except ValueError:
        p.error("--kill-window wants two fractions, e.g. 0.02,0.15")
    if not 0 <= lo <= hi <= 1:
        p.error("--kill-window wants 0 <= A <= B <= 1")
    clips = Path(a.data) / "grid_s1"
    if not (clips / "video").is_dir():
        print(f"no GRID clips under {clips}", file=sys.stderr)
        return 2
    sys.path.insert(0, str(REPO))
    tmp = Path(tempfile.mkdtemp(prefix="vsynth-soak-"))
    model = _model(a, tmp)
    rec = tmp / "rec"
    port = free_port()
    common = (f'[link]\nkey_file = "{key_file(tmp)}"\n[record]\nsegment_s = 60.0\n')
    (tmp / "tx.toml").write_text(common + f'frames = "{rec}/tx.mp4"\n'
                                 f'params = "{rec}/tx.npz"\n')
    (tmp / "rx.toml").write_text(common + f'params = "{rec}/rx.npz"\n')
    bases = [rec / n for n in ("tx.mp4", "tx.npz", "rx.mp4", "rx.npz")]
    d = {"sender": Daemon("sender", ["-c", str(tmp / "tx.toml"), "--camera",
                                     f"mock://?clips={clips}&n=2&width=720&height=576&fps=25",
                                     "--link", f"udp://127.0.0.1:{port}", "--model",
                                     str(model)], tmp),
         "receiver": Daemon("receiver", ["-c", str(tmp / "rx.toml"), "--link",
                                         f"udp://@:{port}", "--model", str(model),
                                         "--output", f"file:{rec}/rx.mp4"], tmp)}
    rng = random.Random(a.seed)
    total = a.minutes * 60
    plan = sorted((rng.uniform(lo, hi) * total, kind) for kind in KINDS
                  for _ in range(a.kills))
    from firmware_host.recording import recordings

    seen: dict[str, tuple] = {}
    overwritten: set[str] = set()

    def audit():
        now = _signature([f for b in bases for f in recordings(b)])
        for name, sig in seen.items():
            if now.get(name) != sig:
                overwritten.add(name)
        seen.update({k: v for k, v in now.items() if k not in seen})

    recovery = []
    d["receiver"].start()
    d["sender"].start()
    t0 = time.monotonic()
    pending: list[tuple[str, float]] = []        # (kind, killed at) awaiting READY
    try:
        while time.monotonic() - t0 < total:
            now = time.monotonic() - t0
            if plan and now >= plan[0][0]:
                _, kind = plan.pop(0)
                killed = d[kind].kill()
                audit()
                d[kind].start()
                pending.append((kind, killed))
            for kind, killed in list(pending):
                ready = d[kind].runs[-1]["mgr"].ready_at
                if ready is not None:
                    recovery.append(ready - killed)
                    pending.remove((kind, killed))
            for x in d.values():
                x.sample()
                if x.proc.poll() is not None:
                    raise SystemExit(f"{x.kind} exited with {x.proc.returncode}: see "
                                     f"{tmp}/{x.kind}{len(x.runs) - 1}.log")
            time.sleep(2.0)
    finally:
        codes = {k: x.stop() if x.proc.poll() is None else x.proc.returncode
                 for k, x in d.items()}
    audit()
    files = [f for b in bases for f in recordings(b)]
    counts = {f: _readable(f) for f in files}
    readable = sum(c is not None for c in counts.values()) / max(1, len(counts))

    def frames_of(base):
        return sum(c or 0 for f, c in counts.items() if f in recordings(base))

    rx_received = d["receiver"].counted(r"(\d+) frames received")
    tx_processed = d["sender"].counted(r": (\d+) frames")
    ratios = {"receiver_params": frames_of(rec / "rx.npz") / max(1, rx_received),
              "sender_video": frames_of(rec / "tx.mp4") / max(1, tx_processed)}
    out = {"minutes": a.minutes, "kills": sum(len(x.runs) - 1 for x in d.values()),
           "recordings_readable": readable,
           "frames_recorded_ratio": round(min(ratios.values()), 4),
           "overwritten": len(overwritten),
           "rss_growth_mb_per_hour_sender": _slope_mb_per_hour(d["sender"].runs[-1]["rss"],
                                                               a.warmup),
           "rss_growth_mb_per_hour_receiver": _slope_mb_per_hour(
               d["receiver"].runs[-1]["rss"], a.warmup),
           "rss_growth_all_samples": {k: _slope_mb_per_hour(x.runs[-1]["rss"], a.warmup,
                                                            None) for k, x in d.items()},
           "recovery_s_max": round(max(recovery), 2) if recovery else None,
           "recovery_s": [round(r, 2) for r in recovery],
           "ratios": {k: round(v, 4) for k, v in ratios.items()},
           "frames_received": rx_received, "frames_processed": tx_processed,
           "files": len(files), "exit_codes": codes,
           "rss_mb_last": {k: x.runs[-1]["rss"][-1][1] if x.runs[-1]["rss"] else None
                           for k, x in d.items()}}
    for x in d.values():
        for r in x.runs:
            r["mgr"].close()
    if a.plot:
        _plot_rss(d, t0, a.warmup, a.plot)
    if a.keep:
        out["folder"] = str(tmp)
        (tmp / "rss.json").write_text(json.dumps(
            {k: [r["rss"] for r in x.runs] for k, x in d.items()}))
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
