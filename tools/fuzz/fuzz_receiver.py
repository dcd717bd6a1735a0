"""Coverage-guided fuzzing of the receiver with atheris (optional dependency).

    PYTHONPATH=. python tools/fuzz/fuzz_receiver.py -max_total_time=120 -timeout=5 \
        -rss_limit_mb=1024 [CORPUS_DIR]

Each input is split by its first byte into a mode: raw byte stream (``Receiver.feed``),
one datagram, or a mutated valid stream.  The receiver starts synchronised (HELLO and a
keyframe already fed) so deep decoder paths are reachable.  A crash is any exception out of
the receiver, an internal error counter above zero, or a decoded frame that is not finite.
"""

from __future__ import annotations

import logging
import sys

import atheris
import numpy as np

from tools.harness.synthetic import smooth_trajectory

with atheris.instrument_imports(include=["vsynth"]):
    from vsynth.codec import CodecTable, FramesEvent, Receiver, Sender, frame

STD = 3.0 * 0.85 ** np.arange(25)
TABLE = CodecTable.build("fuzz-model", STD)
_s = Sender(TABLE, bundle=4)
PKTS = [p for f in smooth_trajectory(STD, 12, seed=1) for p in _s.push(f)]
PREFIX = PKTS[:2]   # HELLO + first bundle


def one_input(data: bytes) -> None:
    if not data:
        return
    r = Receiver(TABLE)
    for p in PREFIX:
        r.feed_datagram(p)
    mode, body = data[0] % 3, data[1:]
    if mode == 0:
        events = r.feed(body)
    elif mode == 1:
        events = r.feed_datagram(body)
    else:
        events = r.feed(b"\x00" + frame(body[:1024]) if body else b"")
        for p in PKTS[2:]:
            events += r.feed_datagram(p)
    for e in events:
        if isinstance(e, FramesEvent) and not np.all(np.isfinite(e.frames)):
            raise AssertionError("non-finite decoded frame")
    if r.stats["internal_errors"]:
        raise AssertionError(f"internal error: {r.stats}")
    if len(r.deframer._buf) > 1100:
        raise AssertionError("deframer buffer unbounded")


if __name__ == "__main__":
    logging.disable(logging.WARNING)     # refusals are logged; keep the fuzzer fast
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
