"""Configuration: schema defaults, unknown keys named, bad types, exit code 78."""

from __future__ import annotations

import subprocess
import sys

import pytest

from firmware_host.capture import daemon as capture
from firmware_host.capture.settings import CaptureSettings, TrackerSettings
from firmware_host.daemon.config import ConfigError, load_settings
from firmware_host.receive import daemon as receive
from firmware_host.receive.settings import ReceiveSettings

from ..conftest import REPO


def test_defaults_and_override(tmp_path):
    p = tmp_path / "capture.toml"
    p.write_text('[camera]\nurl = "mock://"\nreopen_interval = 2\n[link]\nbundle = 2\n'
                 '[camera.controls]\nexposure_time_absolute = 150\n')
    cfg = load_settings([p], CaptureSettings)
    assert cfg.camera.url == "mock://" and cfg.camera.reopen_interval == 2.0
    assert cfg.camera.controls == {"exposure_time_absolute": 150}
    assert cfg.link.bundle == 2
    assert cfg.tracker == TrackerSettings()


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
        load_settings([p], CaptureSettings)
    assert str(p) in str(e.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_settings(["/nonexistent/x.toml"], ReceiveSettings)


@pytest.mark.parametrize("main, text", [
    (capture.main, '[camera]\nurl = "mock://"\nexposure = 3\n'),
    (capture.main, '[camera]\nurl = "rtsp://cam"\n'),
    (capture.main, '[tracker]\nalgorithm = "magic"\n'),
    (capture.main, '[camera.controls]\nzoom_magic = 1\n'),
    (capture.main, '[model]\npath = "/nonexistent/model.npz"\n[camera]\nurl = "mock://"\n'),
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


@pytest.mark.parametrize("text, match", [
    ('[link]\nbundle = 9\n', "link.bundle = 9: must be 1..8"),
    ('[tracker]\ndecode_octave = 4\n', "tracker.decode_octave = 4: must be -1..3"),
    ('[camera]\nread_timeout = 0\n', "camera.read_timeout = 0 s: must be > 0 s"),
    ('[link]\nhello_interval = nan\n', "link.hello_interval = nan s: must be finite"),
    ('[tracker]\nalgorithm = "magic"\n', "must be one of project-out-ic, cootes-gd"),
    ('[camera.controls]\nzoom_magic = 1\n', "camera.controls: unknown zoom_magic"),
    ('[service]\nlog_level = "loud"\n', "must be one of debug, info, warning, error"),
])
def test_the_schema_holds_the_limits(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        load_settings([p], CaptureSettings)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_receiver_limits_and_every_default_within_its_limits(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[output]\nwidth = 721\n')
    with pytest.raises(ConfigError, match="output.width = 721 px: must be 16..4096 px, even"):
        load_settings([p], ReceiveSettings)
    from dataclasses import fields

    for settings in (CaptureSettings(), ReceiveSettings()):
        for section in fields(settings):
            for f in fields(getattr(settings, section.name)):
                spec = f.metadata["spec"]
                assert spec.type is dict or spec.problem(spec.default) is None, f.name


def test_the_old_model_key_is_refused_naming_the_new_one(tmp_path):
    p = tmp_path / "old.toml"
    p.write_text('[tracker]\nmodel = "/var/lib/vsynth/model.npz"\n')
    with pytest.raises(ConfigError, match=r"tracker.model is now model.path \(set \[model\] "
                                          r"path instead\)"):
        load_settings([p], CaptureSettings)
    p.write_text('[model]\npath = "/var/lib/vsynth/model.npz"\n')
    assert load_settings([p], CaptureSettings).model.path == "/var/lib/vsynth/model.npz"


def test_help_prints_the_limits_from_the_schema(capsys):
    with pytest.raises(SystemExit):
        capture.main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--max-frames MAX_FRAMES override pipeline.max_frames: stop after this many " \
           "camera frames (0: run until stopped); int, >= 0, default 0" in out
    assert "camera URL (v4l2:///dev/videoN, file://PATH, mock://?clips=DIR)" in out
