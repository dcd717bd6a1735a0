"""Sender and receiver state machines: frames <-> packets, sessions, handshake, loss.

:class:`Sender` turns parameter frames into packet bytes (HELLO, FRAMES, STATUS) and reacts
to CHALLENGEs and KEYFRAME_REQUESTs; :class:`Receiver` is fed bytes (:meth:`Receiver.feed`
for a framed byte stream, :meth:`Receiver.feed_datagram` for one datagram and its source
address) and returns :class:`Event` values.  Neither does I/O: the transports in
``firmware_host.link`` move the bytes.  The receiver never raises on bad input and never
blocks; every rejection is counted in :attr:`Receiver.stats`.

Sessions.  Every sender start draws a random 64-bit session id; its counters (frame
index, control sequence number) start at zero in it -- no wall clock, so a clock stepped
back on a box without a real-time clock changes nothing.  Every packet's tag covers the
session id and its full counter (:mod:`vsynth.codec.auth`).  A receiver accepts a *new*
session only from an authenticated HELLO that echoes the receiver's current random
challenge nonce:

1. a sender starts and sends HELLO (nonce: zeros) and FRAMES;
2. the receiver, having no session that verifies them, sends a CHALLENGE with a fresh
   random nonce back to the packet's *source* (rate-limited: at most one every
   ``challenge_interval`` s, and never making that source the reply address);
3. the sender answers with a HELLO echoing the nonce (and a keyframe); the receiver
   accepts the session, resets its replay state to the HELLO's counters, retires the
   nonce, and only now takes the HELLO's source as its reply address.

So recorded traffic replayed to a receiver -- even one restarted with no memory -- is
refused: its HELLOs echo an old nonce (or none) and its other packets verify only under
their own session.  A restarted sender is accepted within one round trip.  The reply
address (:attr:`Receiver.reply_to`) changes only with a packet that verified under the
current session.  For a one-way link (no back channel, no challenges) the receiver can
be given ``sessions``, a persistent record of accepted session ids (e.g.
``firmware_host.sessions.SessionFile``): a HELLO without a nonce then starts a session
whose id was never accepted before; a replay of a recorded session is refused because
its id is on record.

Without a key (``auth=None``, explicitly unauthenticated) the protocol is the same but
nothing is verified: a HELLO with a new session id is accepted at once.

Handshake checks: the receiver decodes FRAMES only after a HELLO whose codec version,
model id, table hash and parameter count match its own table; otherwise it reports a
STATUS event saying what differs and refuses the frames.  When the receiver needs a
keyframe (start, loss) it queues a KEYFRAME_REQUEST in :meth:`Receiver.replies`.

Keepalive: HELLO goes out first and, while no packet has been sent for
``hello_interval`` seconds, from :meth:`Sender.poll`; while frames flow there are none.
"""


from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow
from vsynth.codec.coder import FrameDecoder, FrameEncoder
from vsynth.codec.framing import Deframer
from vsynth.codec.packet import (
    MAX_WIRE_BUNDLE,
    NO_NONCE,
    Challenge,
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    PacketVersionError,
    Status,
    nearest_index,
    pack_packet,
    peek,
    unpack_packet,
)
from vsynth.codec.table import CODEC_VERSION, CodecTable
from vsynth.errors import CodecError

__all__ = ["Sender", "Receiver", "Event", "FramesEvent", "StatusEvent", "LossEvent",
           "context"]

log = logging.getLogger(__name__)


def _ms(clock: Callable[[], float]) -> int:
    return int(clock() * 1000) & 0xFFFFFFFF


def context(session: int, counter: int, nonce: bytes = b"") -> bytes:
    """What a tag covers besides the packet: session id, [nonce], full 64-bit counter."""
    return session.to_bytes(8, "big") + bytes(nonce) + (counter & (2**64 - 1)).to_bytes(
        8, "big")


def _new_id() -> int:
    return int.from_bytes(os.urandom(8), "big") or 1


