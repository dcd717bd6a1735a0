"""The face-parameter codec: quantisation, entropy coding, packets, framing, concealment.

Pure computation (numpy, scipy, msgpack, stdlib): no device I/O.  The pieces, in data-flow
order:

``table``      :class:`CodecTable` -- steps, priors and predictor, from the model and
               the :class:`TableSettings`
``transform``  :class:`StreamCoding` -- parameters <-> decorrelated codec coordinates and
               the table over them; :func:`coding_for_model` (both ends of a link)
``coder``      :class:`FrameEncoder` / :class:`FrameDecoder` -- frames <-> coded bytes;
               :func:`fit_table` -- a table whose step is measured on a track
``packet``     the wire format: 2-byte FRAMES headers, versioned control packets
``auth``       :class:`Authenticator` (session-bound truncated HMAC-SHA256 tags),
               :class:`ReplayWindow`
``framing``    COBS/R + CRC-16 framing for byte streams, :class:`Deframer`
``session``    what both ends share: session ids, the handshake, the tags' context
``packetiser`` :class:`Packetiser` -- the sending side: frames -> packets, HELLO, replies
``depacketiser`` :class:`Depacketiser` -- the receiving side: packets -> frames and
               events, challenges, keyframe requests, loss
``ratelimit``  :class:`RateLimiter` -- what a peer triggers, limited per source and in all
``still``      a fresh still of the wearer sent a little at a time: :class:`StillSender`
               (in :class:`Packetiser`), :class:`StillAssembler` (in :class:`Depacketiser`)
``playout``    :class:`PlayoutBuffer`: the jitter buffer, sized from the sender's bundle,
               and concealment

Wiring (sketch)::

    coding = coding_for_model(model, bitrate=1050)   # both ends, from the model file
    table = coding.table                             # its hash travels in HELLO

    # capture box                                  # receiver
    tx = Packetiser(table, auth=auth, bundle=6)      rx = Depacketiser(table, auth=auth)
    for params, t in tracker:                        for pkt in link.recv(0.01):
        z = coding.forward(params)                       for ev in rx.feed_datagram(pkt):
        for pkt in tx.push(z, t):                            if isinstance(ev, FramesEvent):
            link.send(pkt)                                       play.push(ev.first_index,
    for pkt in link.recv(0):                                               ev.frames)
        for r in tx.handle(pkt):                     for r in rx.replies(): link.send(r)
            link.send(r)                             z, state = play.pop()   # each tick
                                                     params = coding.inverse(z)

The table is rebuilt deterministically from the coding stored in the model's extras
(:meth:`StreamCoding.to_extras`); the HELLO handshake compares table hashes, so two ends
whose numpy rounded a float32 step differently refuse each other rather than decode
garbage.
"""

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow, parse_key, tag_length
from vsynth.codec.coder import (
    MAX_BUNDLE,
    TRAIN_BUNDLE,
    FrameDecoder,
    FrameEncoder,
    encode_track,
    fit_table,
    measure_bits,
)
from vsynth.codec.depacketiser import (
    Depacketiser,
    Event,
    FramesEvent,
    LossEvent,
    SessionEvent,
    StatusEvent,
    StillEvent,
)
from vsynth.codec.framing import Deframer, cobs_decode, cobs_encode, crc16, frame
from vsynth.codec.packet import (
    MAX_PACKET,
    MAX_WIRE_BUNDLE,
    NO_NONCE,
    PACKET_VERSION,
    STATUS_CODES,
    Challenge,
    Frames,
    Hello,
    KeyframeRequest,
    Kind,
    Packet,
    PacketVersionError,
    Status,
    pack_packet,
    peek,
    sanitise,
    unpack_packet,
)
from vsynth.codec.packetiser import Packetiser
from vsynth.codec.playout import PlayoutBuffer, PlayoutState
from vsynth.codec.ratelimit import RateLimiter
from vsynth.codec.session import context
from vsynth.codec.still import StillBlob, pack_blob, unpack_blob
from vsynth.codec.table import CODEC_VERSION, LINK_BITRATE, QUANT_OFFSET, CodecTable, TableSettings
from vsynth.codec.transform import CodingDesign, StreamCoding, coding_for_model

__all__ = [
    "CODEC_VERSION", "LINK_BITRATE", "QUANT_OFFSET", "TRAIN_BUNDLE", "CodecTable", "TableSettings",
    "StreamCoding", "CodingDesign", "coding_for_model", "FrameEncoder", "FrameDecoder",
    "encode_track", "measure_bits", "fit_table", "MAX_BUNDLE",
    "PACKET_VERSION", "MAX_PACKET", "MAX_WIRE_BUNDLE", "NO_NONCE", "STATUS_CODES", "Kind",
    "Packet", "Hello", "Frames", "KeyframeRequest", "Status", "Challenge",
    "PacketVersionError", "pack_packet", "unpack_packet", "peek", "sanitise",
    "AuthError", "Authenticator", "ReplayWindow", "parse_key", "tag_length",
    "Deframer", "frame", "cobs_encode", "cobs_decode", "crc16",
    "Packetiser", "Depacketiser", "context", "Event", "FramesEvent", "StatusEvent", "LossEvent",
    "SessionEvent", "StillEvent", "StillBlob", "pack_blob", "unpack_blob",
    "PlayoutBuffer", "PlayoutState", "RateLimiter",
]
