"""Expose an inner tensor of an ONNX model as an extra output, on its bytes.

A Piper voice's graph computes every phoneme id's duration (the ``Ceil`` of its duration
predictor, in audio frames) but does not output it. Piper's own patch marks that tensor as
an output with the ``onnx`` package, whose import and model round trip cost about a second
of CPU per load: more than the voice's whole sentence. This does the same on the
serialised model in about 10 ms (and the copy of the model's bytes): it walks the protobuf
wire format just far enough to find the node (``ModelProto.graph`` field 7,
``GraphProto.node`` 1, ``NodeProto.output`` 2 and ``op_type`` 4, ``GraphProto.output`` 12),
parsing only the nodes whose bytes hold the op type's field, then appends a second
``graph`` field holding only the new output. Protobuf merges repeated occurrences of a
message field, so the parser (onnxruntime's) sees the graph with one more output, as
:func:`onnx.helper` would make it.
"""

from __future__ import annotations

from collections.abc import Iterator

__all__ = ["outputs_of", "graph_outputs", "with_output"]

_GRAPH, _NODE, _NODE_OUTPUT, _OP_TYPE, _GRAPH_OUTPUT, _NAME = 7, 1, 2, 4, 12, 1
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5


def _varint(b, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(b):
            raise ValueError("truncated protobuf varint")
        x = b[i]
        i += 1
        value |= (x & 0x7F) << shift
        shift += 7
        if x < 0x80:
            return value, i


def _fields(b, i: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """``(field, wire_type, start, end)`` of each field of the message ``b[i:end]``;
    for a varint field ``start`` is its value."""
    while i < end:
        key, i = _varint(b, i)
        field, wire = key >> 3, key & 7
        if wire == _LEN:
            n, i = _varint(b, i)
            if i + n > end:
                raise ValueError("truncated protobuf field")
            yield field, wire, i, i + n
            i += n
        elif wire == _VARINT:
            v, i = _varint(b, i)
            yield field, wire, v, i
        elif wire in (_I64, _I32):
            n = 8 if wire == _I64 else 4
            yield field, wire, i, i + n
            i += n
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")


def _graph_fields(b) -> Iterator[tuple[int, int, int, int]]:
    """The fields of the model's graph (of all its ``graph`` fields, which protobuf
    merges into one: so a model :func:`with_output` made reads as a parser reads it)."""
    spans = [(s, e) for field, wire, s, e in _fields(b, 0, len(b))
             if field == _GRAPH and wire == _LEN]
    if not spans:
        raise ValueError("not an ONNX model: no graph")
    for gs, ge in spans:
        yield from _fields(b, gs, ge)


def outputs_of(model: bytes, op_type: str) -> list[str]:
    """Names of the tensors that the main graph's ``op_type`` nodes compute."""
    data = bytes(model)
    b = memoryview(data)
    # A node can only be an op_type node if its bytes hold that op_type field: the others
    # (all but a few of thousands) are passed over without being parsed.
    op_field = _key_and_length(_OP_TYPE, len(op_type.encode())) + op_type.encode()
    names = []
    for field, wire, s, e in _graph_fields(b):
        if field != _NODE or wire != _LEN or data.find(op_field, s, e) < 0:
            continue
        outs, op = [], None
        for f, w, ns, ne in _fields(b, s, e):
            if f == _NODE_OUTPUT and w == _LEN:
                outs.append(bytes(b[ns:ne]).decode())
            elif f == _OP_TYPE and w == _LEN:
                op = bytes(b[ns:ne]).decode()
        if op == op_type:
            names += outs
    return names


def graph_outputs(model: bytes) -> list[str]:
    """Names of the main graph's outputs."""
    b = memoryview(model)
    names = []
    for field, wire, s, e in _graph_fields(b):
        if field == _GRAPH_OUTPUT and wire == _LEN:
            for f, w, ns, ne in _fields(b, s, e):
                if f == _NAME and w == _LEN:
                    names.append(bytes(b[ns:ne]).decode())
    return names


def _varint_bytes(n: int) -> bytes:
    out = bytearray()
    while True:
        low, n = n & 0x7F, n >> 7
        out.append(low | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _key_and_length(field: int, n: int) -> bytes:
    """The bytes that start a length-delimited ``field`` of ``n`` bytes."""
    return _varint_bytes(field << 3 | _LEN) + _varint_bytes(n)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _key_and_length(field, len(payload)) + payload


def with_output(model: bytes, tensor: str) -> bytes:
    """The model with ``tensor`` added to its graph's outputs (after the existing ones).

    Raises
    ------
    ValueError
        If the bytes are not a model, or ``tensor`` is already an output.
    """
    if tensor in graph_outputs(model):
        raise ValueError(f"{tensor} is already an output")
    value_info = _length_delimited(_NAME, tensor.encode())
    return model + _length_delimited(_GRAPH, _length_delimited(_GRAPH_OUTPUT, value_info))
