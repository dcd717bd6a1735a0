"""The systemd units: ``systemd-analyze verify`` clean, ``security`` exposure bounded."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys

import pytest

from .conftest import REPO

UNITS = ["vsynth-capture.service", "vsynth-receive.service"]
MAX_EXPOSURE = 2.5     # systemd-analyze security: 0 (locked down) .. 10 (exposed)

needs_systemd = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze is not installed (Debian package 'systemd'; .ci/run must "
           "'apt-get install -y systemd')")


def _staged(tmp_path, name):
    """The unit with ExecStart pointing at this interpreter (verify checks the binary)."""
    text = (REPO / "systemd" / name).read_text()
    mod = "firmware_host.capture" if "capture" in name else "firmware_host.receive"
    text = re.sub(r"ExecStart=/usr/bin/vsynth-\w+", f"ExecStart={sys.executable} -m {mod}",
                  text)
    p = tmp_path / name
    p.write_text(text)
    return p


@needs_systemd
@pytest.mark.parametrize("name", UNITS)
def test_verify_prints_nothing(tmp_path, name):
    r = subprocess.run(["systemd-analyze", "verify", str(_staged(tmp_path, name))],
                       capture_output=True, text=True, timeout=60)
    # verify exits 0 on many problems: any output at all is a failure
    assert r.returncode == 0 and not r.stdout.strip() and not r.stderr.strip(), (
        r.stdout + r.stderr)


@needs_systemd
@pytest.mark.parametrize("name", UNITS)
def test_security_exposure_under_threshold(tmp_path, name):
    r = subprocess.run(["systemd-analyze", "security", "--offline=true",
                        str(_staged(tmp_path, name))],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", r.stdout + r.stderr)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) <= MAX_EXPOSURE


@pytest.mark.parametrize("name", UNITS)
def test_unit_settings(name):
    text = (REPO / "systemd" / name).read_text()
    for line in ("Type=notify", "Restart=on-failure", "RestartPreventExitStatus=78",
                 "ProtectSystem=strict", "StateDirectory=vsynth", "User=vsynth",
                 "DevicePolicy=closed", "NotifyAccess=main"):
        assert line in text.splitlines(), line
    assert re.search(r"^WatchdogSec=\d+", text, re.M)
    groups = re.search(r"^SupplementaryGroups=(.*)$", text, re.M).group(1).split()
    assert "dialout" in groups and (("video" in groups) == ("capture" in name))


def test_udev_rules_name_camera_and_serial():
    rules = (REPO / "systemd" / "60-vsynth.rules").read_text()
    assert 'SUBSYSTEM=="video4linux"' in rules and 'SYMLINK+="vsynth-camera"' in rules
    assert 'SUBSYSTEM=="tty"' in rules and 'SYMLINK+="vsynth-link"' in rules
    for line in rules.splitlines():
        if line and not line.startswith("#"):
            assert all(tok.count('"') % 2 == 0 for tok in line.split(", ")), line
