"""Bad configurations of both daemons, and what ``--check-config`` and the start make of them.

:data:`CASES` are mistakes an operator makes editing the TOML (or the files it names):
values out of range or not finite, URLs naming the wrong kind of thing, ports in use,
files that are not what they should be, key files that are readable by others or hold
two keys, a configuration file that is a FIFO. Each is a :class:`Case` on top of a
working base configuration (:func:`base_config`); :func:`run_case` runs
``--check-config`` and then the start as real processes (the start for at most a few
seconds) and reports exit codes, the error line and what the start logged. The rule the
sweep checks: whatever the start refuses, the check refuses, with the same exit code and
line; nothing ends in a traceback.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tools.harness.ports import free_port

__all__ = ["Case", "CASES", "base_config", "run_case", "error_line", "toml_text"]

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Case:
    """One bad configuration.

    Attributes
    ----------
    name : str
    daemon : {"capture", "receive"}
    values : dict
        Section -> key -> value, over the base; a value may hold ``{dir}`` (the case's
        folder), ``{port}`` (a port held by a listener while the case runs) and ``{data}``.
    setup : callable, optional
        ``setup(folder)`` makes the files the case names; may return something to close.
    match : str
        What the one error line must say.
    bad : bool
        False for a setting that may work (then check and start must only agree).
    """

    name: str
    daemon: str
    values: dict = field(default_factory=dict)
    setup: Callable | None = None
    match: str = ""
    bad: bool = True


def _text_file(folder: Path) -> None:
    (folder / "notes.txt").write_text("not a video\n" * 10)


def _regular(folder: Path) -> None:
    (folder / "x").write_bytes(b"\0" * 100)


def _fifo_config(folder: Path) -> None:
    os.mkfifo(folder / "extra.toml")


def _key(folder: Path, text: str, mode: int) -> None:
    p = folder / "link.key"
    p.unlink(missing_ok=True)
    p.write_text(text)
    p.chmod(mode)


def _open_key(mode):
    return lambda folder: _key(folder, os.urandom(32).hex() + "\n", mode)


def _two_keys(folder: Path) -> None:
    _key(folder, os.urandom(32).hex() + "\n" + os.urandom(32).hex() + "\n", 0o600)


def _no_key(folder: Path) -> None:
    (folder / "link.key").unlink()


def _bad_still(folder: Path) -> None:
    from vsynth.model import load_model
    from vsynth.paths import default_model_path

    model = load_model(default_model_path())
    model.extras["still_image"] = np.frombuffer(b"this is not a picture" * 8, np.uint8)
    model.save(folder / "model.npz", float16=True)


def _tcp_listener(folder: Path):
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", int((folder / "port").read_text())))
    s.listen(1)
    return s


_DEV_BAD = "v4l2:///dev/../{dir}/x"

#: The sweep: the findings of the hostile round (each passed ``--check-config`` then) and
#: mistakes that were refused already.
CASES = [
    # the start refused these (exit 78) after the check had passed them
    Case("http port in use", "receive", {"output": {"url": "http://127.0.0.1:{port}/"}},
         _tcp_listener, "cannot listen"),
    Case("http on ::1", "receive", {"output": {"url": "http://[::1]:{port}/"}}, bad=False),
    Case("http on a privileged port", "receive", {"output": {"url": "http://127.0.0.1:80/"}},
         bad=False),
    Case("v4l2 output is a regular file", "receive", {"output": {"url": _DEV_BAD}}, _regular,
         "not a character device"),
    Case("v4l2 output missing", "receive", {"output": {"url": "v4l2:///dev/video10"}}, None,
         "/dev/video10"),
    Case("still not an image", "receive", {"model": {"path": "{dir}/model.npz"}}, _bad_still,
         "not an image"),
    Case("camera scale nan", "capture", {"camera": {"url": "file://{clip}?scale=nan"}}, None,
         "scale"),
    # a traceback at start
    Case("output 1000000x1000000", "receive", {"output": {"width": 1000000,
                                                          "height": 1000000}}, None, "width"),
    Case("segment_s inf", "receive", {"record": {"segment_s": float("inf")}}, None,
         "finite"),
    # ran, and misbehaved
    Case("max_frames -1", "receive", {"output": {"max_frames": -1}}, None, "max_frames"),
    Case("camera scale 1e9", "capture", {"camera": {"url": "file://{clip}?scale=1e9"}}, None,
         "scale"),
    Case("file camera of a text file", "capture", {"camera": {"url": "file://{dir}/notes.txt"}},
         _text_file, "notes.txt"),
    Case("v4l2 camera is a regular file", "capture", {"camera": {"url": "v4l2://{dir}/x"}},
         _regular, "not a character device"),
    Case("mock camera without clips", "capture",
         {"camera": {"url": "mock://?clips={dir}/none"}}, None, "clips"),
    Case("hello_interval -1", "capture", {"link": {"hello_interval": -1.0}}, None,
         "hello_interval"),
    Case("read_timeout -1", "capture", {"camera": {"read_timeout": -1.0}}, None,
         "read_timeout"),
    Case("playout hold -1", "receive", {"playout": {"hold": -1}}, None, "hold"),
    Case("playout slack -1", "receive", {"playout": {"slack": -1}}, None, "slack"),
    Case("playout lost_after -1", "receive", {"playout": {"lost_after": -1}}, None,
         "lost_after"),
    Case("status_interval -1", "capture", {"pipeline": {"status_interval": -1.0}}, None,
         "status_interval"),
    Case("link reopen_interval -1", "receive", {"link": {"reopen_interval": -1.0}}, None,
         "reopen_interval"),
    Case("camera reopen_interval -1", "capture", {"camera": {"reopen_interval": -1.0}}, None,
         "reopen_interval"),
    Case("decode_octave 99", "capture", {"tracker": {"decode_octave": 99}}, None,
         "decode_octave"),
    Case("config file is a FIFO", "receive", {}, _fifo_config, "FIFO"),
    # keys
    Case("key file mode 0644", "receive", {}, _open_key(0o644), "chmod 600"),
    Case("key file mode 0666", "capture", {}, _open_key(0o666), "chmod 600"),
    Case("two keys in the key file", "receive", {}, _two_keys, "more than one"),
    Case("key file missing", "capture", {}, _no_key, "copy it to the other end first"),
    # refused already (they must stay refused)
    Case("unknown key", "receive", {"output": {"widht": 720}}, None, "unknown key"),
    Case("fps 0", "receive", {"output": {"fps": 0.0}}, None, "output.fps"),
    Case("bundle 9", "capture", {"link": {"bundle": 9}}, None, "link.bundle"),
    Case("unknown output scheme", "receive", {"output": {"url": "hdmi:0"}}, None, "hdmi"),
    Case("udp port option", "receive", {"link": {"url": "udp://@:{port}?repeat=9"}}, None,
         "repeat"),
    Case("odd width", "receive", {"output": {"width": 721}}, None, "even"),
    Case("bitrate nan", "capture", {"link": {"bitrate": float("nan")}}, None, "finite"),
]


def toml_text(values: dict) -> str:
    """Section -> key -> value as TOML (non-finite floats too)."""
    out = []
    for section, keys in values.items():
        out.append(f"[{section}]")
        for k, v in keys.items():
            if isinstance(v, float) and not np.isfinite(v):
                v_text = "nan" if np.isnan(v) else ("inf" if v > 0 else "-inf")
            else:
                v_text = json.dumps(v)
            out.append(f"{k} = {v_text}")
    return "\n".join(out) + "\n"


def base_config(daemon: str, folder: Path, clip: Path) -> dict:
    """A working configuration of ``daemon`` in ``folder`` (its key made there): UDP on
    loopback, the bundled model, a ``file://`` camera of ``clip``, nothing recorded."""
    key = folder / "link.key"
    if not key.exists():
        _key(folder, os.urandom(32).hex() + "\n", 0o600)
    common = {"key_file": str(key), "reopen_interval": 0.5}
    if daemon == "receive":
        return {"link": {"url": f"udp://127.0.0.1:{free_port()}?listen=1", **common},
                "output": {"url": "null:", "width": 180, "height": 144},
                "record": {"params": "", "display": ""}, "pipeline": {"stats_file": ""}}
    return {"camera": {"url": f"file://{clip}?loop=1", "usb_vendor": -1, "usb_product": -1},
            "link": {"url": f"udp://127.0.0.1:{free_port()}", **common},
            "record": {"params": "", "frames": ""}, "pipeline": {"stats_file": ""}}


