"""UDP on loopback, end to end; and the other link URLs."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_host.link import LinkError, open_link
from tools.harness.soak import run_soak
from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import CodecTable, TableSettings

STD = 3.0 * 0.85 ** np.arange(25)
TABLE = CodecTable.build("udp-model", STD, TableSettings(bitrate=1300))
TRACK = smooth_trajectory(STD, 200, rho=0.9, order=2, seed=5)


@pytest.mark.parametrize("bundle", [1, 4])
@pytest.mark.parametrize("key", [None, bytes(range(32))], ids=["plain", "hmac"])
def test_udp_loopback_identical(bundle, key):
    rx = open_link("udp://@127.0.0.1:0")
    tx = open_link(f"udp://127.0.0.1:{rx.address[1]}")
    try:
        res = run_soak(TABLE, TRACK, tx, rx, bundle=bundle, key=key, recv_timeout=0.02)
    finally:
        tx.close()
        rx.close()
    assert res["identical"], res
    assert res["receiver"]["auth_failures"] == 0
    # with a key the session starts after one challenge round trip (one bundle or two)
    assert res["start_frames_lost"] <= (2 * bundle if key else 0)


def test_udp_repeat_duplicates_are_harmless():
    rx = open_link("udp://@127.0.0.1:0")
    tx = open_link(f"udp://127.0.0.1:{rx.address[1]}?repeat=2")
    try:
        res = run_soak(TABLE, TRACK[:50], tx, rx, bundle=2, key=bytes(range(32)),
                       recv_timeout=0.02)
    finally:
        tx.close()
        rx.close()
    assert res["identical"] and res["receiver"]["replays"] >= 20


def test_udp_drops_oversize_and_garbage():
    rx = open_link("udp://@127.0.0.1:0?max_packet=100")
    tx = open_link(f"udp://127.0.0.1:{rx.address[1]}")
    try:
        tx.send(b"x" * 500)
        tx.send(b"ok")
        got = []
        for _ in range(20):
            got += rx.recv(0.05)
            if got:
                break
        assert got == [b"ok"] and rx.stats["oversize"] == 1
    finally:
        tx.close()
        rx.close()


def test_file_link_records_and_replays(tmp_path):
    path = tmp_path / "cap.vsl"
    w = open_link(f"file://{path}?mode=w")
    pk = [bytes([i]) * (i + 1) for i in range(1, 50)]
    for p in pk:
        w.send(p)
    w.close()
    r = open_link(f"file://{path}")
    got = []
    while not r.eof:
        got += r.recv()
    r.close()
    assert got == pk


def test_loop_echo_and_bad_urls():
    lk = open_link("loop://")
    lk.send(b"abc")
    assert lk.recv() == [b"abc"]
    for bad in ("nope://x", "udp://127.0.0.1", "loop://?ber=1e-3", "loop://?colour=red",
                "file:///nonexistent-dir/x?mode=r", "udp://h:1?x=1&x=2"):
        with pytest.raises(LinkError):
            open_link(bad)


def test_udp_bind_address_and_reply_address_set_only_on_request():
    rx = open_link("udp://127.0.0.1:0?listen=1")
    tx = open_link(f"udp://127.0.0.1:{rx.address[1]}?bind=127.0.0.1")
    other = open_link(f"udp://127.0.0.1:{rx.address[1]}?bind=127.0.0.1:0")
    try:
        assert tx.address[0] == "127.0.0.1" and tx.address[1] > 0
        tx.send(b"\x80\x00hello")
        other.send(b"\x80\x00forged")
        got = rx.recv_from(0.5)
        got += rx.recv_from(0.2) if len(got) < 2 else []
        assert {a for _, a in got} == {tx.address, other.address}
        assert rx.peer is None                 # receiving never sets the reply address
        rx.send(b"x")
        assert rx.stats["dropped"] == 1
        rx.set_peer(tx.address)
        rx.send(b"reply")
        assert tx.recv(0.5) == [b"reply"] and other.recv(0.05) == []
    finally:
        for link in (rx, tx, other):
            link.close()