class Sender:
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
        Seconds during which a repeated identical KEYFRAME_REQUEST or CHALLENGE is ignored.
    timestamps : bool
        Put a 16-bit sender-clock timestamp (ms) in every FRAMES packet (2 bytes; the
        receiver then measures latency when both share a clock).

    Notes
    -----
    A KEYFRAME_REQUEST naming the last frame the receiver decoded is answered by a bundle
    predicted from that frame (cheap) when the encoder still holds its state, otherwise by
    a keyframe; a CHALLENGE by a HELLO echoing its nonce and a keyframe.
    """

    def __init__(self, table: CodecTable, auth: Authenticator | None = None, bundle: int = 6,
                 hello_interval: float = 2.0, clock: Callable[[], float] = time.monotonic,
                 request_holdoff: float = 0.3, timestamps: bool = False) -> None:
        if not 1 <= bundle <= MAX_WIRE_BUNDLE:
            raise ValueError(f"bundle must be 1..{MAX_WIRE_BUNDLE}")
        self.table = table
        self.auth = auth
        self.bundle = bundle
        self.hello_interval = hello_interval
        self.clock = clock
        self.timestamps = timestamps
        self.encoder = FrameEncoder(table)
        self.session = _new_id()
        self.seq = 0                       # control packets' counter, from 0 per session
        self.nonce = NO_NONCE              # the receiver challenge the next HELLO answers
        self.frame_index = 0
        self._pending: list[np.ndarray] = []
        self.last_first_index: int | None = None   # the last FRAMES packet's frames, as
        self.last_decoded: np.ndarray | None = None  # the receiver will decode them
        self._last_hello: float | None = None
        self._last_sent: float | None = None
        self.request_holdoff = request_holdoff
        self.peer_reason: str | None = None   # why the receiver last asked (e.g. a mismatch)
        self._last_req: tuple = (None, None, -1e300)
        self._last_challenge: tuple = (None, -1e300)
        self.stats = {"packets": 0, "frames": 0, "payload_bytes": 0, "packet_bytes": 0,
                      "keyframe_requests": 0, "recoveries": 0, "bad_replies": 0,
                      "challenges": 0, "hellos": 0}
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
        answers and the next frame index."""
        self._last_hello = self.clock()
        self.stats["hellos"] += 1
        t = self.table
        return self._control(Kind.HELLO, Hello(CODEC_VERSION, t.model_id, t.hash_bytes,
                                               float(t.fps), t.n_params, self.session,
                                               self.nonce, self.encoder.next_index))

    def status(self, code: str, text: str = "") -> bytes:
        """A STATUS packet (e.g. ``"no_camera"``, ``"tracking_lost"``, ``"ok"``)."""
        return self._control(Kind.STATUS, Status(code, text[:200]))

    def push(self, frame: np.ndarray) -> list[bytes]:
        """Add one frame (n_params,); return the packets now due (possibly none)."""
        out = [self.hello()] if self._last_hello is None else []
        self._pending.append(np.asarray(frame, dtype=np.float32).reshape(-1))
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
        first = self.encoder.next_index
        keymask, data, decoded = self.encoder.encode(frames)
        self.last_first_index = first
        self.last_decoded = decoded
        self.stats["frames"] += len(frames)
        self.stats["payload_bytes"] += len(data)
        ts = (_ms(self.clock) & 0xFFFF) if self.timestamps else None
        pkt = Packet(Kind.FRAMES, first, Frames(first, len(frames), keymask & 1,
                                                self.encoder.last_back, data), ts)
        return [self._emit(pack_packet(pkt), context(self.session, first))]

    def handle(self, data: bytes) -> list[bytes]:
        """Process one packet from the receiver; return packets to send in reply.

        Never raises on bad input (counted in ``stats["bad_replies"]``).
        """
        try:
            kind, counter, _, _ = peek(bytes(data))
            if kind not in (Kind.CHALLENGE, Kind.KEYFRAME_REQUEST, Kind.STATUS):
                raise CodecError(f"a {kind.name} packet is not for a sender")
            if kind == Kind.CHALLENGE:
                ctx = context(0, counter)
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
            nonce = pkt.payload.nonce
            # One answer per holdoff whatever the nonce: replayed old challenges must not
            # make the sender spend its line on HELLOs and keyframes.
            if 0 <= now - self._last_challenge[1] < self.request_holdoff:
                return []
            self._last_challenge = (nonce, now)
            if nonce != self.nonce:
                self.nonce = nonce
                self._replay = ReplayWindow()   # the receiver's counters restart with it
            self.stats["challenges"] += 1
            self.encoder.request_keyframe()
            return [self.hello()]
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


