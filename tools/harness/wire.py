"""The shipped box's wire, byte for byte, on a simulated clock.

:class:`ShippedBox` builds both pipelines the way the daemons do
(``firmware_host.capture.daemon.build_pipeline``, ``firmware_host.receive.daemon.build_pipeline``)
from their TOML files (by default the shipped ``systemd/capture.toml`` and
``receive.toml``). Only what must not touch this machine is overridden: the key file (a
fresh one), the recordings, the output (a :class:`~firmware_host.receive.sink.FrameSink`)
and the serial device -- the shipped ``serial://`` URL is opened by the real
:class:`~firmware_host.link.serial_link.SerialLink` (its writer thread, framing and
resync byte) on an in-memory port pair instead of a tty. The camera and its tracker are
replaced by a replay of tracks.

:meth:`ShippedBox.session` plays tracks (clips back to back: the joins are cuts) through
the capture pipeline's own frame step, one tick a frame of simulated time, in the order
of ``CapturePipeline.run``: the link's on-connect HELLO and keyframe, each tracked frame
to the packetiser (frames whose track did not converge are not sent, as on the box, and
STATUS says so), the receiver's replies handled one tick after they were written,
keepalives, then the closing flush and ``sender_stopping``. The receiver side feeds what
its line delivers to its depacketiser as ``ReceivePipeline`` does and writes its
CHALLENGEs and KEYFRAME_REQUESTs back. Every write to either line is kept, so the rates
count exactly the bytes the link code wrote. The fresh still of the session
(``link.still_rate``) is left out: it is a one-off cost the far-end bench reports.
"""

from __future__ import annotations

import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from unittest import mock

import numpy as np

from firmware_host.camera.base import Frame
from firmware_host.capture import daemon as capture_daemon
from firmware_host.capture.pipeline import CapturePipeline
from firmware_host.capture.settings import CaptureSettings
from firmware_host.capture.tracking import TrackedFrame
from firmware_host.daemon.config import load_settings
from firmware_host.daemon.keyfile import create_key_file
from firmware_host.daemon.notify import Notifier
from firmware_host.daemon.service import keep_link
from firmware_host.link import open_link, serial_link
from firmware_host.receive import daemon as receive_daemon
from firmware_host.receive.pipeline import ReceivePipeline
from firmware_host.receive.settings import ReceiveSettings
from firmware_host.receive.sink import FrameSink
from vsynth.codec import (
    FramesEvent,
    Kind,
    cobs_encode,
    coding_for_model,
    peek,
    tag_length,
    unpack_packet,
)

__all__ = ["ShippedBox", "WireSession", "UDP_IP_HEADER", "SERIAL_BITS_PER_BYTE", "CONFIGS"]

REPO = Path(__file__).resolve().parents[2]
#: The shipped daemon configurations.
CONFIGS = (REPO / "systemd" / "capture.toml", REPO / "systemd" / "receive.toml")
UDP_IP_HEADER = 28          # bytes an IPv4 + UDP datagram adds to a packet
SERIAL_BITS_PER_BYTE = 10   # 8N1: a start bit, 8 data bits, a stop bit


# ---- an in-memory serial line ------------------------------------------------------------

