"""Sender and receiver state machines: frames <-> packets, handshake, loss handling.

:class:`Sender` turns parameter frames into packet bytes (HELLO, FRAMES, STATUS) and reacts
to KEYFRAME_REQUESTs; :class:`Receiver` is fed bytes (:meth:`Receiver.feed` for a framed
byte stream, :meth:`Receiver.feed_datagram` for one datagram) and returns
:class:`Event` values.  Neither does I/O: the transports in ``firmware_host.link`` move the
bytes.  The receiver never raises on bad input and never blocks; every rejection is
counted in :attr:`Receiver.stats`.

Handshake: the receiver decodes FRAMES only after a HELLO whose codec version, model id,
table hash and parameter count match its own table; otherwise it reports a STATUS event
saying what differs and refuses the frames.  A HELLO with a new session id (sender
restart) resets the receiver.  When the receiver needs a keyframe (start, loss, mismatch
resolved) it queues a KEYFRAME_REQUEST in :meth:`Receiver.replies`; the sender answers
with a HELLO and a keyframe.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow, initial_seq
from vsynth.codec.coder import MAX_BUNDLE, FrameDecoder, FrameEncoder
from vsynth.codec.framing import Deframer
from vsynth.codec.packet import (
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    PacketVersionError,
    Status,
    pack_packet,
    unpack_packet,
)
from vsynth.codec.table import CODEC_VERSION, CodecTable
from vsynth.errors import CodecError

__all__ = ["Sender", "Receiver", "Event", "FramesEvent", "StatusEvent", "LossEvent"]

log = logging.getLogger(__name__)


def _ms(clock: Callable[[], float]) -> int:
    return int(clock() * 1000) & 0xFFFFFFFF


class Sender:
    """Code frames into packets.

    Parameters
    ----------
    table : CodecTable
    auth : Authenticator, optional
        Signs every packet (role ``"sender"``).
    bundle : int
        Frames per FRAMES packet (1..64); more frames amortise the header but add
        ``(bundle - 1) / fps`` of latency.
    hello_interval : float
        Seconds between periodic HELLOs (one is always sent first and after a keyframe
        request).
    clock : callable
        Seconds, monotonic (``time.monotonic``); injectable for tests.
    seq_start : int, optional
        First sequence number (default: wall-clock microseconds with auth, else 0).
    request_holdoff : float
        Seconds during which a repeated identical KEYFRAME_REQUEST is ignored.

    Notes
    -----
    A KEYFRAME_REQUEST naming the last frame the receiver decoded is answered by a bundle
    predicted from that frame (cheap) when the encoder still holds its state, otherwise by
    a keyframe; a request without one (start, mismatch) also gets a HELLO.
    """

    def __init__(self, table: CodecTable, auth: Authenticator | None = None, bundle: int = 1,
                 hello_interval: float = 5.0, clock: Callable[[], float] = time.monotonic,
                 seq_start: int | None = None, request_holdoff: float = 0.3) -> None:
        if not 1 <= bundle <= MAX_BUNDLE:
            raise ValueError(f"bundle must be 1..{MAX_BUNDLE}")
        self.table = table
        self.auth = auth
        self.bundle = bundle
        self.hello_interval = hello_interval
        self.clock = clock
        self.encoder = FrameEncoder(table)
        self.session = int.from_bytes(os.urandom(4), "big")
        self.seq = (initial_seq() if auth else 0) if seq_start is None else seq_start
        self.frame_index = 0
        self._pending: list[np.ndarray] = []
        self._first = 0
        self.last_first_index: int | None = None   # the last FRAMES packet's frames, as
        self.last_decoded: np.ndarray | None = None  # the receiver will decode them
        self._last_hello: float | None = None
        self.request_holdoff = request_holdoff
        self.peer_reason: str | None = None   # why the receiver last asked (e.g. a mismatch)
        self._last_req: tuple = (None, None, -1e300)
        self.stats = {"packets": 0, "frames": 0, "payload_bytes": 0, "packet_bytes": 0,
                      "keyframe_requests": 0, "recoveries": 0, "bad_replies": 0}
        self._replay = ReplayWindow()

    def _packet(self, kind: Kind, payload) -> bytes:
        data = pack_packet(Packet(kind, self.seq, _ms(self.clock), payload))
        self.seq += 1
        if self.auth:
            data = self.auth.sign(data)
        self.stats["packets"] += 1
        self.stats["packet_bytes"] += len(data)
        return data

    def hello(self) -> bytes:
        """A HELLO packet announcing codec version, model, table hash and frame rate."""
        self._last_hello = self.clock()
        t = self.table
        return self._packet(Kind.HELLO, Hello(CODEC_VERSION, t.model_id, t.hash_bytes,
                                              float(t.fps), t.n_params, self.session))

    def status(self, code: str, text: str = "") -> bytes:
        """A STATUS packet (e.g. ``"no_camera"``, ``"tracking_lost"``, ``"ok"``)."""
        return self._packet(Kind.STATUS, Status(code, text[:200]))

    def push(self, frame: np.ndarray) -> list[bytes]:
        """Add one frame (n_params,); return the packets now due (possibly none)."""
        out = []
        if self._last_hello is None or self.clock() - self._last_hello >= self.hello_interval:
            out.append(self.hello())
        if not self._pending:
            self._first = self.frame_index
        self._pending.append(np.asarray(frame, dtype=np.float32).reshape(-1))
        self.frame_index += 1
        if len(self._pending) >= self.bundle:
            out.extend(self.flush())
        return out

    def flush(self) -> list[bytes]:
        """Send the frames pushed so far as one FRAMES packet (none if there are none)."""
        if not self._pending:
            return []
        frames = np.stack(self._pending)
        self._pending = []
        first = self.encoder.next_index
        keymask, data, decoded = self.encoder.encode(frames)
        self.last_first_index = first
        self.last_decoded = decoded
        self.stats["frames"] += len(frames)
        self.stats["payload_bytes"] += len(data)
        return [self._packet(Kind.FRAMES, Frames(first, len(frames), keymask,
                                                 self.encoder.last_back, data))]

    def handle(self, data: bytes) -> list[bytes]:
        """Process one packet from the receiver; return packets to send in reply.

        Never raises on bad input (counted in ``stats["bad_replies"]``).
        """
        try:
            body = self.auth.verify(data) if self.auth else bytes(data)
            pkt = unpack_packet(body)
            if self.auth and not self._replay.accept(pkt.seq):
                raise CodecError("replayed packet")
        except (CodecError, TypeError, ValueError) as e:
            self.stats["bad_replies"] += 1
            log.debug("sender: refused a reply: %s", e)
            return []
        if pkt.kind == Kind.STATUS:
            self.peer_reason = pkt.payload.code
            return []
        if pkt.kind == Kind.KEYFRAME_REQUEST:
            req: KeyframeRequest = pkt.payload
            now = self.clock()
            if (req.last_index, req.reason) == self._last_req[:2] and \
                    now - self._last_req[2] < self.request_holdoff:
                return []          # the answer to this one is already on its way
            self._last_req = (req.last_index, req.reason, now)
            self.peer_reason = req.reason
            self.stats["keyframe_requests"] += 1
            if req.last_index >= 0 and self.encoder.recover_from(req.last_index):
                self.stats["recoveries"] += 1
            else:
                self.encoder.request_keyframe()
            if req.last_index < 0 or req.reason in ("start", "waiting_for_hello"):
                return [self.hello()]
        return []


@dataclass(frozen=True)
class Event:
    """Base of what :class:`Receiver` reports."""


@dataclass(frozen=True)
class FramesEvent(Event):
    """Decoded frames ``frames`` (n, n_params) float32, numbered from ``first_index``."""

    first_index: int
    frames: np.ndarray
    timestamp_ms: int


@dataclass(frozen=True)
class StatusEvent(Event):
    """A status change: ``remote`` from the sender's STATUS, else the receiver's own."""

    code: str
    text: str
    remote: bool


@dataclass(frozen=True)
class LossEvent(Event):
    """Frames ``expected .. got - 1`` never arrived (or could not be decoded)."""

    expected: int
    got: int


_STAT_KEYS = ("packets", "frames", "auth_failures", "replays", "malformed", "version_errors",
              "refused", "stale", "lost_frames", "undecodable", "internal_errors")


class Receiver:
    """Turn received bytes into decoded frames and status events.

    Parameters
    ----------
    table : CodecTable
        The receiver's own table; frames coded with any other are refused.
    auth : Authenticator, optional
        Verifies every packet (role ``"receiver"``) and enforces the replay window.
    require_hello : bool
        Refuse FRAMES until a matching HELLO (default True).
    request_interval : float
        Minimum seconds between KEYFRAME_REQUESTs.
    clock : callable
        Seconds, monotonic.
    """

    def __init__(self, table: CodecTable, auth: Authenticator | None = None,
                 require_hello: bool = True, request_interval: float = 0.1,
                 clock: Callable[[], float] = time.monotonic, replay_window: int = 64) -> None:
        self.table = table
        self.auth = auth
        self.require_hello = require_hello
        self.request_interval = request_interval
        self.clock = clock
        self.decoder = FrameDecoder(table)
        self.deframer = Deframer()
        self._replay = ReplayWindow(replay_window)
        self.stats = dict.fromkeys(_STAT_KEYS, 0)
        self.peer: Hello | None = None
        self.refusal: str | None = None if not require_hello else "waiting_for_hello"
        self._refusal_text = "no HELLO from the sender yet"
        self._expected: int | None = None
        self._want_key = True
        self._last_request: float | None = None
        self._seq = initial_seq() if auth else 0
        self._stale_run = 0
        self._auth_ok = True
        self.last_packet_at: float | None = None   # clock() of the last accepted packet

    # --- input ----------------------------------------------------------------------------

    def feed(self, data: bytes) -> list[Event]:
        """Feed bytes of a framed stream (serial, file); return the events they complete."""
        events: list[Event] = []
        try:
            packets = self.deframer.feed(data)
        except Exception:  # pragma: no cover - Deframer does not raise; belt and braces
            self.stats["internal_errors"] += 1
            log.exception("receiver: deframer failed")
            return events
        for p in packets:
            events.extend(self.feed_datagram(p))
        return events

    def feed_datagram(self, data: bytes) -> list[Event]:
        """Feed one unframed packet (a UDP datagram or a deframed packet)."""
        try:
            return self._packet(bytes(data))
        except Exception:
            self.stats["internal_errors"] += 1
            log.exception("receiver: internal error on a packet (dropped)")
            return []

    def _packet(self, data: bytes) -> list[Event]:
        try:
            body = self.auth.verify(data) if self.auth else data
        except AuthError as e:
            self.stats["auth_failures"] += 1
            if self._auth_ok:        # report the change, not every failure
                self._auth_ok = False
                return [StatusEvent("auth_failed", str(e), remote=False)]
            return []
        self._auth_ok = True
        try:
            pkt = unpack_packet(body)
        except PacketVersionError as e:
            # Reported once; not a refusal, so one corrupt datagram cannot stop a good peer.
            self.stats["version_errors"] += 1
            if self.stats["version_errors"] == 1 or self.stats["packets"] == 0:
                return [StatusEvent("version_mismatch", str(e), remote=False)]
            return []
        except CodecError as e:
            self.stats["malformed"] += 1
            log.debug("receiver: malformed packet: %s", e)
            return []
        if self.auth and not self._replay.accept(pkt.seq):
            self.stats["replays"] += 1
            return []
        self.stats["packets"] += 1
        self.last_packet_at = self.clock()
        if pkt.kind == Kind.HELLO:
            return self._hello(pkt.payload)
        if pkt.kind == Kind.FRAMES:
            return self._frames(pkt)
        if pkt.kind == Kind.STATUS:
            return [StatusEvent(pkt.payload.code, pkt.payload.text, remote=True)]
        return []  # KEYFRAME_REQUEST is for senders

    # --- handshake --------------------------------------------------------------------------

    def _refuse(self, code: str, text: str) -> list[Event]:
        if self.refusal == code and self._refusal_text == text:
            return []
        self.refusal, self._refusal_text = code, text
        log.warning("receiver: %s", text)
        return [StatusEvent(code, text, remote=False)]

    def _hello(self, h: Hello) -> list[Event]:
        t = self.table
        if h.codec_version != CODEC_VERSION:
            return self._refuse("codec_mismatch", f"sender codec version {h.codec_version}, "
                                f"receiver codec version {CODEC_VERSION}")
        if h.model_id != t.model_id:
            return self._refuse("model_mismatch", f"sender uses model {h.model_id!r}, "
                                f"receiver has model {t.model_id!r}")
        if h.table_hash != t.hash_bytes or h.n_params != t.n_params:
            return self._refuse("table_mismatch", f"model {t.model_id!r}: sender codec table "
                                f"{h.table_hash.hex()} ({h.n_params} parameters), receiver "
                                f"{t.hash} ({t.n_params}); rebuild both from one model file")
        events: list[Event] = []
        if self.peer is None or self.peer.session != h.session:
            self.decoder.invalidate()
            self._expected = None
            self._want_key = True
            if self.peer is not None:
                events.append(StatusEvent("ok", f"new sender session {h.session:08x}",
                                          remote=False))
        self.peer = h
        if self.refusal is not None:
            self.refusal = None
            events.append(StatusEvent("ok", f"sender accepted: model {h.model_id!r}, "
                                      f"table {t.hash}, {h.fps:g} fps", remote=False))
        return events

    # --- frames -----------------------------------------------------------------------------

    def _frames(self, pkt: Packet) -> list[Event]:
        f: Frames = pkt.payload
        if self.refusal is not None:
            self.stats["refused"] += 1
            return []
        events: list[Event] = []
        if self._expected is not None and f.first_index < self._expected:
            self.stats["stale"] += 1
            self._stale_run += 1
            if self._stale_run >= 3:   # sender restarted and we missed its HELLO
                self.decoder.invalidate()
                self._expected = None
                self._want_key = True
            return events
        self._stale_run = 0
        if self._expected is not None and f.first_index > self._expected:
            self.stats["lost_frames"] += f.first_index - self._expected
            events.append(LossEvent(self._expected, f.first_index))
        self._expected = f.first_index + f.n_frames
        if not self.decoder.can_decode(f.keymask, f.first_index, f.back):
            self.stats["undecodable"] += 1
            self._want_key = True
            return events
        try:
            frames = self.decoder.decode(f.keymask, f.n_frames, f.data, f.first_index, f.back)
        except CodecError as e:
            self.stats["malformed"] += 1
            log.debug("receiver: bad frame data: %s", e)
            self._want_key = True
            return events
        self._want_key = False
        self.stats["frames"] += f.n_frames
        events.append(FramesEvent(f.first_index, frames, pkt.timestamp_ms))
        return events

    # --- output -----------------------------------------------------------------------------

    @property
    def wants_keyframe(self) -> bool:
        """True while the receiver cannot decode (start, loss, corrupt data)."""
        return self._want_key or self.refusal == "waiting_for_hello"

    def replies(self) -> list[bytes]:
        """Packets to send back to the sender now (a rate-limited KEYFRAME_REQUEST)."""
        if not self.wants_keyframe:
            return []
        now = self.clock()
        if self._last_request is not None and now - self._last_request < self.request_interval:
            return []
        self._last_request = now
        last = self.decoder.last_index if self.decoder.synchronised else None
        why = self.refusal or ("loss" if last is not None else "start")
        last = -1 if last is None else last
        data = pack_packet(Packet(Kind.KEYFRAME_REQUEST, self._seq, _ms(self.clock),
                                  KeyframeRequest(last, why)))
        self._seq += 1
        return [self.auth.sign(data) if self.auth else data]
