"""Both daemons as processes, with the shipped configurations and a few overrides.

:func:`run_daemons` starts ``vsynth-receive`` with ``systemd/receive.toml`` and then
``vsynth-capture`` with ``systemd/capture.toml``, each followed by a TOML file of overrides
(only paths, the key, the link, the camera and what a run must record), waits for the
sender to take its frames and the receiver to see the link go idle, and returns their
stats files and logs. The link is UDP on loopback (direct, or through a
:class:`~tools.harness.udpproxy.UdpProxy` with loss or an outage) or a pty serial pair
paced at a baud rate (:class:`~tools.harness.ptyline.Line`). :class:`Receiver` runs
the receiver alone, on a working base configuration (the hostile tests and bench).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_host.daemon.keyfile import create_key_file, read_key_file
from firmware_host.recording.names import recordings
from tools.harness.badconfigs import base_config, toml_text
from tools.harness.ports import free_port
from tools.harness.ptyline import Line
from tools.harness.udpproxy import UdpProxy

__all__ = ["Link", "DaemonRun", "run_daemons", "Receiver"]

REPO = Path(__file__).resolve().parents[2]
SHIPPED = {"capture": REPO / "systemd" / "capture.toml",
           "receive": REPO / "systemd" / "receive.toml"}


@dataclass(frozen=True)
class Link:
    """How the two ends are joined: ``kind`` ``"udp"`` or ``"serial"``; for UDP, random
    ``loss`` and an ``outage`` ``(start_s, length_s)`` through a proxy; for serial, the
    ``baud`` of the pty pair."""

    kind: str = "udp"
    loss: float = 0.0
    outage: tuple[float, float] | None = None
    baud: int = 19200


@dataclass
class DaemonRun:
    """What a run left: its folder, both stats (the daemons' final counters), the link's
    byte counts (``forward``, ``back``: bytes each way, UDP payload or serial line bytes),
    the outage window in monotonic seconds (or None)."""

    folder: Path
    capture: dict
    receive: dict
    forward: int
    back: int
    outage: tuple[float, float] | None = None
    logs: dict = field(default_factory=dict)


def _toml(values: dict) -> str:
    out = []
    for section, keys in values.items():
        out.append(f"[{section}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in keys.items()]
    return "\n".join(out) + "\n"


def _spawn(kind: str, folder: Path, overrides: dict) -> subprocess.Popen:
    cfg = folder / f"{kind}.toml"
    cfg.write_text(_toml(overrides))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", f"firmware_host.{kind}", "-c",
                             str(SHIPPED[kind]), "-c", str(cfg)], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL,
                            stderr=open(folder / f"{kind}.log", "w"))


#: What a run records in its folder (the recorders stamp each file's name).
RECORDED = ("sent.npz", "display.npz", "received.mp4")


def clear_recordings(folder: Path) -> None:
    """Delete an earlier run's recordings from ``folder``: a reader of a recording's base
    concatenates every file recorded for it, so a rerun in the same folder would score
    both sessions back to back."""
    for base in RECORDED:
        for p in recordings(folder / base):
            p.unlink()


def run_daemons(folder: Path, model: Path, camera: str, frames: int, link: Link = Link(),
                capture: dict | None = None, receive: dict | None = None) -> DaemonRun:
    """Run the receiver, then the sender for ``frames`` camera frames, into ``folder``.

    ``capture`` / ``receive`` are further overrides, section -> key -> value. The sender
    records its parameter stream to ``folder/sent.npz``, the receiver its display to
    ``folder/display.npz`` and its output to ``folder/received.mp4`` (an earlier run's
    recordings there are deleted first: :func:`clear_recordings`).

    Raises
    ------
    RuntimeError
        With the end of both logs, when a daemon fails or hangs.
    """
    folder.mkdir(parents=True, exist_ok=True)
    clear_recordings(folder)
    key = folder / "link.key"
    if not key.exists():
        create_key_file(key)
    line = proxy = None
    if link.kind == "serial":
        line = Line(folder, baud=link.baud)
        rx_url = f"serial://{line.b_link}?baud={link.baud}"
        tx_url = f"serial://{line.a_link}?baud={link.baud}"
    else:
        port = free_port()
        rx_url, tx_url = f"udp://@:{port}", f"udp://127.0.0.1:{port}"
        if link.loss or link.outage:
            proxy = UdpProxy(port, link.loss, link.outage)
            tx_url = proxy.url
    common = {"key_file": str(key)}
    rx_over = {"link": {"url": rx_url, **common}, "model": {"path": str(model)},
               "output": {"url": f"file:{folder / 'received.mp4'}", "idle_exit": 2.0},
               "record": {"params": "", "display": str(folder / "display.npz")},
               "pipeline": {"stats_file": str(folder / "receive.json")}}
    tx_over = {"camera": {"url": camera, "usb_vendor": -1, "usb_product": -1},
               "model": {"path": str(model)}, "link": {"url": tx_url, **common},
               "pipeline": {"max_frames": frames, "stats_file": str(folder / "capture.json")},
               "record": {"params": str(folder / "sent.npz")}}
    for over, extra in ((rx_over, receive), (tx_over, capture)):
        for section, keys in (extra or {}).items():
            over.setdefault(section, {}).update(keys)
    rx = _spawn("receive", folder, rx_over)
    time.sleep(3.0)                       # the receiver is up before the sender
    if proxy is not None:
        proxy.t0 = time.monotonic()       # the outage counts from the sender's start
    tx = _spawn("capture", folder, tx_over)
    try:
        tx.wait(frames / 25 * 4 + 90)
        rx.wait(120)
    except subprocess.TimeoutExpired as e:
        raise RuntimeError(f"timed out: {e}\n" + _tails(folder)) from None
    finally:
        for p in (tx, rx):
            if p.poll() is None:
                p.kill()
        if line is not None:
            line.close()
        if proxy is not None:
            proxy.close()
    if tx.returncode or rx.returncode:
        raise RuntimeError(f"capture exit {tx.returncode}, receive exit {rx.returncode}\n"
                           + _tails(folder))
    forward, back = (line.moved if line is not None else
                     (proxy.stats["bytes"], proxy.stats["back_bytes"]) if proxy is not None
                     else (0, 0))
    window = None
    if proxy is not None and link.outage is not None:
        window = (proxy.t0 + link.outage[0], proxy.t0 + sum(link.outage))
    return DaemonRun(folder, json.loads((folder / "capture.json").read_text()),
                     json.loads((folder / "receive.json").read_text()), forward, back,
                     window, {k: (folder / f"{k}.log").read_text() for k in SHIPPED})


def _tails(folder: Path) -> str:
    return "".join(f"--- {k}.log\n" + (folder / f"{k}.log").read_text()[-3000:]
                   for k in SHIPPED if (folder / f"{k}.log").exists())


class Receiver:
    """``vsynth-receive`` as a process listening on a UDP port of loopback (:attr:`port`,
    its key :attr:`key`), the working base configuration of
    :func:`~tools.harness.badconfigs.base_config` with ``output``; its log in ``folder``.
    Returns once the link is open."""

    def __init__(self, folder: Path, clip: Path, output: str = "null:") -> None:
        folder.mkdir(parents=True, exist_ok=True)
        values = base_config("receive", folder, clip)
        values["output"]["url"] = output
        self.port = int(values["link"]["url"].split(":")[2].split("?")[0])
        self.key = read_key_file(folder / "link.key")
        cfg = folder / "receive.toml"
        cfg.write_text(toml_text(values))
        self.log = folder / "receive.log"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_host.receive", "-c", str(cfg)], cwd=REPO,
            env={**os.environ, "PYTHONPATH": str(REPO)}, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=open(self.log, "w"))
        deadline = time.monotonic() + 60
        while "open" not in self.log.read_text() and time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError("the receiver failed:\n" + self.log.read_text()[-2000:])
            time.sleep(0.1)

    def lines(self) -> list[str]:
        return self.log.read_text(errors="replace").splitlines()

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
