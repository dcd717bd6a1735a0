"""The hostile round, one test a finding: log floods before a session, CHALLENGEs replayed
to the sender, challenge starvation by a flood, one lucky forgery, a slowloris on the live
view, key files, bad configurations, a FIFO as the configuration file. Each runs real
processes, real sockets or real files and asserts the fixed behaviour."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import pytest

from firmware_host.capture import daemon as capture
from firmware_host.receive import daemon as receive
from firmware_host.receive.liveview import MAX_CLIENTS, LiveView
from tools.harness.attack import (
    PacedSender,
    challenge_replay,
    flood,
    forged_datagrams,
    forgery_freeze,
)
from tools.harness.badconfigs import CASES, run_case
from tools.harness.daemons import Receiver
from vsynth.codec import Authenticator, Frames, Kind, Packet, context, pack_packet, peek
from vsynth.codec.depacketiser import MAX_AHEAD

from .conftest import REPO
from .harness import TEST_KEY, Run, free_udp_port, receive_config, wait_until


@pytest.fixture(scope="module")
def table(box_model):
    from vsynth.codec import LINK_BITRATE, coding_for_model
    from vsynth.model import load_model

    return coding_for_model(load_model(box_model), LINK_BITRATE).table


@pytest.fixture(scope="module")
def clip(grid_dir):
    return sorted((grid_dir / "video").glob("*.mpg"))[0]


def test_a_flood_before_any_session_logs_a_few_lines(tmp_path, clip, table):
    """6000 forged datagrams (wrong key, other version, random) from one source at a
    receiver with no sender: at most one line a kind (two kinds can be caused)."""
    rx = Receiver(tmp_path, clip)
    try:
        before = len(rx.lines())
        sent = flood(rx.port, 2000, 3.0, datagrams=forged_datagrams(table, 3000))
        time.sleep(0.5)
        lines = rx.lines()[before:]
    finally:
        rx.close()
    assert sent >= 5000
    assert 1 <= len(lines) <= 2, lines
    assert all("from 127.0.0.1:" in ln for ln in lines)
    stats_kinds = {ln.split("receiver: ")[1].split(":")[0] for ln in lines}
    assert stats_kinds <= {"auth_failed", "version_mismatch"}


def test_challenges_replayed_to_the_sender_change_nothing(box_model, table):
    """An attacker pokes the receiver for CHALLENGEs and replays them to the sender's
    socket: its link hears only the receiver; replayed (in-process, as from the
    receiver's address) none of the receiver's keyframe requests is refused."""
    port = free_udp_port()
    rx = Run("receive", receive_config(box_model, f"udp://127.0.0.1:{port}?listen=1"))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.settimeout(0.3)
    heard = []
    for _ in range(10):                           # no session yet: junk is challenged
        attacker.sendto(b"\x80" + os.urandom(19), ("127.0.0.1", port))
        try:
            heard.append(attacker.recv(2048))
        except OSError:
            pass
    challenges = [p for p in heard if peek(p)[0] == Kind.CHALLENGE]
    tx = PacedSender(table, port, TEST_KEY)
    tx.start()
    try:
        assert challenges
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > 25, 30)
        nonce, hellos = tx.packetiser.nonce, tx.packetiser.stats["hellos"]
        for c in challenges * 5:
            attacker.sendto(c, tx.address)
        time.sleep(0.5)
        assert tx.link.stats["foreign"] >= len(challenges)
        assert tx.packetiser.nonce == nonce and tx.packetiser.stats["hellos"] == hellos
    finally:
        attacker.close()
        tx.close()
        rx.finish()
    res = challenge_replay(table, TEST_KEY, seconds=12.0)
    assert res["keyframe_requests_delivered"] > 0 and res["keyframe_requests_refused"] == 0
    assert res["challenges_answered"] <= 3           # the genuine ones only


def test_restarted_sender_is_accepted_within_1s_under_10k_forgeries_a_second(
        tmp_path, clip, table):
    rx = Receiver(tmp_path, clip)
    flooder = None
    try:
        first = PacedSender(table, rx.port, rx.key)
        first.start()
        assert wait_until(lambda: first.packetiser.stats["keyframe_requests"] > 0, 30)
        first.close()
        flooder = subprocess.Popen([sys.executable, "-m", "tools.harness.attack", "flood",
                                    str(rx.port), "10000", "8"], cwd=REPO,
                                   env={**os.environ, "PYTHONPATH": str(REPO)},
                                   stdout=subprocess.PIPE, text=True)
        time.sleep(3.0)
        tx = PacedSender(table, rx.port, rx.key)
        t0 = time.monotonic()
        tx.start()
        ok = wait_until(lambda: tx.packetiser.stats["keyframe_requests"] > 0, 5.0, 0.005)
        accepted = time.monotonic() - t0
        tx.close()
        sent = json.loads(flooder.communicate(timeout=60)[0].splitlines()[-1])["sent"]
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
        rx.close()
    assert sent >= 70000                      # the flood was at ~10000/s
    assert ok and accepted <= 1.0, accepted
    print(f"\nrestarted sender accepted after {accepted:.3f} s under {sent / 8:.0f}/s")


def test_one_accepted_forgery_costs_at_most_one_bundle(box_model, table):
    """A FRAMES packet forged with the real key far ahead does not move the receiver's
    frame index (real UDP); wherever one lands, at most 6 genuine frames are lost."""
    port = free_udp_port()
    rx = Run("receive", receive_config(box_model, f"udp://127.0.0.1:{port}?listen=1"))
    tx = PacedSender(table, port, TEST_KEY)
    tx.start()
    try:
        assert wait_until(lambda: rx.pipe.stats["frames_received"] > 25, 30)
        r = rx.pipe.depacketiser
        first = tx.packetiser.encoder.next_index + MAX_AHEAD + 20
        pkt = pack_packet(Packet(Kind.FRAMES, first, Frames(first, 6, 0, 0, b"\x00" * 6)))
        forged = Authenticator(TEST_KEY, "sender").sign(pkt, context(tx.packetiser.session,
                                                                     first))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.sendto(forged, ("127.0.0.1", port))
        assert wait_until(lambda: r.stats["ahead"] == 1, 5)
        got, lost = rx.pipe.stats["frames_received"], r.stats["lost_frames"]
        assert wait_until(lambda: rx.pipe.stats["frames_received"] >= got + 12, 5)
        assert r.stats["lost_frames"] == lost and r.stats["replays"] == 0
        assert rx.pipe.stats["last_index"] < first
    finally:
        tx.close()
        rx.finish()
    res = forgery_freeze(table, TEST_KEY, seeds=1)
    assert res["freeze_frames"] <= 6, res


def test_slow_clients_cannot_hold_the_live_view():
    view = LiveView("http://127.0.0.1:0/")
    stop = threading.Event()

    def slow():                               # a byte every 2 s, reconnecting when cut
        while not stop.is_set():
            try:
                with socket.create_connection(view.address, timeout=5) as c:
                    for b in b"GET /state HTTP/1.1\r\n":
                        c.sendall(bytes([b]))
                        if stop.wait(2.0):
                            break
            except OSError:
                pass

    threads = [threading.Thread(target=slow, daemon=True) for _ in range(MAX_CLIENTS)]
    for t in threads:
        t.start()
    try:
        time.sleep(1.0)
        times = []
        for _ in range(6):
            t0 = time.monotonic()
            r = urllib.request.urlopen(f"http://127.0.0.1:{view.address[1]}/state",
                                       timeout=5)
            assert r.status == 200
            times.append(time.monotonic() - t0)
            time.sleep(0.5)
        assert max(times) < 1.5, times
        time.sleep(5.5)                       # past the header deadline
        assert view._srv.timed_out + view._srv.evicted >= MAX_CLIENTS
        assert view.summary()["refused"] == 0
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        view.close()


@pytest.mark.parametrize("main", [capture.main, receive.main], ids=["capture", "receive"])
def test_key_files_readable_by_others_or_holding_two_keys_are_refused(main, tmp_path,
                                                                     caplog):
    key = tmp_path / "link.key"
    link = '[link]\nurl = "udp://127.0.0.1:9"\n' if main is capture.main else "[link]\n"
    cfg = tmp_path / "c.toml"
    for mode, text, extra, code, line in [
            (0o644, "ab" * 32, "", 78, f"run chmod 600 {key}"),
            (0o666, "ab" * 32, "", 78, "group or others may read it (mode 666)"),
            (0o600, "ab" * 32 + "\n" + "cd" * 32, "", 78, "more than one line of key"),
            (0o644, "ab" * 32, "allow_insecure_key_mode = true\n", 0, "chmod 600 it")]:
        key.write_text(text + "\n")
        key.chmod(mode)
        cfg.write_text(link + f'key_file = "{key}"\n' + extra)
        caplog.clear()
        with caplog.at_level(logging.INFO):
            assert main(["-c", str(cfg), "--check-config"]) == code, caplog.text
        assert line in caplog.text
    key.unlink()
    caplog.clear()
    with caplog.at_level(logging.INFO):
        assert main(["-c", str(cfg), "--check-config"]) == 78
    assert "will be created at first start; copy it to the other end first" in caplog.text
    assert not key.exists()


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_configuration_refused_by_the_check_with_one_line(case, tmp_path, clip,
                                                             caplog, monkeypatch):
    """Each case of the sweep, checked in-process on real files: exit 78 and one error
    line (the settings that may work pass)."""
    from tools.harness import badconfigs

    monkeypatch.setattr(badconfigs, "_spawn", _in_process(caplog))
    res = run_case(case, tmp_path, clip, start_s=0)
    if case.bad:
        assert res["check"] == 78 and case.match in (res["check_line"] or ""), res
    else:
        assert res["check"] in (0, 78)


def _in_process(caplog):
    """A stand-in for the sweep's process spawner: ``--check-config`` in-process (the
    start is not run)."""
    class Done:
        def __init__(self, code):
            self.code = code

        def wait(self, timeout=None):
            return self.code

    def spawn(daemon, configs, check, log):
        if not check:
            log.write_text("")
            return Done(None)
        main = capture.main if daemon == "capture" else receive.main
        caplog.clear()
        with caplog.at_level(logging.INFO):
            code = main([a for c in configs for a in ("-c", str(c))] + ["--check-config"])
        log.write_text(caplog.text)
        return Done(code)
    return spawn


def test_check_and_start_agree_as_processes(tmp_path, clip):
    """As real processes: a FIFO as configuration file is refused at once (no hang), and
    the check refuses what the start refuses with the same line (a live view port in use,
    a v4l2 output that is a regular file, a key file others may read)."""
    names = ("config file is a FIFO", "http port in use", "v4l2 output is a regular file",
             "key file mode 0644")
    for case in [c for c in CASES if c.name in names]:
        res = run_case(case, tmp_path / case.name.replace(" ", "_"), clip, start_s=30)
        assert res["check"] == res["start"] == 78, res
        assert res["check_line"] == res["start_line"] and case.match in res["check_line"]
        assert not res["traceback"] and res["check_s"] < 20