class _Line:
    """One direction of a serial line: the bytes written, in the order written."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.writes: list[bytes] = []
        self.lock = threading.Lock()


class _Port:
    """What :class:`SerialLink` uses of ``serial.Serial``, on two :class:`_Line` s."""

    def __init__(self, tx: _Line, rx: _Line) -> None:
        self.tx, self.rx = tx, rx

    def write(self, data) -> int:
        with self.tx.lock:
            self.tx.buf += data
            self.tx.writes.append(bytes(data))
        return len(data)

    @property
    def in_waiting(self) -> int:
        with self.rx.lock:
            return len(self.rx.buf)

    def read(self, n: int = 1) -> bytes:
        with self.rx.lock:
            out = bytes(self.rx.buf[:n])
            del self.rx.buf[:n]
        return out

    def fileno(self) -> int:
        raise OSError("an in-memory port has no file descriptor")

    def close(self) -> None:
        pass


def _opener(port: _Port, sent: list[bytes]):
    """``link_opener`` for a daemon: the real link code, its serial device ``port``;
    every packet handed to the link is appended to ``sent``."""

    def open_(url: str, crc: bool = True):
        if not url.startswith("serial:"):
            raise ValueError(f"the wire harness runs serial links only, not {url!r}")
        with mock.patch.object(serial_link.serial, "Serial", lambda *a, **k: port):
            link = open_link(url, crc=crc)
        send = link.send

        def kept(packet: bytes) -> None:
            sent.append(bytes(packet))
            send(packet)
        link.send = kept
        return link
    return open_


def _drain(keeper, timeout: float = 10.0) -> None:
    """Wait until the link's writer thread has written every packet queued."""
    link = keeper.link
    deadline = time.monotonic() + timeout
    while link is not None:
        s = link.stats
        done = s["sent"] + s.get("write_timeouts", 0) + s.get("write_errors", 0) + \
            s.get("dropped", 0)
        if done >= keeper.stats["sent"]:
            return
        if time.monotonic() > deadline:
            raise RuntimeError("the serial writer thread is stuck")
        time.sleep(0.0002)


# ---- the replayed camera ------------------------------------------------------------------

class ReplayTracker:
    """The capture pipeline's tracker, replaying a track: frame ``seq`` -> its row."""

    def __init__(self) -> None:
        self.params = self.converged = self.landmarks = None

    def load(self, params: np.ndarray, converged: np.ndarray, landmarks: np.ndarray) -> None:
        self.params, self.converged, self.landmarks = params, converged, landmarks

    def track(self, frame: Frame) -> TrackedFrame:
        i = frame.seq
        return TrackedFrame(np.asarray(self.params[i], np.float32), bool(self.converged[i]),
                            0.0, np.asarray(self.landmarks[i]))

    def reset(self) -> None:
        pass


# ---- one session ----------------------------------------------------------------------------

