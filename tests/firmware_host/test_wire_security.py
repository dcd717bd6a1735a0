"""The link under attack, with real UDP sockets and the real receive pipeline.

A sender (a :class:`~vsynth.codec.Packetiser` on a real UDP socket, paced at 25 fps)
talks to ``vsynth-receive``'s pipeline running in-process; an attacker on another socket
forges, replays and redirects.  Also: the daemons refuse to start without a key unless
unauthenticated mode is explicit, and key files that are not keys are configuration errors.
"""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware_host.capture import daemon as capture
from firmware_host.daemon.config import ConfigError
from firmware_host.daemon.keyfile import link_key, read_key_file
from firmware_host.receive import daemon as receive
from firmware_host.receive.sessions import SessionFile
from tools.harness.attack import PacedSender, restart_with_clock_behind
from vsynth.codec import (
    LINK_BITRATE,
    Authenticator,
    Depacketiser,
    Kind,
    Packetiser,
    coding_for_model,
    frame,
    peek,
)

from .conftest import REPO
from .harness import TEST_KEY, Run, free_udp_port, receive_config, wait_until


@pytest.fixture(scope="module")
def table(box_model):
    from vsynth.model import load_model

    return coding_for_model(load_model(box_model), LINK_BITRATE).table


def UdpSender(table, port, key=TEST_KEY):
    return PacedSender(table, port, key)


def _receiver(box_model, port):
    return Run("receive", receive_config(box_model, f"udp://127.0.0.1:{port}?listen=1"))


def test_a_sender_whose_clock_is_60s_behind_the_previous_ones_is_accepted_within_3s(
        box_model, table):
    """A restarted box's clock starts again (from boot, no RTC): behind the previous
    sender's. The clock here is the one the codec reads (the Packetiser's, which also
    stamps every FRAMES packet, timestamps on) and the receiver keeps running: it must
    accept the new sender within one round trip because sessions are random ids with
    counters from zero (vsynth/codec/session.py), whatever the sender's clock says."""
    port = free_udp_port()
    rx = _receiver(box_model, port)
    try:
        r = restart_with_clock_behind(rx.pipe, table, port, TEST_KEY, behind=60.0)
    finally:
        s = rx.finish()
    first, second = r["sessions"]
    assert r["recovery_s"] is not None and r["recovery_s"] <= 3.0, r
    assert first != second and s["receiver"]["sessions"] == 2
    print(f"\na sender 60 s behind the previous one: frames again after "
          f"{r['recovery_s']:.2f} s")


def test_recorded_traffic_replayed_after_a_receiver_restart_is_refused(box_model, table):
    port = free_udp_port()
    rx = _receiver(box_model, port)
    tx = UdpSender(table, port)
    tx.start()
    try:
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > 50, 30)
    finally:
        tx.close()
        rx.finish()
    recorded = list(tx.sent)                       # HELLOs, FRAMES, the HELLO that answered
    assert any(peek(p)[0] == Kind.HELLO for p in recorded)
    rx2 = _receiver(box_model, port)               # restarted: no memory of the session
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(2):
            for p in recorded:
                attacker.sendto(p, ("127.0.0.1", port))
                time.sleep(0.001)
        time.sleep(0.5)
        r = rx2.pipe.depacketiser
        assert r.session is None and r.reply_to is None
        assert rx2.pipe.stats["frames_received"] == 0
        assert r.stats["unanswered_hellos"] > 0 and r.stats["no_session"] > 0
    finally:
        attacker.close()
        s = rx2.finish()
    assert s["frames_received"] == 0


def test_forged_packets_never_change_the_reply_address(box_model, table):
    port = free_udp_port()
    rx = _receiver(box_model, port)
    tx = UdpSender(table, port)
    tx.start()
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.settimeout(0.05)
    try:
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > 25, 30)
        real = tx.address
        link = rx.pipe.link.link
        assert link.peer == real
        forger = Packetiser(table, auth=Authenticator(b"\x01" * 32, "sender"), bundle=1)
        replay = list(tx.sent[-20:])
        for i in range(200):                       # forged HELLO/FRAMES/STATUS, replays
            for p in forger.push(tx.frames[i]) + [forger.status("no_camera", "x"),
                                                  forger.hello(), replay[i % len(replay)],
                                                  os.urandom(12)]:
                attacker.sendto(p, ("127.0.0.1", port))
            if i % 20 == 0:
                assert link.peer == real
            time.sleep(0.002)
        time.sleep(0.3)
        assert link.peer == real and rx.pipe.depacketiser.reply_to == real
        got = []
        while True:
            try:
                got.append(attacker.recv(2048))
            except OSError:
                break
        # the attacker hears only rate-limited challenges, never a keyframe request
        assert all(peek(p)[0] == Kind.CHALLENGE for p in got)
        assert len(got) <= 12
        assert rx.pipe.depacketiser.session == tx.packetiser.session
        n = rx.pipe.stats["frames_received"]
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > n + 10, 5)
    finally:
        attacker.close()
        tx.close()
        rx.finish()


def test_status_with_control_characters_is_logged_escaped(box_model, table, caplog):
    port = free_udp_port()
    rx = _receiver(box_model, port)
    tx = UdpSender(table, port)
    tx.start()
    try:
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > 10, 30)
        with caplog.at_level(logging.WARNING, logger="vsynth.receive"):
            tx.send([tx.packetiser.status("no_camera", "gone\nvsynth.receive: ERROR: forged"
                                      "\x1b[2J\r")])
            assert wait_until(lambda: rx.pipe.remote_status == "no_camera", 5)
    finally:
        tx.close()
        rx.finish()
    lines = [r.getMessage() for r in caplog.records if "sender status" in r.getMessage()]
    assert lines and all("\n" not in m and "\x1b" not in m and "\r" not in m for m in lines)
    assert any("gone\\nvsynth.receive: ERROR: forged\\x1b[2J\\r" in m for m in lines)


