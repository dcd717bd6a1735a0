"""``--check-config`` catches every bad setting without running (exit 78, one clear line),
and the same settings are refused at start."""

from __future__ import annotations

import logging
import os
import secrets
import shutil
import socket

import pytest

from firmware_host.capture import daemon as capture
from firmware_host.daemon.checks import check_regular_file, check_writable
from firmware_host.daemon.config import ConfigError
from firmware_host.receive import daemon as receive

from ..conftest import REPO
from ..fakes import FakeManager


@pytest.fixture
def key(tmp_path):
    p = tmp_path / "link.key"
    p.write_text(secrets.token_hex(32) + "\n")
    p.chmod(0o600)
    return p


def _run(main, tmp_path, key, text, args=(), caplog=None, check=True):
    p = tmp_path / "c.toml"
    p.write_text(f'[link]\nkey_file = "{key}"\n' + text)
    caplog.clear()
    with caplog.at_level(logging.INFO):
        code = main(["-c", str(p), *args, *(["--check-config"] if check else [])])
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    return code, errors


def _capture(camera="mock://?fps=25", link="udp://127.0.0.1:9"):
    return f'url = "{link}"\n[camera]\nurl = "{camera}"\n'


def _receive(link="udp://@:0"):
    return f'url = "{link}"\n[output]\nurl = "null:"\n'


def _case(main, tmp_path, key, caplog, text, match, at_start=True, args=()):
    code, errors = _run(main, tmp_path, key, text, args, caplog)
    assert code == 78 and len(errors) == 1 and match in errors[0], (code, errors)
    assert "\n" not in errors[0] and "Traceback" not in errors[0]
    if at_start:                        # the daemon refuses the same setting at start
        code, errors = _run(main, tmp_path, key, text, args, caplog, check=False)
        assert code == 78 and len(errors) == 1 and match in errors[0], (code, errors)


def test_udp_repeat_out_of_range(tmp_path, key, caplog):
    _case(capture.main, tmp_path, key, caplog, _capture(link="udp://127.0.0.1:9?repeat=9"),
          "option repeat=9: must be 1..4")


def test_unknown_link_option(tmp_path, key, caplog):
    _case(receive.main, tmp_path, key, caplog, _receive("udp://@:0?repaet=2"),
          "unknown option(s) ['repaet']")


def test_serial_baud_not_a_number(tmp_path, key, caplog):
    _case(capture.main, tmp_path, key, caplog, _capture(link="serial:///dev/ttyS0?baud=fast"),
          "baud='fast' is not a valid int")


def test_udp_without_host_or_at(tmp_path, key, caplog):
    _case(receive.main, tmp_path, key, caplog, _receive("udp://:5005"),
          "udp://@:5005 listens")


def test_port_in_use(tmp_path, key, caplog):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("0.0.0.0", 0))
    try:
        _case(receive.main, tmp_path, key, caplog, _receive(f"udp://@:{s.getsockname()[1]}"),
              "Address already in use")
    finally:
        s.close()


def test_missing_serial_device(tmp_path, key, caplog):
    # at start a missing device is waited for (link.missing_timeout), not refused
    _case(capture.main, tmp_path, key, caplog, _capture(link="serial:///dev/ttyNOPE9"),
          "serial device /dev/ttyNOPE9: No such file or directory", at_start=False)


def test_bitrate_zero(tmp_path, key, caplog):
    text = _receive().replace('[output]', 'bitrate = 0.0\n[output]', 1)
    _case(receive.main, tmp_path, key, caplog, text, "link.bitrate = 0 bit/s")


def test_unwritable_output_path(tmp_path, key, caplog):
    (tmp_path / "afile").write_text("x")
    text = _receive().replace('"null:"', f'"file:{tmp_path}/afile/out.mp4"')
    _case(receive.main, tmp_path, key, caplog, text, "afile is not a folder")


def test_unwritable_stats_path(tmp_path, key, caplog):
    (tmp_path / "afile").write_text("x")
    text = _capture() + f'[pipeline]\nstats_file = "{tmp_path}/afile/stats.json"\n'
    _case(capture.main, tmp_path, key, caplog, text, "pipeline.stats_file: cannot create")