@dataclass
class WireSession:
    """What one session put on the line, and what the receiver decoded.

    Attributes
    ----------
    frames : int
        Source frames played (the session lasts ``frames / fps``).
    fps : float
    forward, back : list of bytes
        Every write to the line, sender -> receiver and back (framed, as written).
    sent, replied : list of bytes
        The packets the sender's (receiver's) link was handed, in order: one a write.
    decoded : dict
        Sender frame index -> the codec-coordinate frame the receiver decoded.
    index_of : ndarray of int
        Source frame -> the sender's frame index (-1: not sent, its track not converged).
    cuts : list of int
        Source frames where a new clip starts (after the first).
    authenticated : bool
    sender, receiver : dict
        The packetiser's and the depacketiser's counters.
    """

    frames: int
    fps: float
    forward: list[bytes]
    back: list[bytes]
    sent: list[bytes]
    replied: list[bytes]
    decoded: dict
    index_of: np.ndarray
    cuts: list[int]
    authenticated: bool
    sender: dict = field(default_factory=dict)
    receiver: dict = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        return self.frames / self.fps

    def shown(self, rest: np.ndarray) -> np.ndarray:
        """The frame the receiver has for each source frame (n_frames, n_params), codec
        coordinates: the decoded one, else the last decoded before it (a frame not sent
        or not yet decoded is held; before the first decoded frame, the first)."""
        got = [self.decoded[i] for i in self.index_of if i >= 0 and i in self.decoded]
        last = got[0] if got else rest
        out = np.empty((self.frames, len(rest)), np.float32)
        for k, i in enumerate(self.index_of):
            last = self.decoded.get(int(i), last) if i >= 0 else last
            out[k] = last
        return out

    def packets(self, direction: str = "forward") -> list[tuple[bytes, bytes]]:
        """``(write, packet)`` pairs: each write to the line and the packet it framed."""
        writes, packets = ((self.forward, self.sent) if direction == "forward"
                           else (self.back, self.replied))
        if len(writes) != len(packets):
            raise RuntimeError(f"{len(packets)} packets went to the link and {len(writes)} "
                               "writes to the line")
        return list(zip(writes, packets, strict=True))

    def keyframes(self) -> list[int]:
        """Source frames where a FRAMES packet starting with a keyframe starts."""
        src = {int(i): k for k, i in enumerate(self.index_of) if i >= 0}
        out, expected = [], 0
        for _, p in self.packets():
            if peek(p)[0] != Kind.FRAMES:
                continue
            body = p[: len(p) - tag_length(p)] if self.authenticated else p
            f = unpack_packet(body, expected_index=expected).payload
            expected = f.first_index + f.n_frames
            if f.keymask & 1 and f.first_index in src:
                out.append(src[f.first_index])
        return out

    def components(self) -> dict:
        """Bytes of each part of the forward stream: ``payload`` (range-coded frames),
        ``frames_header`` (FRAMES header but its frame-index byte, optional fields),
        ``frames_index_byte``, ``frames_tag``, ``control`` (HELLO, STATUS, ... without
        their tags), ``control_tag``, ``crc`` (what framing adds beyond COBS and the
        delimiter), ``cobs``, ``delimiter`` (0x00 bytes: one a frame and the link's
        resync bytes), and ``start_stop`` (8N1's two line bits a byte, in bytes' worth:
        bytes * 2 / 8). Their sum in line bits is the serial rate's."""
        c = dict.fromkeys(("payload", "frames_header", "frames_index_byte", "frames_tag",
                           "control", "control_tag", "crc", "cobs", "delimiter"), 0)
        counts = {"frames_packets": 0, "control_packets": 0}
        for w, p in self.packets():
            kind, _, _, offset = peek(p)
            tag = tag_length(p) if self.authenticated else 0
            body = p[: len(p) - tag]
            if kind == Kind.FRAMES:
                data = len(unpack_packet(body).payload.data)
                c["payload"] += data
                c["frames_index_byte"] += 1
                c["frames_header"] += len(body) - data - 1
                c["frames_tag"] += tag
                counts["frames_packets"] += 1
            else:
                c["control"] += len(body)
                c["control_tag"] += tag
                counts["control_packets"] += 1
            zeros = w.count(0)
            cobs = len(cobs_encode(p)) - len(p)
            c["delimiter"] += zeros
            c["cobs"] += cobs
            c["crc"] += len(w) - len(p) - zeros - cobs
        total = sum(c.values())
        assert total == sum(len(w) for w in self.forward)
        c["start_stop"] = total * (SERIAL_BITS_PER_BYTE - 8) / 8
        return {"bytes": c, **counts}

    def rates(self) -> dict:
        """Bit/s of the session: ``serial_bps`` (8N1, every byte written to the line),
        ``wire_bps`` (framed bytes), ``udp_bps`` (the same packets as UDP datagrams with
        IPv4 + UDP headers), ``packet_bps`` (packets alone), ``payload_bps``,
        ``back_bps`` (receiver -> sender, framed, 8 bits a byte) and ``back_serial_bps``,
        and ``components``: what each part of the stream costs on the serial line."""
        s = self.seconds
        fwd = sum(len(w) for w in self.forward)
        back = sum(len(w) for w in self.back)
        pk = [p for _, p in self.packets()]
        comp = self.components()
        rows = {k: {"bytes": None if k == "start_stop" else v, "serial_bps": v * 8 / s,
                    "share": v / (fwd * SERIAL_BITS_PER_BYTE / 8)}
                for k, v in comp["bytes"].items()}
        return {"serial_bps": SERIAL_BITS_PER_BYTE * fwd / s, "wire_bps": 8 * fwd / s,
                "udp_bps": 8 * sum(len(p) + UDP_IP_HEADER for p in pk) / s,
                "packet_bps": 8 * sum(len(p) for p in pk) / s,
                "payload_bps": 8 * comp["bytes"]["payload"] / s,
                "back_bps": 8 * back / s, "back_serial_bps": SERIAL_BITS_PER_BYTE * back / s,
                "forward_bytes": fwd, "back_bytes": back, "packets": len(pk),
                "frames_packets": comp["frames_packets"],
                "control_packets": comp["control_packets"],
                "back_packets": len(self.back), "components": rows}


