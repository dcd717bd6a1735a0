"""A real pty serial pair at 19200 baud: framed packets through pyserial, end to end."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from firmware_host.link import open_link
from tools.harness.soak import run_soak
from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, TableSettings

BAUD = 19200
STD = 3.0 * 0.85 ** np.arange(25)
TABLE = CodecTable.build("pty-model", STD, TableSettings(bitrate=1300))

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs os.openpty")


class Line:
    """Two ptys joined by a relay that forwards master to master at ``baud`` (8N1)."""

    def __init__(self, baud: int = BAUD, ber: float = 0.0, seed: int = 0) -> None:
        from firmware_host.link import Impairment
        self.imp = Impairment(ber=ber, seed=seed)
        self.a_master, a_slave = os.openpty()
        self.b_master, b_slave = os.openpty()
        self.a_name, self.b_name = os.ttyname(a_slave), os.ttyname(b_slave)
        self._slaves = (a_slave, b_slave)
        self.byte_time = 10.0 / baud
        self.stop = threading.Event()
        self.moved = [0, 0]
        self.threads = [threading.Thread(target=self._relay, args=(self.a_master, self.b_master,
                                                                   0), daemon=True),
                        threading.Thread(target=self._relay, args=(self.b_master, self.a_master,
                                                                   1), daemon=True)]
        for t in self.threads:
            t.start()

    def _relay(self, src: int, dst: int, k: int) -> None:
        import select
        next_t = time.monotonic()
        while not self.stop.is_set():
            r, _, _ = select.select([src], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(src, 256)
            except OSError:
                return
            for i in range(0, len(data), 16):     # pace in 16-byte slices
                chunk = data[i:i + 16]
                next_t = max(next_t, time.monotonic()) + len(chunk) * self.byte_time
                time.sleep(max(0.0, next_t - time.monotonic()))
                os.write(dst, self.imp.corrupt(chunk) if k == 0 else chunk)
                self.moved[k] += len(chunk)

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(1.0)
        for fd in (self.a_master, self.b_master, *self._slaves):
            os.close(fd)


@pytest.fixture
def line():
    ln = Line()
    yield ln
    ln.close()


def test_pty_pair_end_to_end_identical(line):
    track = smooth_trajectory(STD, 75, rho=0.9, order=2, seed=4)   # 3 s at 25 fps
    tx = open_link(f"serial://{line.a_name}?baud={BAUD}&write_timeout=0.5")
    rx = open_link(f"serial://{line.b_name}?baud={BAUD}&write_timeout=0.5")
    try:
        t0 = time.monotonic()
        res = run_soak(TABLE, track, tx, rx, bundle=4, recv_timeout=0.0, real_time=True)
        elapsed = time.monotonic() - t0
    finally:
        tx.close()
        rx.close()
    assert res["identical"], res
    assert res["receiver"]["lost_frames"] == 0 and tx.stats["dropped"] == 0
    # the relay really paced: bytes moved take at least their line time
    assert elapsed >= line.moved[0] * line.byte_time * 0.9


def test_pty_line_with_bit_errors_never_shows_a_wrong_frame():
    line = Line(ber=1e-3, seed=1)
    track = smooth_trajectory(STD, 75, rho=0.9, order=2, seed=6)
    tx = open_link(f"serial://{line.a_name}?baud={BAUD}")
    rx = open_link(f"serial://{line.b_name}?baud={BAUD}")
    try:
        res = run_soak(TABLE, track, tx, rx, bundle=1, real_time=True)
    finally:
        tx.close()
        rx.close()
        line.close()
    assert line.imp.stats["bit_flips"] >= 3      # packets are short: few bytes to flip
    assert res["wrong_frames"] == 0 and res["receiver"]["internal_errors"] == 0
    assert 0 < res["decoded"] < len(track)
    d = rx.deframer.stats
    assert d["crc_errors"] + d["cobs_errors"] + d["short"] > 0
    # the link's stats (summed into the daemons' stats files) carry the framing errors
    assert all(rx.stats[k] == d[k] for k in ("crc_errors", "cobs_errors", "short",
                                             "oversize", "bytes_discarded"))


def test_slow_line_never_blocks_the_producer(line):
    tx = open_link(f"serial://{line.a_name}?baud={BAUD}&queue=8&write_timeout=0.5")
    try:
        pkt = bytes(range(1, 200))
        t0 = time.monotonic()
        for _ in range(200):          # 40 kB into a 1.9 kB/s line
            tx.send(pkt)
        assert time.monotonic() - t0 < 0.5
        assert tx.stats["dropped"] > 150
    finally:
        tx.close()


def test_write_timeout_when_nobody_reads():
    master, slave = os.openpty()
    tx = open_link(f"serial://{os.ttyname(slave)}?baud={BAUD}&write_timeout=0.2&queue=4")
    try:
        deadline = time.monotonic() + 10
        while tx.stats["write_timeouts"] == 0 and time.monotonic() < deadline:
            tx.send(b"\x01" * 1000)
            time.sleep(0.01)
        assert tx.stats["write_timeouts"] > 0
    finally:
        tx.close()
        os.close(master)
        os.close(slave)


def test_bad_serial_urls():
    from firmware_host.link import LinkError
    with pytest.raises(LinkError, match="unknown option"):
        open_link("serial:///dev/null?bauds=9600")
    with pytest.raises(LinkError):
        open_link("serial:///dev/does-not-exist-vsynth")
    with pytest.raises(LinkError, match="baud"):
        open_link("serial:///dev/null?baud=fast")