def test_garbage_model_file(tmp_path, key, caplog):
    m = tmp_path / "model.npz"
    m.write_bytes(os.urandom(4096))
    _case(receive.main, tmp_path, key, caplog, _receive() + f'[model]\npath = "{m}"\n',
          f"model: {m}")


def test_camera_option_typo(tmp_path, key, caplog):
    _case(capture.main, tmp_path, key, caplog, _capture(camera="mock://?fsp=25"),
          "unknown option(s) ['fsp']")


def test_a_fifo_is_not_read(tmp_path, caplog):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    code, errors = _run(receive.main, tmp_path, fifo, _receive(), (), caplog)   # no hang
    assert code == 78 and "link.key_file" in errors[0] and "a FIFO" in errors[0]
    with pytest.raises(ConfigError, match="not a regular file"):
        check_regular_file(str(fifo), "model", 1 << 20)     # returns at once, no open()
    with pytest.raises(ConfigError, match="is a folder"):
        check_writable(str(tmp_path), "record.params")
    check_writable(str(tmp_path / "new" / "deeper" / "x.npz"), "record.params")


def test_example_configs_are_valid_with_their_devices(tmp_path):
    """The shipped configs pass --check-config once their devices and folders exist
    (here: a pty as the serial line, paths under tmp_path)."""
    pty_master, pty_slave = os.openpty()
    tty = os.ttyname(pty_slave)
    try:
        over = tmp_path / "over.toml"
        key = tmp_path / "link.key"             # copied from the other end beforehand
        key.write_text(secrets.token_hex(32) + "\n")
        key.chmod(0o600)
        over.write_text(f'[link]\nurl = "serial://{tty}?baud=19200"\nkey_file = "{key}"\n'
                        f'[pipeline]\nstats_file = "{tmp_path}/stats.json"\n')
        assert capture.main(["-c", str(REPO / "systemd" / "capture.toml"), "-c", str(over),
                             "--check-config"]) == 0
        assert receive.main(["-c", str(REPO / "systemd" / "receive.toml"), "-c", str(over),
                             "--output", f"file:{tmp_path}/rx.mp4", "--record-params",
                             str(tmp_path / "rx.npz"), "--check-config"]) == 0
    finally:
        os.close(pty_master)
        os.close(pty_slave)


def test_a_device_missing_past_its_timeout_fails_and_says_so(tmp_path, key, caplog,
                                                              monkeypatch):
    """At start a missing serial device is waited for, never READY, then reported (STATUS,
    journal) and the service exits 69 for systemd to restart it: not retried silently."""
    mgr = FakeManager(tmp_path / "n.sock")
    monkeypatch.setenv("NOTIFY_SOCKET", mgr.path)
    text = _receive("serial:///dev/ttyNOPE9").replace(
        "[output]", "missing_timeout = 0.5\n[output]\nwidth = 64\nheight = 64", 1)
    try:
        code, errors = _run(receive.main, tmp_path, key, text, (), caplog, check=False)
    finally:
        mgr.close()
    assert code == 69
    assert len(errors) == 1 and "s (link.missing_timeout)" in errors[0]
    assert "/dev/ttyNOPE9" in errors[0]
    assert not mgr.times("READY") and any(s.startswith("failed: link") for s in mgr.statuses())


def test_unresolvable_host_is_refused_by_the_check(tmp_path, key, caplog):
    # at start it is waited for (the name service may come up after the service)
    _case(capture.main, tmp_path, key, caplog, _capture(link="udp://no-such-host.invalid:9"),
          "cannot open UDP link", at_start=False)


def test_a_disk_already_low_is_a_warning_not_an_error(tmp_path, key, caplog):
    free = shutil.disk_usage(tmp_path).free / 1e6
    text = _receive() + f'[record]\nparams = "{tmp_path}/rec/rx.npz"\n'
    code, errors = _run(receive.main, tmp_path, key, text + f"keep_free_mb = {free * 2:.0f}\n",
                        caplog=caplog)
    assert code == 0 and not errors
    assert "record.params" in caplog.text and "oldest recordings will be deleted" in caplog.text
    code, _ = _run(receive.main, tmp_path, key, text + "keep_free_mb = 1\n", caplog=caplog)
    assert code == 0 and "oldest recordings will be deleted" not in caplog.text
