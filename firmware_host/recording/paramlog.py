"""The parameter log: rows appended as msgpack records (flushed: a ``kill -9`` loses
nothing written), and the ``vsynth.param_stream`` ``.npz`` a log becomes."""

from __future__ import annotations

import os
from pathlib import Path

import msgpack
import numpy as np

from firmware_host.recording.names import recordings
from vsynth.npzfile import load_npz, save_npz

__all__ = ["STREAM_KIND", "MAX_LOG_RECORD", "read_log", "rows_to_arrays", "save_rows",
           "load_stream"]

STREAM_KIND = "vsynth.param_stream"
MAX_LOG_RECORD = 1 << 20


def read_log(path: Path) -> tuple[dict, list[dict]]:
    """The header and rows of a parameter log, up to its last whole record (bounded
    reads: a record over :data:`MAX_LOG_RECORD` bytes or a torn tail ends the log)."""
    header: dict = {}
    rows: list[dict] = []
    up = msgpack.Unpacker(raw=False, max_buffer_size=MAX_LOG_RECORD)
    with open(path, "rb") as f:
        while chunk := f.read(1 << 16):
            try:
                up.feed(chunk)
            except msgpack.BufferFull:
                break
            try:
                for rec in up:
                    if not isinstance(rec, dict):
                        return header, rows
                    if "__header__" in rec:
                        header = dict(rec["__header__"])
                    else:
                        rows.append(rec)
            except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
                    ValueError):
                return header, rows
    return header, rows


def rows_to_arrays(rows: list[dict]) -> dict[str, np.ndarray]:
    """Stack log rows: bytes fields are float32 vectors, the rest scalars."""
    arrays = {}
    for k in rows[0]:
        col = [r.get(k) for r in rows]
        if isinstance(col[0], bytes):
            arrays[k] = np.stack([np.frombuffer(v, np.float32) for v in col])
        else:
            arrays[k] = np.asarray(col)
    if "index" in arrays:
        arrays["index"] = arrays["index"].astype(np.int64)
    return arrays


def save_rows(path: Path, header: dict, rows: list[dict]) -> None:
    """Write rows (as logged by :class:`StreamRecorder`) as a ``vsynth.param_stream``."""
    save_npz(path, {"kind": STREAM_KIND, "format_version": 1, "n": len(rows), **header},
             rows_to_arrays(rows))


def load_stream(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a recorded parameter stream: ``(header, arrays)``.

    ``path`` is one file, or a recording's base: then every file recorded for it,
    oldest first, concatenated (the header is the first file's, with ``files``).
    """
    path = Path(path)
    files = [path] if path.exists() else recordings(path)
    if not files:
        return load_npz(path, STREAM_KIND, (1,), required=("index", "timestamp", "params"))
    parts = [load_npz(p, STREAM_KIND, (1,), required=("index", "timestamp", "params"))
             for p in files]
    header = {**parts[0][0], "files": [p.name for p in files]}
    keys = set.intersection(*(set(a) for _, a in parts))
    return header, {k: np.concatenate([a[k] for _, a in parts]) for k in sorted(keys)}