# ---- the box --------------------------------------------------------------------------------

def _grab(module, name: str, store: dict):
    """Patch ``module.name`` (a pipeline class) to keep the parts it is built from."""
    cls = getattr(module, name)

    def build(settings, parts):
        store["parts"] = parts
        return cls(settings, parts)
    return mock.patch.object(module, name, build)


class ShippedBox:
    """Both daemons' pipelines from their configurations, on an in-memory serial line.

    Parameters
    ----------
    capture_config, receive_config : path
        TOML files (default: the shipped ones).
    model : path, optional
        Overrides both daemons' ``[model] path`` (then the tables are not the shipped
        ones unless the file is the same model).
    work : path, optional
        Where the fresh key file goes (default: a temporary folder).
    """

    def __init__(self, capture_config=CONFIGS[0], receive_config=CONFIGS[1], model=None,
                 work=None) -> None:
        work = Path(work or tempfile.mkdtemp(prefix="vsynth-wire-"))
        work.mkdir(parents=True, exist_ok=True)
        key = work / "link.key"
        if not key.exists():
            create_key_file(key)
        self.configs = (Path(capture_config), Path(receive_config))
        cs = load_settings([self.configs[0]], CaptureSettings)
        rs = load_settings([self.configs[1]], ReceiveSettings)
        for s in (cs, rs):
            s.link.key_file = str(key) if s.link.key_file else ""
            s.pipeline.stats_file = ""
            for k in ("params", "frames", "display"):
                if hasattr(s.record, k):
                    setattr(s.record, k, "")
            if model is not None:
                s.model.path = str(model)
        self.capture_settings, self.receive_settings = cs, rs
        self.tracker = ReplayTracker()
        stop = threading.Event()
        self._cparts: dict = {}
        self._rparts: dict = {}
        with _grab(capture_daemon, "CapturePipeline", self._cparts):
            self.capture = capture_daemon.build_pipeline(cs, stop, Notifier({}),
                                                         tracker=self.tracker)
        with _grab(receive_daemon, "ReceivePipeline", self._rparts):
            self.receiver = receive_daemon.build_pipeline(rs, stop, Notifier({}),
                                                          output=FrameSink())
        self.model = self.receiver.model

    @property
    def table_hashes(self) -> dict:
        """The table each daemon built: ``{"capture": hash, "receive": hash}``."""
        return {"capture": self.capture.coding.table.hash,
                "receive": self.receiver.coding.table.hash}

    @property
    def bitrate(self) -> float:
        return float(self.capture_settings.link.bitrate)

    def codings(self, bitrate: float | None = None):
        """The two ends' codings at ``bitrate`` (default the configured one): the
        daemons' own, or built as they build them with ``link.bitrate`` = ``bitrate``."""
        if bitrate is None or float(bitrate) == self.bitrate:
            return self.capture.coding, self.receiver.coding
        fps = self.receive_settings.output.fps
        return (coding_for_model(self.model, float(bitrate)),
                coding_for_model(self.model, float(bitrate), fps))

    def _pair(self, bitrate):
        """A fresh capture pipeline and receive pipeline (new sessions) on a new line."""
        fwd, back = _Line(), _Line()
        sent: list[bytes] = []
        replied: list[bytes] = []
        c_coding, r_coding = self.codings(bitrate)
        cs = replace(self.capture_settings, link=replace(self.capture_settings.link))
        rs = replace(self.receive_settings, link=replace(self.receive_settings.link))
        if bitrate is not None:
            cs.link.bitrate = rs.link.bitrate = float(bitrate)
        cap = CapturePipeline(cs, replace(self._cparts["parts"], coding=c_coding,
                                          link=keep_link(cs.link, _opener(_Port(fwd, back),
                                                                          sent))))
        rx = ReceivePipeline(rs, replace(self._rparts["parts"], coding=r_coding,
                                         link=keep_link(rs.link, _opener(_Port(back, fwd),
                                                                         replied))))
        return cap, rx, fwd, back, sent, replied

    def session(self, clips: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                bitrate: float | None = None, tail: int = 2) -> WireSession:
        """Play ``clips`` (each ``(params, converged, landmarks)``) back to back.

        ``bitrate`` (default the configured ``link.bitrate``) sets both ends' coding as
        the daemons would build it; ``tail`` ticks run after the last frame.
        """
        cap, rx, fwd, back, sent, replied = self._pair(bitrate)
        params = np.concatenate([np.asarray(c[0], np.float32) for c in clips])
        conv = np.concatenate([np.asarray(c[1], bool) for c in clips])
        lms = np.concatenate([np.asarray(c[2]) for c in clips])
        cuts = np.cumsum([len(c[0]) for c in clips])[:-1].tolist()
        self.tracker.load(params, conv, lms)
        fps = cap.coding.table.fps
        now = [0.0]

        def clock() -> float:
            return now[0]
        cap.packetiser.clock = clock
        rx.depacketiser.clock = clock
        cap.session_still = None          # the fresh still: a one-off cost, not the stream's
        cap.camera.state = "ok"           # the replayed camera delivers every frame
        decoded: dict[int, np.ndarray] = {}
        index_of = np.full(len(params), -1, np.int64)
        image = np.zeros((2, 2, 3), np.uint8)

        def receive() -> None:
            _drain(cap.link)
            for p, source in rx.link.recv_from(0.0):
                for ev in rx.depacketiser.feed_datagram(p, source):
                    if isinstance(ev, FramesEvent):
                        for j, g in enumerate(ev.frames):
                            decoded[ev.first_index + j] = np.asarray(g, np.float32)
            for c, to in rx.depacketiser.challenges():
                rx.link.send_to(c, to)
            for r in rx.depacketiser.replies():
                rx.link.send(r)
            _drain(rx.link)

        rx.link.ensure(0.0)
        try:
            for i in range(len(params) + tail):
                now[0] += 1.0 / fps
                cap.link.ensure(now[0])
                if i < len(params):
                    before = cap.packetiser.frame_index
                    cap._frame(Frame(image, i, time.monotonic()))
                    if cap.packetiser.frame_index > before:
                        index_of[i] = cap.packetiser.frame_index - 1
                for p in cap.link.recv(0.0):
                    cap._send(cap.packetiser.handle(p))
                if cap.link.up:
                    cap._send(cap.packetiser.poll())
                cap._status(now[0])
                receive()
            # CapturePipeline.run's end: the frames pending, then sender_stopping
            cap._send(cap.packetiser.flush())
            if cap.link.up:
                cap._send([cap.packetiser.status("sender_stopping", "capture stopped")])
            receive()
        finally:
            cap.link.close()
            rx.link.close()
        if cap.stats["tracker_errors"]:
            raise RuntimeError(f"{cap.stats['tracker_errors']} frames failed in the capture "
                               "pipeline's frame step (see the log)")
        return WireSession(len(params), fps, list(fwd.writes), list(back.writes), sent,
                           replied, decoded,
                           index_of, cuts, cap.packetiser.auth is not None,
                           dict(cap.packetiser.stats, **{k: cap.stats[k] for k in
                                                         ("coded", "tracking_lost",
                                                          "status_packets")}),
                           dict(rx.depacketiser.stats))
