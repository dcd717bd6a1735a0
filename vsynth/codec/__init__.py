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

Wiring (sketch)::

    table = CodecTable.build(model.id, np.sqrt(model.eigenvalues), weights=sensitivity,
                             bitrate=1300, fps=25, mean=model.mean_params, train=track)
    header, arrays = table.to_entries()          # store both in the model .npz
    table = CodecTable.from_entries(header, arrays)   # on load (checks version and hash)

    # capture box                                  # receiver
    tx = Sender(table, auth=auth, bundle=4)          rx = Receiver(table, auth=auth)
    for params in tracker:                           for pkt in link.recv(0.01):
        for pkt in tx.push(params):                      for ev in rx.feed_datagram(pkt):
            link.send(pkt)                                   if isinstance(ev, FramesEvent):
    for pkt in link.recv(0):                                     play.push(ev.first_index,
        for r in tx.handle(pkt):                                           ev.frames)
            link.send(r)                             for r in rx.replies(): link.send(r)
                                                     frame, state = play.pop()   # each tick

Store the table in the model file rather than rebuilding it on the receiver: the build is
deterministic, but the hash covers float32 steps and rounded priors, and a different
numpy/scipy could in principle round one of them differently.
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