# --- starting without a key -------------------------------------------------------------

def _toml(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("main", [capture.main, receive.main], ids=["capture", "receive"])
def test_daemons_refuse_to_start_without_a_key(main, tmp_path, caplog):
    cfg = _toml(tmp_path, '[link]\nkey_file = ""\nurl = "udp://127.0.0.1:9"\n'
                if main is capture.main else '[link]\nkey_file = ""\n')
    with caplog.at_level(logging.INFO):
        assert main(["-c", cfg, "--check-config"]) == 78
    assert "allow_unauthenticated" in caplog.text and "not be authenticated" in caplog.text
    caplog.clear()
    cfg = _toml(tmp_path, '[link]\nkey_file = ""\nallow_unauthenticated = true\n'
                'url = "udp://127.0.0.1:9"\n' if main is capture.main else
                '[link]\nkey_file = ""\nallow_unauthenticated = true\n')
    with caplog.at_level(logging.INFO):
        assert main(["-c", cfg, "--check-config"]) == 0
    assert "UNAUTHENTICATED LINK" in caplog.text


def test_unkeyed_daemon_exits_78_with_one_clear_line(tmp_path):
    cfg = _toml(tmp_path, '[link]\nkey_file = ""\n[output]\nurl = "null:"\n')
    r = subprocess.run([sys.executable, "-m", "firmware_host.receive", "-c", cfg],
                       cwd=REPO, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 78, r.stderr
    assert "bad configuration: link.key_file is empty" in r.stderr


def _bad_keys(tmp_path):
    fifo = tmp_path / "fifo.key"
    os.mkfifo(fifo)
    big = tmp_path / "big.key"
    big.write_text("00" * 5000)
    text = tmp_path / "text.key"
    text.write_text("not a key at all\n")
    short = tmp_path / "short.key"
    short.write_text("abcd\n")
    folder = tmp_path / "folder.key"
    folder.mkdir()
    return [(fifo, "FIFO"), (big, "at most 4096"), (text, "not valid hex"),
            (short, "at least 16"), (folder, "not a regular file"),
            (tmp_path / "nowhere" / "k", "folder does not exist")]


@pytest.mark.parametrize("main", [capture.main, receive.main], ids=["capture", "receive"])
def test_bad_key_files_are_configuration_errors(main, tmp_path, caplog):
    for path, why in _bad_keys(tmp_path):
        caplog.clear()
        cfg = _toml(tmp_path, f'[link]\nkey_file = "{path}"\n')
        t0 = time.monotonic()
        with caplog.at_level(logging.ERROR):
            assert main(["-c", cfg, "--check-config"]) == 78, why
        assert why in caplog.text and str(path) in caplog.text
        assert time.monotonic() - t0 < 30          # a FIFO never blocks the read


def test_key_file_created_at_first_start_with_mode_0600(tmp_path, caplog):
    path = tmp_path / "link.key"
    log = logging.getLogger("vsynth.test")
    with caplog.at_level(logging.INFO):
        with pytest.raises(ConfigError, match="will be created at first start; copy it to "
                                              "the other end first"):
            link_key(str(path), False, log, create=False)   # --check-config: an error
        assert not path.exists()                       # --check-config creates nothing
        key = link_key(str(path), False, log)
    assert path.stat().st_mode & 0o777 == 0o600 and len(key) == 32
    assert read_key_file(path) == key and "copy this file" in caplog.text
    assert link_key(str(path), False, log) == key   # the second start reads it
    r = subprocess.run([sys.executable, "-m", "firmware_host.daemon.keyfile", str(path)],
                       cwd=REPO, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 78 and "already exists" in r.stderr   # never overwritten


def test_one_way_link_refuses_a_replayed_session_after_a_restart(table, tmp_path):
    """No back channel: a persisted record of accepted sessions replaces the challenge."""
    path = tmp_path / "sessions"
    s = Packetiser(table, auth=Authenticator(TEST_KEY, "sender"), bundle=2)
    z = np.repeat(table.mean[None], 20, axis=0)
    recorded = b"".join(frame(p) for f in z for p in s.push(f))
    r = Depacketiser(table, auth=Authenticator(TEST_KEY, "receiver"), sessions=SessionFile(path))
    assert sum(len(e.frames) for e in r.feed(recorded) if hasattr(e, "frames")) == 20
    assert path.read_text().strip() == f"{s.session:016x}"
    again = Depacketiser(table, auth=Authenticator(TEST_KEY, "receiver"),
                         sessions=SessionFile(path))          # restarted, the record on disk
    assert not [e for e in again.feed(recorded) if hasattr(e, "frames")]
    assert again.session is None and again.stats["known_sessions_refused"] >= 1
    s2 = Packetiser(table, auth=Authenticator(TEST_KEY, "sender"), bundle=2)   # a new start
    ev = again.feed(b"".join(frame(p) for f in z for p in s2.push(f)))
    assert sum(len(e.frames) for e in ev if hasattr(e, "frames")) == 20
    bad = tmp_path / "bad"
    bad.write_text("zz\n")
    with pytest.raises(ConfigError, match="not a session record"):
        SessionFile(bad)
    cfg = _toml(tmp_path, f'[link]\nkey_file = ""\nallow_unauthenticated = true\n'
                f'sessions_file = "{bad}"\n')
    assert receive.main(["-c", cfg, "--check-config"]) == 78
