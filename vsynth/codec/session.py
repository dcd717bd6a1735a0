"""What both ends of a stream share: sessions, the handshake, the tag context.

The :class:`~vsynth.codec.packetiser.Packetiser` (sending side) turns frames into packets;
the :class:`~vsynth.codec.depacketiser.Depacketiser` (receiving side) turns packets back
into frames and events. Neither does I/O: the transports in ``firmware_host.link`` move the
bytes. This module holds the protocol they agree on.

Sessions.  Every sender start draws a random 64-bit session id; its counters (frame
index, control sequence number) start at zero in it -- no wall clock, so a clock stepped
back on a box without a real-time clock changes nothing.  Every packet's tag covers the
session id and its full counter (:func:`context`, :mod:`vsynth.codec.auth`).  A receiver
accepts a *new* session only from an authenticated HELLO that echoes the receiver's
current random challenge nonce:

1. a sender starts and sends HELLO (nonce: zeros) and FRAMES;
2. the receiver, having no session that verifies them, sends a CHALLENGE with a fresh
   random nonce back to the packet's *source* (rate-limited per source: at most one every
   ``challenge_interval`` s, and never making that source the reply address).  A
   CHALLENGE to a verified HELLO is bound to it: its sequence number is the HELLO's and
   its tag's context the HELLO's session (:func:`context`), and the sender takes it only
   while that HELLO is its latest; other packets get a CHALLENGE naming no session,
   which only asks the sender for a HELLO;
3. the sender answers a bound CHALLENGE with a (newer) HELLO echoing the nonce (and a
   keyframe); the receiver accepts the session, resets its replay state to the HELLO's
   counters, retires the nonce, and only now takes the HELLO's source as its reply
   address.  A recorded CHALLENGE replayed to the sender is therefore refused (another
   session's, or an older HELLO's), and no holdoff drops a genuine re-challenge.

So recorded traffic replayed to a receiver -- even one restarted with no memory -- is
refused: its HELLOs echo an old nonce (or none) and its other packets verify only under
their own session.  A restarted sender is accepted within one round trip.  The reply
address (:attr:`Depacketiser.reply_to`) changes only with a packet that verified under the
current session.  For a one-way link (no back channel, no challenges) the receiver can
be given ``sessions``, a persistent record of accepted session ids (e.g.
``firmware_host.receive.sessions.SessionFile``): a HELLO without a nonce then starts a
session whose id was never accepted before; a replay of a recorded session is refused
because its id is on record.

Without a key (``auth=None``, explicitly unauthenticated) the protocol is the same but
nothing is verified: a HELLO with a new session id is accepted at once.

Handshake checks: the receiver decodes FRAMES only after a HELLO whose codec version,
model id, table hash and parameter count match its own table; otherwise it reports a
STATUS event saying what differs and refuses the frames.  When the receiver needs a
keyframe (start, loss) it queues a KEYFRAME_REQUEST.

Keepalive: HELLO goes out first and, while no packet has been sent for
``hello_interval`` seconds, from :meth:`Packetiser.poll`; while frames flow there are none.
"""

from __future__ import annotations

import os

__all__ = ["context", "new_session_id", "to_ms"]


def to_ms(seconds: float) -> int:
    """``seconds`` of a monotonic clock as milliseconds modulo 2**32 (the wire's clock)."""
    return int(seconds * 1000) & 0xFFFFFFFF


def context(session: int, counter: int, nonce: bytes = b"") -> bytes:
    """What a tag covers besides the packet: session id, [nonce], full 64-bit counter."""
    return session.to_bytes(8, "big") + bytes(nonce) + (counter & (2**64 - 1)).to_bytes(
        8, "big")


def new_session_id() -> int:
    """A random, non-zero 64-bit session id (drawn at every sender start)."""
    return int.from_bytes(os.urandom(8), "big") or 1
