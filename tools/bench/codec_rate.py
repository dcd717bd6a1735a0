"""Rate of the face-parameter codec on synthetic smooth trajectories.

    python tools/bench/codec_rate.py [--frames 3000] [--bitrate 1300]

For 20, 25 and 30 parameters with eigenvalue-like stds and AR(1) / AR(2) trajectories,
prints the measured payload bits a frame (range-coded bytes only), the on-the-wire bits a
frame for bundles of 1, 2, 4, 5 frames (msgpack header, optional 8-byte tag, COBS + CRC +
delimiter), and the parameter-space SNR (signal power over quantisation-error power,
in dB; the lead measures rendered PSNR on real tracks).  Two step choices: the Gaussian
rate model alone (``model``) and bisection on the first half of the track (``train``,
evaluated on the second half).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tools.harness.synthetic import smooth_trajectory  # noqa: E402
from vsynth.codec import (  # noqa: E402
    Authenticator,
    CodecTable,
    Packetiser,
    TableSettings,
    encode_track,
    fit_table,
    frame,
)


def code(table, x, bundle=4):
    y, nbytes = encode_track(table, x, bundle)
    snr = 10 * np.log10(np.sum((x - x.mean(0)) ** 2) / np.sum((y - x) ** 2))
    return 8.0 * nbytes / len(x), snr


def wire(table, x, bundle, key=None, stream=True):
    now = [0.0]
    s = Packetiser(table, bundle=bundle, auth=Authenticator(key, "sender") if key else None,
               hello_interval=5.0, clock=lambda: now[0])
    total = 0
    for f in x:
        now[0] += 1.0 / table.fps
        for p in s.push(f):
            total += len(frame(p)) if stream else len(p) + 28   # IPv4 + UDP headers
    return 8.0 * total / len(x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--bitrate", type=float, default=1300.0)
    a = ap.parse_args()
    target = a.bitrate / 25
    print(f"target {a.bitrate:g} bit/s at 25 fps = {target:.1f} bits/frame payload\n")
    print(f"{'n':>3} {'trajectory':<14} {'lag1':>5} | {'model b/f':>9} {'SNR':>5} | "
          f"{'train b/f':>9} {'SNR':>5} | wire b/f serial, bundle 1/2/4/5 | +hmac b=4 | udp b=4")
    for n in (20, 25, 30):
        std = 3.0 * 0.85 ** np.arange(n)
        for rho, order in ((0.9, 1), (0.95, 1), (0.8, 2), (0.9, 2)):
            x = smooth_trajectory(std, a.frames, rho=rho, order=order, seed=n)
            lag1 = np.mean([np.corrcoef(x[1:, k], x[:-1, k])[0, 1] for k in range(n)])
            tm = CodecTable.build("bench", std, TableSettings(bitrate=a.bitrate,
                                                              rho=float(lag1)))
            bm, sm = code(tm, x)
            half = len(x) // 2
            tt = fit_table("bench", std, x[:half], TableSettings(bitrate=a.bitrate))
            bt, st = code(tt, x[half:])
            w = [wire(tt, x[half:], b) for b in (1, 2, 4, 5)]
            wk = wire(tt, x[half:], 4, key=bytes(32))
            wu = wire(tt, x[half:], 4, stream=False)
            print(f"{n:>3} AR({order}) rho={rho:<4} {lag1:5.3f} | {bm:9.1f} {sm:5.1f} | "
                  f"{bt:9.1f} {st:5.1f} | " + " ".join(f"{v:6.1f}" for v in w)
                  + f"       | {wk:7.1f}  | {wu:6.1f}")


if __name__ == "__main__":
    main()