@dataclass(frozen=True)
class Event:
    """Base of what :class:`Receiver` reports."""


@dataclass(frozen=True)
class FramesEvent(Event):
    """Decoded frames ``frames`` (n, n_params) float32, numbered from ``first_index``;
    ``timestamp_ms`` is the sender clock (ms modulo 2**32, reconstructed from 16 bits near
    the receiver's clock) when the sender sends timestamps, else None."""

    first_index: int
    frames: np.ndarray
    timestamp_ms: int | None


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
              "refused", "stale", "lost_frames", "undecodable", "internal_errors",
              "no_session", "challenges_sent", "challenges_suppressed", "sessions",
              "unanswered_hellos", "known_sessions_refused")


class Receiver:
    """Turn received bytes into decoded frames and status events.

    Parameters
    ----------
    table : CodecTable
        The receiver's own table; frames coded with any other are refused.
    auth : Authenticator, optional
        Verifies every packet (role ``"receiver"``); None only when explicitly
        unauthenticated.
    request_interval : float
        Minimum seconds between KEYFRAME_REQUESTs.
    clock : callable
        Seconds, monotonic.
    replay_window : int
        Control packets remembered by the replay window.
    challenge_interval : float
        Minimum seconds between CHALLENGEs (they go to unverified sources).
    sessions : object, optional
        For one-way links: ``seen(session) -> bool`` and ``add(session)``, a persistent
        record of accepted session ids; then a HELLO that answers no challenge starts a
        session whose id is not on record.

    Attributes
    ----------
    reply_to : object
        The source (as passed to :meth:`feed_datagram`) of the packets that verify under
        the current session: where :meth:`replies` must go (see :meth:`_accepted`).
    session : int or None
        The accepted sender session.
    """

    def __init__(self, table: CodecTable, auth: Authenticator | None = None,
                 request_interval: float = 0.1, clock: Callable[[], float] = time.monotonic,
                 replay_window: int = 64, challenge_interval: float = 0.25,
                 sessions=None) -> None:
        self.table = table
        self.auth = auth
        self.request_interval = request_interval
        self.challenge_interval = challenge_interval
        self.clock = clock
        self.sessions = sessions
        self.decoder = FrameDecoder(table)
        self.deframer = Deframer()
        self._window = replay_window
        self._replay = ReplayWindow(replay_window)
        self.stats = dict.fromkeys(_STAT_KEYS, 0)
        self.peer: Hello | None = None
        self.session: int | None = None
        self._session_nonce = NO_NONCE
        self._nonce = os.urandom(8)         # the challenge a new session's HELLO must echo
        self.refusal: str | None = "waiting_for_hello"
        self._refusal_text = "no HELLO from the sender yet"
        self._expected: int | None = None   # the next frame (older ones are replays)
        self._hint = 0                      # where the next FRAMES index is looked for
        self._want_key = True
        self._last_request: float | None = None
        self._last_challenge: float | None = None
        self._seq = 0
        self._auth_ok = True
        self._auth_reported: float | None = None
        self._outbox: list[tuple[bytes, object]] = []
        self._challenge_replies: list[bytes] = []
        self.reply_to = None
        self._reply_seen: float | None = None
        self.reply_hold = 2.0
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

    def feed_datagram(self, data: bytes, source=None) -> list[Event]:
        """Feed one unframed packet (a UDP datagram or a deframed packet).

        ``source`` is where it came from (a UDP address; None on a point-to-point line):
        a CHALLENGE provoked by this packet goes there (:meth:`challenges`), and it
        becomes :attr:`reply_to` only if the packet verifies under the session.
        """
        try:
            return self._packet(bytes(data), source)
        except Exception:
            self.stats["internal_errors"] += 1
            log.exception("receiver: internal error on a packet (dropped)")
            return []

    def _auth_failed(self, e: Exception, source) -> list[Event]:
        self.stats["auth_failures"] += 1
        self._challenge(source)      # perhaps a new sender session: ask it to prove itself
        now = self.clock()
        # Report the change, not every failure, and at most every 10 s (a flood of
        # forgeries between good packets must not flood the log).
        if self._auth_ok and (self._auth_reported is None
                              or not 0 <= now - self._auth_reported < 10.0):
            self._auth_ok = False
            self._auth_reported = now
            return [StatusEvent("auth_failed", str(e), remote=False)]
        return []

    def _verify(self, data: bytes, ctx: bytes) -> bytes:
        return self.auth.verify(data, ctx) if self.auth else data

    def _packet(self, data: bytes, source) -> list[Event]:
        try:
            kind, counter, hello_session, _ = peek(data)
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
        if kind in (Kind.KEYFRAME_REQUEST, Kind.CHALLENGE):
            self.stats["malformed"] += 1    # packets for senders
            return []
        if kind == Kind.HELLO:
            session, full = hello_session, counter
        elif self.session is None:
            self.stats["no_session"] += 1
            self._challenge(source)
            return []
        else:
            session = self.session
            full = counter if kind != Kind.FRAMES else nearest_index(counter, self._hint)
        try:
            body = self._verify(data, context(session, full))
        except AuthError as e:
            return self._auth_failed(e, source)
        self._auth_ok = True
        try:
            pkt = unpack_packet(body, self._hint if kind == Kind.FRAMES else None)
        except CodecError as e:
            self.stats["malformed"] += 1
            log.debug("receiver: malformed packet: %s", e)
            return []
        if kind == Kind.HELLO:
            return self._hello(pkt, source)
        if kind == Kind.FRAMES:
            if self._expected is not None and pkt.seq < self._expected:
                self.stats["replays" if self.auth else "stale"] += 1
                return []
        elif not self._replay.accept(pkt.seq):
            self.stats["replays"] += 1
            return []
        self._accepted(source)
        if kind == Kind.FRAMES:
            return self._frames(pkt)
        return [StatusEvent(pkt.payload.code, pkt.payload.text, remote=True)]

    def _accepted(self, source, new_session: bool = False) -> None:
        """A packet verified under the session: count it; maybe move the reply address.

        The reply address is sticky: it moves to another source only with a new session
        or after the current one sent nothing verified for ``reply_hold`` s (a sender
        behind a NAT that rebinds), so a copy of a genuine packet relayed from elsewhere
        ahead of the original cannot take it.
        """
        now = self.clock()
        self.stats["packets"] += 1
        self.last_packet_at = now
        if source == self.reply_to:
            self._reply_seen = now
        elif new_session or self.reply_to is None or self._reply_seen is None or \
                not 0 <= now - self._reply_seen < self.reply_hold:
            self.reply_to, self._reply_seen = source, now

    def _challenge(self, source) -> None:
        """Queue a CHALLENGE to ``source`` (rate-limited; the reply address is unchanged)."""
        now = self.clock()
        if self._last_challenge is not None and \
                0 <= now - self._last_challenge < self.challenge_interval:
            self.stats["challenges_suppressed"] += 1
            return
        self._last_challenge = now
        data = pack_packet(Packet(Kind.CHALLENGE, 0, Challenge(self._nonce)))
        data = self.auth.sign(data, context(0, 0)) if self.auth else data
        self.stats["challenges_sent"] += 1
        if source is None:
            self._challenge_replies.append(data)    # a point-to-point line: the only peer
        else:
            self._outbox.append((data, source))
            del self._outbox[:-8]

    def challenges(self) -> list[tuple[bytes, object]]:
        """CHALLENGE packets to send, each to its own destination (taken once)."""
        out, self._outbox = self._outbox, []
        return out

    # --- handshake --------------------------------------------------------------------------

    def _refuse(self, code: str, text: str) -> list[Event]:
        if self.refusal == code and self._refusal_text == text:
            return []
        self.refusal, self._refusal_text = code, text
        log.warning("receiver: %s", text)
        return [StatusEvent(code, text, remote=False)]

    def _fresh(self, h: Hello) -> bool:
        """Whether a HELLO of a new session may start it (see the module docstring)."""
        if self.auth is None:
            return True
        if h.nonce == self._nonce:
            return True
        if h.nonce == NO_NONCE and self.sessions is not None:
            if self.sessions.seen(h.session):
                self.stats["known_sessions_refused"] += 1
                return False
            return True
        return False

    def _hello(self, pkt: Packet, source) -> list[Event]:
        h: Hello = pkt.payload
        t = self.table
        events: list[Event] = []
        if h.session != self.session:
            if not self._fresh(h):
                self.stats["unanswered_hellos"] += 1
                self._challenge(source)
                return []
            if self.sessions is not None and self.auth is not None:
                self.sessions.add(h.session)
            if self.session is not None:
                events.append(StatusEvent("ok", f"new sender session {h.session:016x}",
                                          remote=False))
            self.session, self._session_nonce = h.session, h.nonce
            self._nonce = os.urandom(8)        # retired: a replay cannot answer it
            self._replay = ReplayWindow(self._window)
            self._replay.start_at(pkt.seq)     # the session's older packets: never
            self._seq = 0
            self.decoder.invalidate()
            self._expected = self._hint = h.next_index
            self._want_key = True
            self._last_request = None
            self.stats["sessions"] += 1
            self._accepted(source, new_session=True)
        elif not self._replay.accept(pkt.seq):
            self.stats["replays"] += 1
            return []
        else:
            if h.nonce == self._nonce:        # answers our challenge: counters restart
                self._session_nonce, self._seq = h.nonce, 0
                self._nonce = os.urandom(8)
            elif h.nonce != self._session_nonce:
                self._challenge(source)       # it answered an old (replayed) challenge
            # after an outage: where the sender's frames resume (the loss still counts)
            self._hint = max(self._hint, h.next_index)
            self._accepted(source)
        if h.codec_version != CODEC_VERSION:
            return events + self._refuse("codec_mismatch", f"sender codec version "
                                         f"{h.codec_version}, receiver codec version "
                                         f"{CODEC_VERSION}")
        if h.model_id != t.model_id:
            return events + self._refuse("model_mismatch", f"sender uses model "
                                         f"{h.model_id!r}, receiver has model {t.model_id!r}")
        if h.table_hash != t.hash_bytes or h.n_params != t.n_params:
            return events + self._refuse(
                "table_mismatch", f"model {t.model_id!r}: sender codec table "
                f"{h.table_hash.hex()} ({h.n_params} parameters), receiver {t.hash} "
                f"({t.n_params}); rebuild both from one model file")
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
            self.stats["refused"] += f.n_frames      # frames, as every frame counter
            return []
        events: list[Event] = []
        if self._expected is not None and f.first_index > self._expected:
            self.stats["lost_frames"] += f.first_index - self._expected
            events.append(LossEvent(self._expected, f.first_index))
        self._expected = self._hint = f.first_index + f.n_frames
        if not self.decoder.can_decode(f.keymask, f.first_index, f.back):
            self.stats["undecodable"] += f.n_frames
            self._want_key = True
            return events
        try:
            frames = self.decoder.decode(f.keymask, f.n_frames, f.data, f.first_index, f.back)
        except CodecError as e:
            self.stats["malformed"] += 1
            self.stats["undecodable"] += f.n_frames
            log.debug("receiver: bad frame data: %s", e)
            self._want_key = True
            return events
        self._want_key = False
        self.stats["frames"] += f.n_frames
        ts = pkt.timestamp_ms
        if ts is not None:     # 16 bits on the wire: the full value nearest our clock
            ts = nearest_index(ts, _ms(self.clock), 16) & 0xFFFFFFFF
        events.append(FramesEvent(f.first_index, frames, ts))
        return events

    # --- output -----------------------------------------------------------------------------

    @property
    def wants_keyframe(self) -> bool:
        """True while the receiver cannot decode (start, loss, corrupt data)."""
        return self._want_key or self.refusal == "waiting_for_hello"

    def replies(self) -> list[bytes]:
        """Packets to send back to :attr:`reply_to` now: a rate-limited KEYFRAME_REQUEST
        (with a session), and on a point-to-point line the pending CHALLENGEs."""
        out, self._challenge_replies = self._challenge_replies, []
        if not self.wants_keyframe or self.session is None:
            return out
        now = self.clock()
        if self._last_request is not None and \
                0 <= now - self._last_request < self.request_interval:
            return out
        self._last_request = now
        last = self.decoder.last_index if self.decoder.synchronised else None
        why = self.refusal or ("loss" if last is not None else "start")
        last = -1 if last is None else last
        seq = self._seq
        self._seq += 1
        data = pack_packet(Packet(Kind.KEYFRAME_REQUEST, seq, KeyframeRequest(last, why)))
        if self.auth:
            data = self.auth.sign(data, context(self.session, seq, self._session_nonce))
        return out + [data]
