"""The sending side of a stream: parameter frames -> packet bytes (the packetiser).

:class:`Packetiser` bundles codec-coordinate frames into FRAMES packets (range-coded by
:class:`~vsynth.codec.coder.FrameEncoder`), sends HELLO first and as a keepalive, STATUS
on request, a fresh still of the wearer a little at a time (:mod:`vsynth.codec.still`),
and answers the receiver's CHALLENGEs, KEYFRAME_REQUESTs and STILL_ACKs. The session
protocol both ends follow is :mod:`vsynth.codec.session`; the receiving side is
:class:`~vsynth.codec.depacketiser.Depacketiser`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow
from vsynth.codec.coder import FrameEncoder
from vsynth.codec.packet import (
    MAX_PACKET,
    MAX_WIRE_BUNDLE,
    NO_NONCE,
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    Status,
    StillChunk,
    pack_packet,
    peek,
    unpack_packet,
)
from vsynth.codec.session import context, new_session_id, to_ms
from vsynth.codec.still import StillSender
from vsynth.codec.table import CODEC_VERSION, CodecTable
from vsynth.errors import CodecError

__all__ = ["Packetiser", "JUMP"]

log = logging.getLogger(__name__)

#: A jump, in frame-to-frame steps (``jump_scale``) of one coordinate: above every step
#: within the bundled speaker's training clips (at most 9.2 in 5920 steps of 80 clips),
#: below a cut between two of his clips (19 and more).
JUMP = 12.0
#: Coded bytes a FRAMES packet may carry: MAX_PACKET less its header (at most 7 bytes) and
#: room to spare.
_FRAMES_DATA_MAX = MAX_PACKET - 24


class Packetiser:
    """Code frames into packets.

    Parameters
    ----------
    table : CodecTable
    auth : Authenticator, optional
        Signs every packet (role ``"sender"``); None only when explicitly unauthenticated.
    bundle : int
        Frames per FRAMES packet (1..8); more frames amortise the header and tag but add
        ``(bundle - 1) / fps`` of latency (6 at 25 fps: 200 ms).
    hello_interval : float
        Seconds of silence after which :meth:`poll` sends a keepalive HELLO.
    clock : callable
        Seconds, monotonic (``time.monotonic``); injectable for tests.
    request_holdoff : float
        Seconds during which a repeated identical KEYFRAME_REQUEST, or a second CHALLENGE
        that names no session (it asks only for a HELLO), is ignored.
    timestamps : bool
        Put a 16-bit sender-clock timestamp (ms) in every FRAMES packet (2 bytes; the
        receiver then measures latency when both share a clock).
    still_rate : float
        Bit/s of STILL packets while a fresh still (:meth:`send_still`) is on its way.
    keyframe_interval : int, optional
        Frames between keyframes nothing asked for (default the table's; see
        :class:`~vsynth.codec.coder.FrameEncoder`).
    jump_scale : ndarray, shape (n_params,), optional
        A frame-to-frame step of each coordinate (positive; e.g. the coding's
        ``jump_scale``): a
        frame more than :data:`JUMP` of them from the one before (a cut, a tracker jump)
        ends the bundle before it and starts the next one, which the encoder then makes a
        keyframe (default: bundles are never split).

    Notes
    -----
    A KEYFRAME_REQUEST naming the last frame the receiver decoded is answered by a bundle
    predicted from that frame (cheap) when the encoder still holds its state, otherwise by
    a keyframe; a CHALLENGE to the latest HELLO of this session by a HELLO echoing its
    nonce and a keyframe (each HELLO is answered once: the answer is a newer HELLO), a
    CHALLENGE naming no session by a HELLO (at most one a ``request_holdoff``), and any
    other CHALLENGE (an old one replayed, another session's) not at all.
    """

    def __init__(self, table: CodecTable, auth: Authenticator | None = None, bundle: int = 6,
                 hello_interval: float = 2.0, clock: Callable[[], float] = time.monotonic,
                 request_holdoff: float = 0.3, timestamps: bool = False,
                 still_rate: float = 8000.0, keyframe_interval: int | None = None,
                 jump_scale: np.ndarray | None = None) -> None:
        if not 1 <= bundle <= MAX_WIRE_BUNDLE:
            raise ValueError(f"bundle must be 1..{MAX_WIRE_BUNDLE}")
        self.table = table
        self.auth = auth
        self.bundle = bundle
        self.hello_interval = hello_interval
        self.clock = clock
        self.timestamps = timestamps
        self.still_rate = still_rate
        self.still: StillSender | None = None
        self.encoder = FrameEncoder(table, keyframe_interval=keyframe_interval)
        self.jump_scale = None if jump_scale is None else \
            np.asarray(jump_scale, np.float32).ravel()
        if self.jump_scale is not None and not np.all(self.jump_scale > 0):
            raise ValueError("jump_scale must be positive")
        self.session = new_session_id()
        self.seq = 0                       # control packets' counter, from 0 per session
        self.nonce = NO_NONCE              # the receiver challenge the next HELLO answers
        self.frame_index = 0
        self._pending: list[np.ndarray] = []
        self._taken = 0.0                  # timestamp of the last frame pushed
        self.last_first_index: int | None = None   # the last flush's frames, as the
        self.last_decoded: np.ndarray | None = None  # receiver will decode them
        self._last_hello: float | None = None
        self._last_sent: float | None = None
        self.request_holdoff = request_holdoff
        self.peer_reason: str | None = None   # why the receiver last asked (e.g. a mismatch)
        self._last_req: tuple = (None, None, -1e300)
        self._last_probe = -1e300          # when a CHALLENGE naming no session was answered
        self.hello_seq: int | None = None  # the latest HELLO's sequence number
        self.stats = {"packets": 0, "frames": 0, "payload_bytes": 0, "packet_bytes": 0,
                      "keyframe_requests": 0, "recoveries": 0, "bad_replies": 0,
                      "challenges": 0, "hello_requests": 0, "hellos": 0, "still_packets": 0,
                      "still_bytes": 0, "stills_acked": 0, "jumps": 0}
        self._replay = ReplayWindow()

    def _emit(self, data: bytes, ctx: bytes) -> bytes:
        if self.auth:
            data = self.auth.sign(data, ctx)
        self._last_sent = self.clock()
        self.stats["packets"] += 1
        self.stats["packet_bytes"] += len(data)
        return data

    def _control(self, kind: Kind, payload) -> bytes:
        seq = self.seq
        self.seq += 1
        return self._emit(pack_packet(Packet(kind, seq, payload)), context(self.session, seq))

    def hello(self) -> bytes:
        """A HELLO: codec version, model, table hash, frame rate, session, the challenge it
        answers, the next frame index and the bundle size."""
        self._last_hello = self.clock()
        self.hello_seq = self.seq
        self.stats["hellos"] += 1
        t = self.table
        return self._control(Kind.HELLO, Hello(CODEC_VERSION, t.model_id, t.hash_bytes,
                                               float(t.fps), t.n_params, self.session,
                                               self.nonce, self.encoder.next_index,
                                               self.bundle))

    def send_still(self, blob: bytes) -> None:
        """Send ``blob`` (:func:`vsynth.codec.still.pack_blob`) as STILL packets from now
        on, one behind each FRAMES packet while ``still_rate`` bit/s allow, until the
        receiver acknowledges it (a new receiver session gets it again)."""
        self.still = StillSender(blob, self.still_rate)

    def _still_packet(self, chunk: StillChunk) -> bytes:
        data = self._control(Kind.STILL, chunk)
        self.stats["still_packets"] += 1
        self.stats["still_bytes"] += len(data)
        return data

    def status(self, code: str, text: str = "") -> bytes:
        """A STATUS packet (e.g. ``"no_camera"``, ``"tracking_lost"``, ``"ok"``)."""
        return self._control(Kind.STATUS, Status(code, text[:200]))

    def push(self, frame: np.ndarray, timestamp: float | None = None) -> list[bytes]:
        """Add one frame (n_params,) taken at ``timestamp`` (seconds of the monotonic
        clock, e.g. the camera's; default now); return the packets now due (possibly
        none). A FRAMES packet carries the timestamp of its last frame."""
        out = [self.hello()] if self._last_hello is None else []
        frame = np.asarray(frame, dtype=np.float32).reshape(-1)
        if self._pending and self.jump_scale is not None and \
                np.max(np.abs(frame - self._pending[-1]) / self.jump_scale) > JUMP:
            out.extend(self.flush())
            self.stats["jumps"] += 1
        self._pending.append(frame)
        self._taken = self.clock() if timestamp is None else timestamp
        self.frame_index += 1
        if len(self._pending) >= self.bundle:
            out.extend(self.flush())
        return out

    def poll(self) -> list[bytes]:
        """A keepalive HELLO when nothing was sent for ``hello_interval`` s (else none)."""
        if self._last_sent is None or self.clock() - self._last_sent >= self.hello_interval:
            return [self.hello()]
        return []

    def flush(self) -> list[bytes]:
        """Send the frames pushed so far as one FRAMES packet (none if there are none)."""
        if not self._pending:
            return []
        frames = np.stack(self._pending)
        self._pending = []
        out, sent = [], []
        self.last_first_index = self.encoder.next_index
        while len(frames):
            first = self.encoder.next_index
            keymask, data, decoded = self.encoder.encode(frames, max_bytes=_FRAMES_DATA_MAX)
            n = len(decoded)        # fewer than pushed only when they would overflow a packet
            sent.append(decoded)
            self.stats["frames"] += n
            self.stats["payload_bytes"] += len(data)
            ts = (to_ms(self._taken) & 0xFFFF) if self.timestamps else None
            pkt = Packet(Kind.FRAMES, first, Frames(first, n, keymask & 1,
                                                    self.encoder.last_back, data), ts)
            out.append(self._emit(pack_packet(pkt), context(self.session, first)))
            frames = frames[n:]
        self.last_decoded = np.concatenate(sent)
        # A still's chunk goes right behind the frames, when its bucket allows: on a
        # serial line it is through before the next frames are due, never delaying them.
        chunk = self.still.due(self.clock()) if self.still is not None else None
        if chunk is not None:
            out.append(self._still_packet(chunk))
        return out

    def _challenge_body(self, data: bytes, counter: int) -> bytes:
        """A CHALLENGE's packet, verified as one to this session's HELLO ``counter`` or as
        one naming no session (sequence number 0); AuthError otherwise."""
        if not self.auth:
            return data
        try:
            return self.auth.verify(data, context(self.session, counter))
        except AuthError:
            if counter != 0:
                raise
        return self.auth.verify(data, context(0, 0))

    def handle(self, data: bytes) -> list[bytes]:
        """Process one packet from the receiver; return packets to send in reply.

        Never raises on bad input (counted in ``stats["bad_replies"]``).
        """
        try:
            kind, counter, _, _ = peek(bytes(data))
            if kind not in (Kind.CHALLENGE, Kind.KEYFRAME_REQUEST, Kind.STATUS,
                            Kind.STILL_ACK):
                raise CodecError(f"a {kind.name} packet is not for a sender")
            if kind == Kind.CHALLENGE:
                body = self._challenge_body(bytes(data), counter)
            else:
                ctx = context(self.session, counter, self.nonce)
                body = self.auth.verify(data, ctx) if self.auth else bytes(data)
            pkt = unpack_packet(body)
            if kind != Kind.CHALLENGE and self.auth and not self._replay.accept(pkt.seq):
                raise CodecError("replayed packet")
        except (CodecError, TypeError, ValueError, IndexError) as e:
            self.stats["bad_replies"] += 1
            log.debug("sender: refused a reply: %s", e)
            return []
        now = self.clock()
        if pkt.kind == Kind.CHALLENGE:
            c = pkt.payload
            if c.session != self.session:       # it knows no session: it wants a HELLO
                if 0 <= now - self._last_probe < self.request_holdoff:
                    return []
                self._last_probe = now
                self.stats["hello_requests"] += 1
                return [self.hello()]
            if pkt.seq != self.hello_seq:       # not to the latest HELLO: answered already
                self.stats["bad_replies"] += 1
                return []
            if c.nonce != self.nonce:
                self.nonce = c.nonce
                self._replay = ReplayWindow()   # the receiver's counters restart with it
            self.stats["challenges"] += 1
            self.encoder.request_keyframe()
            if self.still is not None:
                self.still.restart()            # perhaps a receiver that never had it
            return [self.hello()]
        if pkt.kind == Kind.STILL_ACK:
            if self.still is not None and pkt.payload.still_id == self.still.still_id \
                    and not self.still.acked:
                self.still.acked = True
                self.stats["stills_acked"] += 1
            return []
        if pkt.kind == Kind.STATUS:
            self.peer_reason = pkt.payload.code
            return []
        if pkt.kind == Kind.KEYFRAME_REQUEST:
            req: KeyframeRequest = pkt.payload
            if (req.last_index, req.reason) == self._last_req[:2] and \
                    0 <= now - self._last_req[2] < self.request_holdoff:
                return []          # the answer to this one is already on its way
            self._last_req = (req.last_index, req.reason, now)
            self.peer_reason = req.reason
            self.stats["keyframe_requests"] += 1
            if req.last_index >= 0 and self.encoder.recover_from(req.last_index):
                self.stats["recoveries"] += 1
            else:
                self.encoder.request_keyframe()
            if req.reason == "waiting_for_hello":
                return [self.hello()]
        return []
