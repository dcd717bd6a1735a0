"""sd_notify over NOTIFY_SOCKET, received by a fake service manager."""

from __future__ import annotations

import os
import socket
import time

from firmware_host.daemon.notify import Notifier

from ..fakes import FakeManager


def test_ready_status_watchdog_stopping(tmp_path):
    mgr = FakeManager(tmp_path / "notify")
    try:
        n = Notifier(mgr.env(watchdog_sec=2.0))
        assert n.enabled and n.watchdog_timeout == 2.0
        assert n.watchdog_due(time.monotonic())
        n.ready("tracking")
        n.status("ok: 10 frames")
        n.watchdog()
        assert not n.watchdog_due()
        n.stopping()
        assert mgr.wait_for("STOPPING", 2.0)
        assert mgr.times("READY", "1") and mgr.statuses() == ["tracking", "ok: 10 frames"]
        assert mgr.times("WATCHDOG", "1")
    finally:
        mgr.close()


def test_abstract_namespace_socket():
    name = f"vsynth-test-{os.getpid()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    s.settimeout(2.0)
    try:
        Notifier({"NOTIFY_SOCKET": "@" + name}).ready()
        assert s.recv(100) == b"READY=1"
    finally:
        s.close()


def test_no_socket_is_a_no_op_and_foreign_watchdog_ignored():
    n = Notifier({})
    assert not n.enabled and not n.ready() and n.watchdog_timeout is None
    n = Notifier({"NOTIFY_SOCKET": "/nonexistent/sock", "WATCHDOG_USEC": "1000000",
                  "WATCHDOG_PID": "1"})
    assert n.watchdog_timeout is None      # the watchdog belongs to another process
    assert not n.ready()                  # send fails quietly


def test_a_full_manager_queue_never_blocks(tmp_path):
    """A manager that stops reading: notifications are dropped (counted), not waited on."""
    path = str(tmp_path / "stuck")
    stuck = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    stuck.bind(path)                        # never read
    try:
        n = Notifier({"NOTIFY_SOCKET": path})
        t0 = time.monotonic()
        sent = [n.status(f"frame {i}: " + "x" * 200) for i in range(5000)]
        assert time.monotonic() - t0 < 2.0
        assert not all(sent) and n.dropped == sent.count(False) > 0
    finally:
        stuck.close()
