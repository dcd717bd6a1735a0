"""The face-parameter codec: quantisation, entropy coding, packets, framing, concealment.

Pure computation (numpy, scipy, msgpack, stdlib): no device I/O.  The pieces, in data-flow
order:

``table``      :class:`CodecTable` -- steps, priors and predictor, from the model
``coder``      :class:`FrameEncoder` / :class:`FrameDecoder` -- frames <-> coded bytes
``packet``     the msgpack schema ``[version, kind, seq, timestamp_ms, payload]``
``auth``       :class:`Authenticator` (truncated HMAC-SHA256), :class:`ReplayWindow`
``framing``    COBS + CRC-16 framing for byte streams, :class:`Deframer`
``stream``     :class:`Sender` / :class:`Receiver` state machines (handshake, loss)
``playout``    :class:`PlayoutBuffer` concealment
"""

from vsynth.codec.auth import Authenticator, AuthError, ReplayWindow, initial_seq, parse_key
from vsynth.codec.coder import MAX_BUNDLE, FrameDecoder, FrameEncoder, measure_bits
from vsynth.codec.framing import Deframer, cobs_decode, cobs_encode, crc16, frame
from vsynth.codec.packet import (
                               MAX_PACKET,
                               PACKET_VERSION,
                               STATUS_CODES,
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
from vsynth.codec.playout import PlayoutBuffer, PlayoutState
from vsynth.codec.stream import Event, FramesEvent, LossEvent, Receiver, Sender, StatusEvent
from vsynth.codec.synthetic import smooth_trajectory
from vsynth.codec.table import CODEC_VERSION, CodecTable

__all__ = [
    "CODEC_VERSION", "CodecTable",
    "FrameEncoder", "FrameDecoder", "measure_bits", "MAX_BUNDLE",
    "PACKET_VERSION", "MAX_PACKET", "STATUS_CODES", "Kind", "Packet", "Hello", "Frames",
    "KeyframeRequest", "Status", "PacketVersionError", "pack_packet", "unpack_packet",
    "AuthError", "Authenticator", "ReplayWindow", "parse_key", "initial_seq",
    "Deframer", "frame", "cobs_encode", "cobs_decode", "crc16",
    "Sender", "Receiver", "Event", "FramesEvent", "StatusEvent", "LossEvent",
    "PlayoutBuffer", "PlayoutState",
    "smooth_trajectory",
]
