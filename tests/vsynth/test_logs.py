"""One log format for commands and daemons; journald gets priorities, not timestamps."""

from __future__ import annotations

import io
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vsynth.logs import setup_logging, under_journal

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def restore_root():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in handlers:
        root.addHandler(h)
    root.setLevel(level)


def test_command_format_and_levels(restore_root, monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    buf = io.StringIO()
    setup_logging("warning", stream=buf)
    logging.getLogger("vsynth.say").info("hidden")
    logging.getLogger("vsynth.say").warning("dropped %d words", 2)
    assert buf.getvalue() == "vsynth.say: warning: dropped 2 words\n"
    with pytest.raises(ValueError, match="unknown log level 'loud'"):
        setup_logging("loud", stream=buf)


def test_daemon_format_has_times_off_the_journal(restore_root, monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    buf = io.StringIO()
    setup_logging(logging.INFO, timestamps=True, stream=buf)
    logging.getLogger("vsynth.capture").info("camera ok")
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d vsynth\.capture: info: camera ok\n",
                        buf.getvalue())


def test_journal_lines_carry_priority_prefixes(restore_root, monkeypatch, tmp_path):
    with open(tmp_path / "journal", "w+") as stream:
        st = os.fstat(stream.fileno())
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
        assert under_journal(stream)
        setup_logging("info", timestamps=True, stream=stream)
        log = logging.getLogger("vsynth.receive")
        log.info("rendering")
        try:
            raise RuntimeError("boom")
        except RuntimeError:
            log.exception("failed")
        stream.flush()
    lines = (tmp_path / "journal").read_text().splitlines()
    assert lines[:2] == ["<6>vsynth.receive: info: rendering", "<3>vsynth.receive: error: failed"]
    assert len(lines) > 3 and all(ln.startswith("<3>") for ln in lines[2:])  # the traceback
    monkeypatch.setenv("JOURNAL_STREAM", "1:2")      # another stream's: not the journal
    assert not under_journal(io.StringIO()) and not under_journal(sys.stderr)


@pytest.mark.parametrize("daemon, config", [("capture", "capture.toml"),
                                            ("receive", "receive.toml")])
def test_daemons_log_in_the_same_format(daemon, config, tmp_path):
    """The daemons' own lines, through a real pipe the journal would read (JOURNAL_STREAM
    set to it) and through a plain pipe. The shipped config with a pty as its serial line
    and its files (the key too) under tmp_path, so that it passes the check."""
    master, slave = os.openpty()
    key = tmp_path / "link.key"
    key.write_text("hex:" + "5a" * 32 + "\n")
    key.chmod(0o600)
    over = tmp_path / "over.toml"
    over.write_text(f'[link]\nurl = "serial://{os.ttyname(slave)}?baud=19200"\n'
                    f'key_file = "{key}"\n'
                    f'[pipeline]\nstats_file = "{tmp_path}/stats.json"\n')
    argv = [sys.executable, "-m", f"firmware_host.{daemon}", "--check-config", "-c",
            str(REPO / "systemd" / config), "-c", str(over)]
    if daemon == "receive":
        argv += ["--output", f"file:{tmp_path}/rx.mp4", "--record-params",
                 str(tmp_path / "rx.npz")]
    r, w = os.pipe()
    st = os.fstat(w)
    env = dict(os.environ, JOURNAL_STREAM=f"{st.st_dev}:{st.st_ino}")
    p = subprocess.Popen(argv, cwd=REPO, stderr=w, env=env)
    os.close(w)
    with os.fdopen(r) as f:
        journal = f.read()
    assert p.wait(timeout=60) == 0
    assert journal == f"<6>vsynth.{daemon}: info: configuration is valid\n"
    env.pop("JOURNAL_STREAM")
    plain = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True,
                           timeout=60).stderr
    assert re.fullmatch(rf"\S+ \S+ vsynth\.{daemon}: info: configuration is valid\n", plain)
    os.close(master)
    os.close(slave)
