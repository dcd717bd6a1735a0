"""Running the real pipelines in-process for fault tests, and watching the wire."""

from __future__ import annotations

import atexit
import os
import shutil
import socket
import tempfile
import threading
import time

import numpy as np

from firmware_host.capture import daemon as capture
from firmware_host.capture.settings import CaptureSettings
from firmware_host.daemon.notify import Notifier
from firmware_host.receive import daemon as receive
from firmware_host.receive.settings import ReceiveSettings
from firmware_host.receive.sink import FrameSink
from firmware_host.recording import load_stream
from tools.harness.synthetic import smooth_trajectory
from vsynth.codec import (
    LINK_BITRATE,
    Authenticator,
    Depacketiser,
    FramesEvent,
    LossEvent,
    Packetiser,
    StatusEvent,
    coding_for_model,
)
from vsynth.model import load_model

#: The link key every in-process pipeline of the tests shares (authentication is on by
#: default; a test wanting none sets link__key_file="" and link__allow_unauthenticated).
TEST_KEY = bytes(range(100, 132))
_KEY_DIR = tempfile.mkdtemp(prefix="vsynth-test-key-")
atexit.register(shutil.rmtree, _KEY_DIR, ignore_errors=True)
KEY_FILE = os.path.join(_KEY_DIR, "link.key")
fd = os.open(KEY_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
os.write(fd, TEST_KEY.hex().encode())
os.close(fd)


def wait_until(pred, timeout: float, step: float = 0.02) -> bool:
    """Poll ``pred()`` every ``step`` s until it is true (True) or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return False


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _apply(cfg, over):
    """``section__key=value`` keyword arguments set on settings ``cfg``."""
    for k, v in over.items():
        section, key = k.split("__")
        assert hasattr(getattr(cfg, section), key), k
        setattr(getattr(cfg, section), key, v)
    return cfg


def capture_config(model, camera, link, **over):
    cfg = CaptureSettings()
    cfg.camera.url, cfg.link.url, cfg.model.path = camera, link, str(model)
    cfg.link.key_file = KEY_FILE
    return _apply(cfg, over)


def receive_config(model, link, **over):
    cfg = ReceiveSettings()
    cfg.link.url, cfg.model.path = link, str(model)
    cfg.link.key_file = KEY_FILE
    cfg.output.width, cfg.output.height = 180, 144     # keep rendering cheap in-process
    return _apply(cfg, over)


class Run:
    """A pipeline running in a thread; :meth:`finish` stops it and returns the summary."""

    def __init__(self, kind, cfg, notifier=None, **parts):
        self.kind, self.cfg = kind, cfg
        self.stop = threading.Event()
        self.notifier = notifier or Notifier({})
        mod = capture if kind == "capture" else receive
        if kind == "receive":
            parts.setdefault("output", FrameSink())
        self.pipe = mod.build_pipeline(cfg, self.stop, self.notifier, **parts)
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True, name=kind)
        self.thread.start()

    def _run(self):
        try:
            self.pipe.run()
        except BaseException as e:     # surfaced by finish()
            self.error = e

    def wait(self, timeout):
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def finish(self, timeout=20.0):
        self.stop.set()
        self.thread.join(timeout)
        assert not self.thread.is_alive(), f"{self.kind} pipeline did not stop"
        if self.error is not None:
            raise self.error
        mod = capture if self.kind == "capture" else receive
        summary, ok = mod.finish(self.pipe, self.cfg)
        assert ok
        return summary


class Watcher:
    """A UDP endpoint decoding everything the sender sends (STATUS codes, frames)."""

    def __init__(self, model_path, bitrate=LINK_BITRATE):
        self.coding = coding_for_model(load_model(model_path), bitrate)
        self.table = self.coding.table
        self.depacketiser = Depacketiser(self.table, auth=Authenticator(TEST_KEY, "receiver"))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.url = f"udp://127.0.0.1:{self.port}"
        self.status: list[tuple[float, str, str]] = []
        self.frames: dict[int, np.ndarray] = {}
        self.arrival: dict[int, float] = {}
        self.losses = 0
        self.peer = None
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except OSError:
                continue
            for ev in self.depacketiser.feed_datagram(data, addr):
                if isinstance(ev, StatusEvent) and ev.remote:
                    self.status.append((time.monotonic(), ev.code, ev.text))
                elif isinstance(ev, FramesEvent):
                    for i, f in enumerate(ev.frames):
                        self.frames[ev.first_index + i] = self.coding.inverse(f)
                        self.arrival[ev.first_index + i] = time.monotonic()
                elif isinstance(ev, LossEvent):
                    self.losses += 1
            if self.depacketiser.reply_to is not None:
                self.peer = self.depacketiser.reply_to
            for c, to in self.depacketiser.challenges():
                self.sock.sendto(c, to)
            for r in self.depacketiser.replies():
                if self.peer is not None:
                    self.sock.sendto(r, self.peer)

    def codes(self):
        return [c for _, c, _ in self.status]

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()


def received_matches_sent(sender_pipe_rec_path, receiver_rec_path):
    """Compare two recorded streams by frame index: ``(n_common, n_mismatch)``."""
    _, tx = load_stream(sender_pipe_rec_path)
    _, rx = load_stream(receiver_rec_path)
    sent = {int(i): d for i, d in zip(tx["index"], tx["decoded"], strict=True) if i >= 0}
    common = mismatch = 0
    for i, p in zip(rx["index"], rx["params"], strict=True):
        if int(i) in sent:
            common += 1
            mismatch += int(not np.array_equal(sent[int(i)], p))
    return common, mismatch


class TrajectorySender:
    """A sender without camera or tracker: a smooth synthetic trajectory coded by
    :class:`vsynth.codec.Packetiser` and sent over UDP at ``fps`` from a thread (cheap
    enough to drive a receiver in tests that are about its outputs)."""

    def __init__(self, model_path, port, key=None, fps=25.0, bitrate=LINK_BITRATE, seed=0,
                 bundle=6):
        table = coding_for_model(load_model(model_path), bitrate).table
        self.frames = table.mean + smooth_trajectory(table.clip / 3, 2000, seed=seed)
        self.packetiser = Packetiser(table, auth=Authenticator(key, "sender") if key else None,
                                     bundle=bundle)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.addr, self.fps = ("127.0.0.1", port), fps
        self.sent = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _send(self, packets):
        for p in packets:
            try:
                self.sock.sendto(p, self.addr)
            except OSError:
                pass

    def _loop(self):
        self._send([self.packetiser.hello()])
        t = time.monotonic()
        while not self._stop.is_set():
            self._send(self.packetiser.push(self.frames[self.sent % len(self.frames)]))
            self.sent += 1
            try:
                while True:
                    self._send(self.packetiser.handle(self.sock.recv(2048)))
            except OSError:
                pass
            t += 1.0 / self.fps
            self._stop.wait(max(0.0, t - time.monotonic()))

    def close(self):
        self._stop.set()
        self._t.join(5)
        self.sock.close()
