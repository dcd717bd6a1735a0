"""Configuration: schema defaults, unknown keys named, bad types, exit code 78."""

from __future__ import annotations

import subprocess
import sys

import pytest

from firmware_host import capture, receive
from firmware_host.config import (
    CAPTURE_SCHEMA,
    RECEIVE_SCHEMA,
    ConfigError,
    defaults,
    load_config,
)

from .conftest import REPO


def test_defaults_and_override(tmp_path):
    p = tmp_path / "capture.toml"
    p.write_text('[camera]\nurl = "mock://"\nreopen_interval = 2\n[link]\nbundle = 2\n'
                 '[camera.controls]\nexposure_time_absolute = 150\n')
    cfg = load_config([p], CAPTURE_SCHEMA)
    assert cfg["camera"]["url"] == "mock://" and cfg["camera"]["reopen_interval"] == 2.0
    assert cfg["camera"]["controls"] == {"exposure_time_absolute": 150}
    assert cfg["link"]["bundle"] == 2
    assert cfg["tracker"] == defaults(CAPTURE_SCHEMA)["tracker"]


@pytest.mark.parametrize("text, match", [
    ('[camera]\nurll = "x"\n', "unknown key camera.urll"),
    ('[cmaera]\nurl = "x"\n', r"unknown section \[cmaera\]"),
    ('[link]\nbundle = "two"\n', "link.bundle must be int"),
    ('[service]\nwatchdog_while_camera_missing = 1\n', "must be bool"),
    ('[camera.controls]\nfocus_absolute = "near"\n', "every value must be an integer"),
    ("[camera\n", "not valid TOML"),
])
def test_bad_config_named(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        load_config([p], CAPTURE_SCHEMA)
    assert str(p) in str(e.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(["/nonexistent/x.toml"], RECEIVE_SCHEMA)


@pytest.mark.parametrize("main, text", [
    (capture.main, '[camera]\nurl = "mock://"\nexposure = 3\n'),
    (capture.main, '[camera]\nurl = "rtsp://cam"\n'),
    (capture.main, '[tracker]\nalgorithm = "magic"\n'),
    (capture.main, '[camera.controls]\nzoom_magic = 1\n'),
    (capture.main, '[tracker]\nmodel = "/nonexistent/model.npz"\n[camera]\nurl = "mock://"\n'),
    (receive.main, '[output]\nurl = "hdmi:0"\n'),
    (receive.main, '[link]\nkey_file = "/nonexistent/key"\n'),
    (receive.main, '[playout]\ndepht = 2\n'),
])
def test_bad_config_exits_78(tmp_path, caplog, main, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    assert main(["--config", str(p), "--check-config"]) == 78 or main(["--config", str(p)]) == 78


def test_exit_code_78_from_the_command(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[link]\nurl = "serial:///dev/ttyUSB0"\nbaud = 19200\n')
    r = subprocess.run([sys.executable, "-m", "firmware_host.capture", "-c", str(p)],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 78
    assert "unknown key link.baud" in r.stderr
