"""The systemd units: ``systemd-analyze verify`` clean, ``security`` exposure bounded."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib

import pytest

from ..conftest import REPO

UNITS = ["vsynth-capture.service", "vsynth-receive.service"]
MAX_EXPOSURE = 2.5     # systemd-analyze security: 0 (locked down) .. 10 (exposed)

needs_systemd = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze is not installed (Debian package 'systemd'; .ci/run must "
           "'apt-get install -y systemd')")


def _staged(tmp_path, name, dropin=False):
    """The unit with ExecStart pointing at this interpreter (verify checks the binary);
    with ``dropin`` the serial-only drop-in appended (systemd merges it the same way)."""
    text = (REPO / "systemd" / name).read_text()
    mod = "firmware_host.capture" if "capture" in name else "firmware_host.receive"
    text = re.sub(r"ExecStart=/opt/vsynth/bin/vsynth-\w+",
                  f"ExecStart={sys.executable} -m {mod}", text)
    if dropin:
        text += "\n" + (REPO / "systemd" / "serial-only.conf").read_text()
    p = tmp_path / name
    p.write_text(text)
    return p


@needs_systemd
@pytest.mark.parametrize("dropin", [False, True])
@pytest.mark.parametrize("name", UNITS)
def test_verify_prints_nothing(tmp_path, name, dropin):
    r = subprocess.run(["systemd-analyze", "verify", str(_staged(tmp_path, name, dropin))],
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
    for line in ("MemoryMax=1G", "TasksMax=64"):
        assert line in text.splitlines(), line
    assert not re.search(r"^IPAddressDeny=\s*$", text, re.M)     # no empty, meaningless deny


@pytest.mark.parametrize("name", UNITS)
def test_exec_start_and_documentation_exist_after_the_documented_install(name):
    """ExecStart names the command the README's install puts there (the venv and the
    pyproject script), and every Documentation= file is one the README installs."""
    text = (REPO / "systemd" / name).read_text()
    readme = (REPO / "systemd" / "README.md").read_text()
    exe = re.search(r"^ExecStart=(\S+)", text, re.M).group(1)
    venv, cmd = exe.rsplit("/bin/", 1)
    assert f"python3 -m venv {venv}\n{venv}/bin/pip install ." in readme
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert cmd in scripts
    docs = re.search(r"^Documentation=(.*)$", text, re.M).group(1).split()
    install = re.search(r"install -D -m 0644 -t /usr/share/doc/vsynth (.*?)\s+#", readme)
    for d in docs:
        assert d.startswith("file:///usr/share/doc/vsynth/"), d
        src = f"docs/{d.rsplit('/', 1)[1]}"
        assert (REPO / src).is_file() and src in install.group(1).split(), d


def test_serial_only_dropin_denies_ip():
    lines = (REPO / "systemd" / "serial-only.conf").read_text().splitlines()
    assert "IPAddressDeny=any" in lines
    fam = [line for line in lines if line.startswith("RestrictAddressFamilies=")]
    assert fam == ["RestrictAddressFamilies=", "RestrictAddressFamilies=AF_UNIX"]


def test_udev_rules_name_camera_and_serial():
    rules = (REPO / "systemd" / "60-vsynth.rules").read_text()
    assert 'SUBSYSTEM=="video4linux"' in rules and 'SYMLINK+="vsynth-camera"' in rules
    assert 'SUBSYSTEM=="tty"' in rules and 'SYMLINK+="vsynth-link"' in rules
    for line in rules.splitlines():
        if line and not line.startswith("#"):
            assert all(tok.count('"') % 2 == 0 for tok in line.split(", ")), line
