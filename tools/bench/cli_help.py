#!/usr/bin/env python3
"""Benchmark the command line's start-up: `vsynth --help` and every `vsynth COMMAND --help`.

    python tools/bench/cli_help.py [--repeats 7] [--data DIR (unused)]

Each help runs in a fresh interpreter (as a user types it), ``--repeats`` times; reported
per command are the median wall-clock and CPU time (the child's user + system time) and
the heavy libraries it imported (none expected). Target: every help under 0.3 s wall.
The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TARGET_S = 0.3
_PROBE = ("import sys; from vsynth.cli import main; main(sys.argv[1:] + ['--help']); "
          "print(','.join(m for m in ('scipy', 'matplotlib', 'av', 'dlib', 'cv2') "
          "if m in sys.modules), file=sys.stderr)")


def time_help(argv: list[str], repeats: int) -> dict:
    """Median wall and CPU seconds of ``vsynth ARGV --help`` in fresh interpreters."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    walls, cpus, heavy = [], [], ""
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", _PROBE, *argv], env=env, cwd=REPO,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        walls.append(time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        heavy = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    return {"wall_s": round(statistics.median(walls), 3),
            "cpu_s": round(statistics.median(cpus), 3), "heavy_imports": heavy}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--data", help="unused (no data needed)")
    args = p.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from vsynth.cli import COMMANDS

    results = {"(top)": time_help([], args.repeats)}
    for name in COMMANDS:
        results[name] = time_help([name], args.repeats)
    worst = max(results.items(), key=lambda kv: kv[1]["wall_s"])
    heavy = sorted({r["heavy_imports"] for r in results.values()} - {""})
    for name, r in results.items():
        print(f"vsynth {name if name != '(top)' else ''} --help: {r['wall_s']:.3f} s wall, "
              f"{r['cpu_s']:.3f} s CPU {r['heavy_imports']}", file=sys.stderr)
    print(json.dumps({"target_wall_s": TARGET_S, "worst": worst[0],
                      "worst_wall_s": worst[1]["wall_s"],
                      "median_wall_s": statistics.median(r["wall_s"] for r in results.values()),
                      "median_cpu_s": statistics.median(r["cpu_s"] for r in results.values()),
                      "met": worst[1]["wall_s"] < TARGET_S,
                      "heavy_imports": heavy,
                      "load": os.getloadavg()[0], "per_command": results}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