def _fill(v, subs: dict):
    if isinstance(v, str):
        return v.format(**subs)
    if isinstance(v, dict):
        return {k: _fill(x, subs) for k, x in v.items()}
    return v


def error_line(log: str) -> str | None:
    """The ``bad configuration: ...`` line of a daemon's log (without the time), or None."""
    m = re.search(r"bad configuration: (.*)", log)
    return m.group(1).strip() if m else None


def _spawn(daemon: str, configs: list[Path], check: bool, log: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", f"firmware_host.{daemon}"]
    for c in configs:
        args += ["-c", str(c)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(args + (["--check-config"] if check else []), cwd=REPO, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(log, "w"))


def _wait(p: subprocess.Popen, timeout: float) -> int | None:
    """Exit code, or None when ``p`` still ran after ``timeout`` s (it is then stopped)."""
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        return None


def run_case(case: Case, folder: Path, clip: Path, start_s: float = 6.0,
             check_timeout: float = 20.0) -> dict:
    """Run ``--check-config`` and then the start of ``case`` in ``folder`` (made anew).

    Returns
    -------
    dict
        ``check`` / ``start``: exit code (None: still running after the timeout, then
        stopped; the start is given ``start_s`` or twice the check's time, whichever is
        longer); ``check_line`` / ``start_line``: the ``bad configuration`` lines;
        ``traceback``: whether either log has one; ``start_warnings``: warning and
        error lines the start logged; ``check_s``: seconds the check took.
    """
    folder.mkdir(parents=True, exist_ok=True)
    port = free_port(socket.SOCK_STREAM)
    (folder / "port").write_text(str(port))
    subs = {"dir": str(folder), "port": port, "clip": str(clip)}
    cfg = folder / "base.toml"
    values = base_config(case.daemon, folder, clip)
    for section, keys in _fill(case.values, subs).items():
        values.setdefault(section, {}).update(keys)
    held = case.setup(folder) if case.setup is not None else None
    configs = [cfg] + ([folder / "extra.toml"] if (folder / "extra.toml").exists() else [])
    cfg.write_text(toml_text(values))
    try:
        t0 = time.monotonic()
        check = _wait(_spawn(case.daemon, configs, True, folder / "check.log"), check_timeout)
        check_s = time.monotonic() - t0
        # the start does at least what the check did: on a loaded machine give it as long
        start = _wait(_spawn(case.daemon, configs, False, folder / "start.log"),
                      max(start_s, 2 * check_s))
    finally:
        if held is not None:
            held.close()
        extra = folder / "extra.toml"
        if extra.exists() and stat.S_ISFIFO(extra.lstat().st_mode):
            extra.unlink()
    logs = {k: (folder / f"{k}.log").read_text(errors="replace") for k in ("check", "start")}
    warnings = [ln for ln in logs["start"].splitlines()
                if re.search(r": (warning|error|critical):", ln)]
    return {"name": case.name, "daemon": case.daemon, "check": check, "start": start,
            "check_line": error_line(logs["check"]), "start_line": error_line(logs["start"]),
            "traceback": any("Traceback" in t for t in logs.values()),
            "start_warnings": len(warnings), "check_s": round(check_s, 2)}
