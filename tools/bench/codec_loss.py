"""Loss and corruption soak: how much of a track survives, and that nothing wrong is shown.

    python tools/bench/codec_loss.py [--frames 2500]

Runs a synthetic 25-parameter track (AR(2), lag-1 correlation 0.994) through
``loop_pair`` links with random and bursty packet loss and with bit errors on the framed
byte stream, with and without HMAC, with and without the back channel (KEYFRAME_REQUEST
with the last decoded frame -> recovery bundle).  Prints the fraction of frames decoded,
the playout states, and ``wrong`` = decoded frames that differ from the sender's
reconstruction (must be 0).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from firmware_host.link import Link, loop_pair  # noqa: E402
from tools.harness.soak import run_soak  # noqa: E402
from tools.harness.synthetic import smooth_trajectory  # noqa: E402
from vsynth.codec import CodecTable, TableSettings  # noqa: E402


class _OneWay(Link):
    """Wraps a link end and discards what is sent on it (no back channel)."""

    def __init__(self, inner: Link) -> None:
        super().__init__()
        self.inner, self.stream = inner, inner.stream

    def send(self, packet: bytes) -> None:
        pass

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        return self.inner.recv(timeout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=2500)
    a = ap.parse_args()
    std = 3.0 * 0.85 ** np.arange(25)
    table = CodecTable.build("bench", std, TableSettings(bitrate=1300))   # keyframe every 25
    x = smooth_trajectory(std, a.frames, rho=0.9, order=2, seed=1)
    cases = [(f"loss={p}&burst={b}", 2) for p in (0.05, 0.1, 0.2) for b in (1, 4)]
    cases += [(f"stream=1&ber={e}", bb) for e in (1e-4, 1e-3) for bb in (1, 4)]
    cases += [("loss=0.2&repeat=2", 2), ("stream=1&ber=0.001&repeat=2", 1),
              ("stream=1&ber=0.001&repeat=2", 4)]
    print(f"{'channel':<22} {'bundle':>6} {'auth':>5} {'back':>5} | {'decoded':>7} "
          f"{'interp':>6} {'held':>5} {'decay':>5} {'lost':>5} | {'wrong':>5} "
          f"{'recov':>5} {'keyreq':>6} | wire b/f")
    for ch, bundle in cases:
        for key in (None, bytes(32)):
            for back in (True, False):
                tx, rx = loop_pair(f"loop://?{ch}&seed=2")
                if not back:
                    rx = _OneWay(rx)
                r = run_soak(table, x, tx, rx, bundle=bundle, key=key)
                pl = r["playout"]
                n = r["frames"]
                print(f"{ch:<22} {bundle:>6} {'hmac' if key else '-':>5} "
                      f"{'yes' if back else 'no':>5} | {r['decoded'] / n:7.1%} "
                      f"{pl['interpolated'] / n:6.1%} {pl['held'] / n:5.1%} "
                      f"{pl['decaying'] / n:5.1%} {pl['link_lost'] / n:5.1%} | "
                      f"{r['wrong_frames']:>5} {r['sender']['recoveries']:>5} "
                      f"{r['sender']['keyframe_requests']:>6} | {r['wire_bits_per_frame']:.0f}")


if __name__ == "__main__":
    main()
