"""The receiving side of a stream: packet bytes -> decoded frames and events (the
depacketiser).

:class:`Depacketiser` is fed bytes (:meth:`~Depacketiser.feed` for a framed byte stream,
:meth:`~Depacketiser.feed_datagram` for one datagram and its source address) and returns
:class:`Event` values; what it must send back (CHALLENGEs, KEYFRAME_REQUESTs) it queues
for :meth:`~Depacketiser.challenges` and :meth:`~Depacketiser.replies`. It never raises on
bad input and never blocks; every rejection is counted in :attr:`Depacketiser.stats`.
A fresh still arriving in STILL packets is reassembled (:mod:`vsynth.codec.still`),
reported once whole and acknowledged. The
session protocol both ends follow is :mod:`vsynth.codec.session`; the sending side is
:class:`~vsynth.codec.packetiser.Packetiser`.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow
from vsynth.codec.coder import FrameDecoder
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
    StillAck,
    nearest_index,
    pack_packet,
    peek,
    unpack_packet,
)
from vsynth.codec.ratelimit import RateLimiter
from vsynth.codec.session import context, to_ms
from vsynth.codec.still import StillAssembler
from vsynth.codec.table import CODEC_VERSION, CodecTable
from vsynth.errors import CodecError

__all__ = ["Depacketiser", "Event", "FramesEvent", "StatusEvent", "LossEvent",
           "SessionEvent", "StillEvent"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    """Base of what :class:`Depacketiser` reports."""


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


@dataclass(frozen=True)
class SessionEvent(Event):
    """A sender was accepted (a new session, or its HELLO announced another bundle):
    it sends ``bundle`` frames a packet at ``fps``."""

    session: int
    bundle: int
    fps: float


@dataclass(frozen=True)
class StillEvent(Event):
    """A fresh still arrived whole: ``blob`` (:func:`vsynth.codec.still.unpack_blob`)."""

    blob: bytes


#: Seconds after the session's last verified packet during which a packet that fails its
#: tag is taken for a corrupted or forged one, not the sign of a new sender session.
SESSION_ALIVE = 1.0

#: Frames a FRAMES packet may start beyond the next frame expected (or the one a HELLO
#: announced): more than the deepest playout buffer (25 frames of margin and a bundle)
#: plus two bundles. A packet further ahead (a long outage, or a lucky forgery) is not
#: taken; the sender is asked for a HELLO, which says where its stream is.
MAX_AHEAD = 32 + 2 * MAX_WIRE_BUNDLE

#: What a peer can make the receiver report (events, debug lines) without a verified
#: packet: one line a kind per source every REPORT_EVERY s, at most REPORTS_PER_MIN lines
#: a kind a minute over all sources (after a first burst of as many).
REPORT_EVERY, REPORTS_PER_MIN = 30.0, 4
#: CHALLENGEs: one per source every ``challenge_interval``, at most this many a second in
#: all (a flood from many sources cannot make the receiver a traffic reflector); as many
#: again in answer to verified HELLOs.
CHALLENGES_PER_S = 20
#: Sources remembered by the per-source limits.
SOURCES = 16

_STAT_KEYS = ("packets", "frames", "auth_failures", "replays", "malformed", "version_errors",
              "refused", "stale", "lost_frames", "undecodable", "internal_errors",
              "no_session", "challenges_sent", "challenges_suppressed", "sessions",
              "unanswered_hellos", "known_sessions_refused", "still_packets",
              "still_bytes", "stills", "ahead", "conflicts", "reports_suppressed")



class Depacketiser:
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
        Minimum seconds between CHALLENGEs to one source (they go to unverified sources;
        at most :data:`CHALLENGES_PER_S` a second in all).
    sessions : object, optional
        For one-way links: ``seen(session) -> bool`` and ``add(session)``, a persistent
        record of accepted session ids; then a HELLO that answers no challenge starts a
        session whose id is not on record.
    max_ahead : int
        Frames a FRAMES packet may start beyond the next one expected (:data:`MAX_AHEAD`).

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
                 sessions=None, max_ahead: int = MAX_AHEAD) -> None:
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
        self._expected: int | None = None   # one past the newest frame taken (losses)
        self._hint = 0                      # where the next FRAMES index is looked for
        self.max_ahead = max_ahead
        self._floor = 0                     # frames before it are decoded: never again
        self._undo = 0                      # the floor before the last packet decoded
        self._recent: deque[bytes] = deque(maxlen=64)   # digests of FRAMES taken
        self._ahead = False                 # frames too far ahead: ask for a HELLO
        self._want_key = True
        self._last_request: float | None = None
        # a challenge to a verified HELLO and one asking for a HELLO are limited apart:
        # unverified packets cannot use up what a genuine HELLO needs
        self._challenge_limits = [RateLimiter(1.0 / challenge_interval, 1, SOURCES,
                                              CHALLENGES_PER_S, CHALLENGES_PER_S, clock)
                                  for _ in range(2)]
        self._limits: dict[str, RateLimiter] = {}
        self._seq = 0
        self._outbox: list[tuple[bytes, object]] = []
        self._challenge_replies: list[bytes] = []
        self.reply_to = None
        self._reply_seen: float | None = None
        self.reply_hold = 2.0
        self.last_packet_at: float | None = None   # clock() of the last accepted packet
        self.stills = StillAssembler()
        self._acks: list[int] = []          # stills to acknowledge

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
            if self._allowed("internal_error", source) is not None:
                log.exception("receiver: internal error on a packet (dropped)")
            return []

    def _allowed(self, kind: str, source) -> int | None:
        """Whether a report of ``kind`` caused by ``source`` may be made now (see
        :data:`REPORT_EVERY`): None if not, else how many were suppressed before it."""
        lim = self._limits.get(kind)
        if lim is None:
            lim = self._limits[kind] = RateLimiter(
                1.0 / REPORT_EVERY, 1, SOURCES, REPORTS_PER_MIN / 60.0, REPORTS_PER_MIN,
                self.clock)
        n = lim.take(source)
        if n is None:
            self.stats["reports_suppressed"] += 1
        return n

    def _report(self, code: str, text: str, source) -> list[Event]:
        """A rate-limited local :class:`StatusEvent` about what ``source`` sent."""
        n = self._allowed(code, source)
        if n is None:
            return []
        more = f" ({n} similar reports suppressed before this one)" if n else ""
        return [StatusEvent(code, f"{text} from {_where(source)}{more}", remote=False)]

    def _debug(self, kind: str, source, msg: str, *args) -> None:
        if log.isEnabledFor(logging.DEBUG) and self._allowed(kind, source) is not None:
            log.debug(msg, *args)

    def _auth_failed(self, e: Exception, source) -> list[Event]:
        self.stats["auth_failures"] += 1
        now = self.clock()
        # Perhaps a new sender session: ask it to prove itself -- unless the session's own
        # packets still verify (then this one was corrupted or forged: a restarted sender
        # also announces itself with a HELLO, which is challenged in any case).
        if self.last_packet_at is None or not 0 <= now - self.last_packet_at < SESSION_ALIVE:
            self._challenge(source)
        return self._report("auth_failed", str(e), source)

    def _verify(self, data: bytes, ctx: bytes) -> bytes:
        return self.auth.verify(data, ctx) if self.auth else data

    def _packet(self, data: bytes, source) -> list[Event]:
        try:
            kind, counter, hello_session, _ = peek(data)
        except PacketVersionError as e:
            # Reported (rate-limited); not a refusal, so one corrupt datagram cannot stop a
            # good peer.
            self.stats["version_errors"] += 1
            return self._report("version_mismatch", str(e), source)
        except CodecError as e:
            self.stats["malformed"] += 1
            self._debug("malformed", source, "receiver: malformed packet: %s", e)
            return []
        if kind in (Kind.KEYFRAME_REQUEST, Kind.CHALLENGE, Kind.STILL_ACK):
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
        try:
            pkt = unpack_packet(body, self._hint if kind == Kind.FRAMES else None)
        except CodecError as e:
            self.stats["malformed"] += 1
            self._debug("malformed", source, "receiver: malformed packet: %s", e)
            return []
        if kind == Kind.HELLO:
            return self._hello(pkt, source)
        if kind == Kind.FRAMES:
            why = self._admit(pkt.payload, body)
            if why is not None:
                self.stats[why] += 1
                return []
        elif not self._replay.accept(pkt.seq):
            self.stats["replays"] += 1
            return []
        self._accepted(source)
        if kind == Kind.FRAMES:
            return self._frames(pkt)
        if kind == Kind.STILL:
            return self._still(pkt, len(data))
        return [StatusEvent(pkt.payload.code, pkt.payload.text, remote=True)]

    def _admit(self, f: Frames, body: bytes) -> str | None:
        """Why a verified FRAMES packet is not taken (a stats key), or None.

        A lucky forgery (a 4-byte tag) must cost at most its own bundle of wrong face once
        the genuine stream goes on: it cannot start more than :attr:`max_ahead` frames
        ahead; frames are taken once (a digest of the last packets); and a packet for
        frames that were decoded from a *different* packet since the last but one packet
        (one of the two was forged) makes the decoder wait for a keyframe rather than go
        on from either.
        """
        if f.first_index > max(self._expected or 0, self._hint) + self.max_ahead:
            self._ahead = True
            return "ahead"
        digest = hashlib.blake2b(body, digest_size=8).digest()
        if digest in self._recent or \
                f.first_index + 2 * self.max_ahead < (self._expected or 0):
            return "replays" if self.auth else "stale"
        if f.first_index < self._floor:
            if f.first_index < self._undo:
                return "replays" if self.auth else "stale"
            self.stats["conflicts"] += 1
            self.decoder.invalidate()
            self._floor = self._undo = f.first_index
        self._recent.append(digest)
        return None

    def _still(self, pkt: Packet, size: int) -> list[Event]:
        self.stats["still_packets"] += 1
        self.stats["still_bytes"] += size
        blob = self.stills.add(pkt.payload)
        if blob is None:
            return []
        self.stats["stills"] += 1
        self._acks.append(pkt.payload.still_id)
        return [StillEvent(blob)]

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

    def _challenge(self, source, session: int = 0, hello_seq: int = 0) -> None:
        """Queue a CHALLENGE to ``source`` answering the HELLO ``hello_seq`` of sender
        session ``session`` (0: ask a sender whose session is unknown for a HELLO).
        Rate-limited per source; the reply address is unchanged."""
        if not self._challenge_limits[session != 0].allow(source):
            self.stats["challenges_suppressed"] += 1
            return
        data = pack_packet(Packet(Kind.CHALLENGE, hello_seq, Challenge(self._nonce, session)))
        data = self.auth.sign(data, context(session, hello_seq)) if self.auth else data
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
                self._challenge(source, h.session, pkt.seq)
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
            self._expected = self._hint = self._floor = self._undo = h.next_index
            self._recent.clear()
            self._ahead = False
            self._want_key = True
            self._last_request = None
            self.stills.reset()
            self.peer = None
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
                self._challenge(source, h.session, pkt.seq)   # it answered an old challenge
            # after an outage: where the sender's frames resume (the loss still counts)
            self._hint = max(self._hint, h.next_index)
            self._ahead = False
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
        if self.peer is None or (self.peer.session, self.peer.bundle, self.peer.fps) != \
                (h.session, h.bundle, h.fps):
            events.append(SessionEvent(h.session, h.bundle, h.fps))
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
        end = f.first_index + f.n_frames
        self._expected = end if self._expected is None else max(self._expected, end)
        self._hint = max(self._hint, end)
        if not self.decoder.can_decode(f.keymask, f.first_index, f.back):
            self.stats["undecodable"] += f.n_frames
            self._want_key = True
            return events
        try:
            frames = self.decoder.decode(f.keymask, f.n_frames, f.data, f.first_index, f.back)
        except CodecError as e:
            self.stats["malformed"] += 1
            self.stats["undecodable"] += f.n_frames
            log.debug("receiver: bad frame data: %s", e)    # verified: the sender's own
            self._want_key = True
            return events
        self._want_key = False
        self._undo, self._floor = self._floor, end
        self.stats["frames"] += f.n_frames
        ts = pkt.timestamp_ms
        if ts is not None:     # 16 bits on the wire: the full value nearest our clock
            ts = nearest_index(ts, to_ms(self.clock()), 16) & 0xFFFFFFFF
        events.append(FramesEvent(f.first_index, frames, ts))
        return events

    # --- output -----------------------------------------------------------------------------

    @property
    def wants_keyframe(self) -> bool:
        """True while the receiver cannot decode (start, loss, corrupt data)."""
        return self._want_key or self.refusal == "waiting_for_hello"

    @property
    def wants_hello(self) -> bool:
        """True while the sender's frames are too far ahead to take (:data:`MAX_AHEAD`)."""
        return self._ahead

    def replies(self) -> list[bytes]:
        """Packets to send back to :attr:`reply_to` now: a rate-limited KEYFRAME_REQUEST
        (with a session), STILL_ACKs, and on a point-to-point line the pending
        CHALLENGEs."""
        out, self._challenge_replies = self._challenge_replies, []
        if self.session is not None:
            out += [self._reply(Kind.STILL_ACK, StillAck(i)) for i in self._acks]
        self._acks = []
        if not (self.wants_keyframe or self._ahead) or self.session is None:
            return out
        now = self.clock()
        if self._last_request is not None and \
                0 <= now - self._last_request < self.request_interval:
            return out
        self._last_request = now
        last = self.decoder.last_index if self.decoder.synchronised else None
        why = self.refusal or ("waiting_for_hello" if self._ahead else
                               "loss" if last is not None else "start")
        last = -1 if last is None else last
        return out + [self._reply(Kind.KEYFRAME_REQUEST, KeyframeRequest(last, why))]

    def _reply(self, kind: Kind, payload) -> bytes:
        """A control packet to the sender, signed under the session."""
        seq = self._seq
        self._seq += 1
        data = pack_packet(Packet(kind, seq, payload))
        if self.auth:
            data = self.auth.sign(data, context(self.session, seq, self._session_nonce))
        return data


def _where(source) -> str:
    """A packet's source as a report names it."""
    if source is None:
        return "the line"
    if isinstance(source, tuple) and len(source) >= 2:
        return f"{source[0]}:{source[1]}"
    return str(source)
