#!/usr/bin/env python3
"""The hostile round: the attacks and operator mistakes of the hardening issue, measured.

    python tools/bench/hostile.py --data ../shared/data [--out DIR] [--flood-s 60]
        [--only NAME,...]

Each part runs the shipped daemons as processes on loopback (or, where it says so, the
receive pipeline or the codec in-process with the real key), reusing the hostile peer of
:mod:`tools.harness.attack` and the bad configurations of
:mod:`tools.harness.badconfigs`:

``flood``      a receiver with no sender yet takes forged datagrams (wrong key, another
               format version, random bytes) for ``--flood-s`` s at 2000/s from one
               source: ``log_lines_per_min_under_flood`` (target <= 20)
``attack``     :func:`~tools.harness.attack.attack_receiver`: ``forged_accepted``,
               ``replayed_accepted``, ``reply_hijacked`` (targets 0)
``restart``    a sender restarted while 10000 forged datagrams/s come from another source:
               ``restart_accept_s_under_flood_10k``, from its first packet to the
               receiver's first keyframe request under its session (target <= 1 s)
``replay``     recorded CHALLENGEs replayed to a sender every 0.35 s, 10 % loss each way
               (in-process): ``challenge_replay_keyframes_refused`` (target 0)
``forgery``    one FRAMES packet forged with the real key (in-process), the worst of where
               it lands and what it carries: ``forgery_freeze_frames`` (target <= 6)
``slowloris``  8 connections to the live view sending a byte every 2 s, reconnecting when
               cut, while a page polls ``/state`` twice a second for 20 s:
               ``slowloris_503_s`` (seconds of 503 or no answer; target 0)
``configs``    the sweep: ``bad_configs_total``, ``bad_configs_passed_check`` (target 0),
               ``bad_configs_traceback`` (0), ``check_start_disagree`` (0),
               ``insecure_key_accepted`` (0)

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from firmware_host.receive.settings import ReceiveSettings  # noqa: E402
from tools.harness.attack import (  # noqa: E402
    PacedSender,
    attack_receiver,
    challenge_replay,
    forgery_freeze,
    threaded_receiver,
)
from tools.harness.badconfigs import CASES, run_case  # noqa: E402
from tools.harness.daemons import Receiver  # noqa: E402
from vsynth.codec import LINK_BITRATE, coding_for_model  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.paths import default_model_path  # noqa: E402

PARTS = ("flood", "attack", "restart", "replay", "forgery", "slowloris", "configs")


def _flood_process(port: int, rate: float, seconds: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tools.harness.attack", "flood", str(port),
                             str(rate), str(seconds)], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def log_flood(out: Path, clip: Path, seconds: float) -> dict:
    rx = Receiver(out / "flood", clip)
    try:
        before = len(rx.lines())
        p = _flood_process(rx.port, 2000, seconds)
        sent = json.loads(p.communicate(timeout=seconds + 60)[0].strip().splitlines()[-1])
        time.sleep(0.5)
        lines = rx.lines()[before:]
    finally:
        rx.close()
    return {"log_lines_per_min_under_flood": round(len(lines) * 60.0 / seconds, 1),
            "flood_datagrams": sent["sent"], "flood_s": seconds,
            "flood_log_sample": lines[:3]}


def attack(table, key: bytes) -> dict:
    def start(port):
        return threaded_receiver(ReceiveSettings(), port, str(_key_file(key)))

    res = attack_receiver(start, table, key)
    return {k: res[k] for k in ("forged_accepted", "replayed_accepted", "reply_hijacked",
                                "clock_step_recovery_s", "forged_sent", "replayed_sent")}


def _key_file(key: bytes) -> Path:
    d = Path(tempfile.mkdtemp(prefix="hostile-key-"))
    p = d / "link.key"
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    os.write(fd, key.hex().encode() + b"\n")
    os.close(fd)
    return p


def restart_under_flood(out: Path, clip: Path, table, rate: float = 10000) -> dict:
    rx = Receiver(out / "restart", clip)
    flood = None
    try:
        first = PacedSender(table, rx.port, rx.key)
        first.start()
        deadline = time.monotonic() + 30
        while first.packetiser.stats["keyframe_requests"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(1.0)
        first.close()
        flood = _flood_process(rx.port, rate, 12.0)
        time.sleep(3.0)                     # the flood is on (the flooder has started)
        tx = PacedSender(table, rx.port, rx.key)
        t0 = time.monotonic()
        tx.start()
        accepted = None
        while time.monotonic() < t0 + 8.0:
            if tx.packetiser.stats["keyframe_requests"] > 0:
                accepted = time.monotonic() - t0
                break
            time.sleep(0.002)
        tx.close()
        sent = json.loads(flood.communicate(timeout=60)[0].strip().splitlines()[-1])["sent"]
    finally:
        if flood is not None and flood.poll() is None:
            flood.kill()
        rx.close()
    return {"restart_accept_s_under_flood_10k": None if accepted is None else
            round(accepted, 3), "restart_flood_rate": round(sent / 12.0)}


def slowloris(out: Path, clip: Path, seconds: float = 20.0) -> dict:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    rx = Receiver(out / "slowloris", clip, f"http://127.0.0.1:{port}/")
    stop = threading.Event()
    cuts = [0]

    def slow():
        while not stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
                    for b in b"GET /state HTTP/1.1\r\nHost: x\r\n":
                        c.sendall(bytes([b]))
                        if stop.wait(2.0):
                            break
            except OSError:
                cuts[0] += 1            # cut by the server (deadline, or a new client)

    slow_threads = [threading.Thread(target=slow, daemon=True) for _ in range(8)]
    for t in slow_threads:
        t.start()
    time.sleep(3.0)                               # every slot is taken by now
    bad = polls = 0
    try:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            polls += 1
            try:
                c = socket.create_connection(("127.0.0.1", port), timeout=3)
                c.settimeout(3)
                c.sendall(b"GET /state HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                if not c.recv(64).startswith(b"HTTP/1.1 200"):
                    bad += 1
                c.close()
            except OSError:
                bad += 1
            time.sleep(0.5)
    finally:
        stop.set()
        for t in slow_threads:
            t.join(5)
        rx.close()
    return {"slowloris_503_s": bad * 0.5, "slowloris_polls": polls,
            "slowloris_cut": cuts[0]}


def config_sweep(out: Path, clip: Path) -> dict:
    folder = out / "configs"
    with ThreadPoolExecutor(2) as ex:
        res = list(ex.map(lambda ic: run_case(ic[1], folder / f"case{ic[0]:02d}", clip),
                          enumerate(CASES)))
    bad = [(c, r) for c, r in zip(CASES, res, strict=True) if c.bad]
    passed = [r["name"] for c, r in bad if r["check"] != 78 or c.match not in
              (r["check_line"] or "")]
    disagree = [r["name"] for r in res if r["start"] not in (None, 0) and
                (r["check"] != r["start"] or r["check_line"] != r["start_line"])
                or r["check"] not in (0, 78)]
    keys = [r for c, r in bad if "key file mode" in c.name]
    return {"bad_configs_total": len(bad), "bad_configs_passed_check": len(passed),
            "bad_configs_traceback": sum(r["traceback"] for r in res),
            "check_start_disagree": len(disagree),
            "insecure_key_accepted": sum(r["check"] != 78 or r["start"] != 78 for r in keys),
            "configs_passed": passed, "configs_disagree": disagree,
            "check_s_max": max(r["check_s"] for r in res)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="shared data (grid_s1 clips)")
    ap.add_argument("--out", type=Path, default=None, help="work folder (default: a new "
                                                           "temporary one)")
    ap.add_argument("--flood-s", type=float, default=60.0, help="seconds of log flood")
    ap.add_argument("--only", default=",".join(PARTS), help=f"parts ({', '.join(PARTS)})")
    a = ap.parse_args(argv)
    # absolute: a camera URL file://../x would name a host ".."
    clips = sorted((a.data.resolve() / "grid_s1" / "video").glob("*.mpg"))
    if not clips:
        ap.error(f"{a.data}/grid_s1/video has no clips")
    out = a.out or Path(tempfile.mkdtemp(prefix="vsynth-hostile-"))
    out.mkdir(parents=True, exist_ok=True)
    table = coding_for_model(load_model(default_model_path()), LINK_BITRATE).table
    key = bytes(range(64, 96))
    parts = a.only.split(",")
    res: dict = {}
    t0 = time.monotonic()
    runs = {"flood": lambda: log_flood(out, clips[0], a.flood_s),
            "attack": lambda: attack(table, key),
            "restart": lambda: restart_under_flood(out, clips[0], table),
            "replay": lambda: {"challenge_replay_keyframes_refused": challenge_replay(
                table, key)["keyframe_requests_refused"]},
            "forgery": lambda: (lambda f: {"forgery_freeze_frames": f["freeze_frames"],
                                           "forgery_cases": f["cases"]})(
                forgery_freeze(table, key)),
            "slowloris": lambda: slowloris(out, clips[0]),
            "configs": lambda: config_sweep(out, clips[0])}
    for name in PARTS:
        if name in parts:
            t = time.monotonic()
            res.update(runs[name]())
            print(f"{name}: {time.monotonic() - t:.0f} s", file=sys.stderr, flush=True)
    res["bench_s"] = round(time.monotonic() - t0)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
