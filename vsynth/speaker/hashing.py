"""Content hashes: of files, of ``.npz`` contents, and the keys that decide what to redo."""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

__all__ = ["file_sha256", "npz_content_id", "job_key"]


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def npz_content_id(path: str | os.PathLike) -> str:
    """A 16-hex-digit hash of every array in an ``.npz`` (names, dtypes, shapes, values).

    Unlike the file's bytes it does not depend on how the archive was compressed.
    """
    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as z:
        for k in sorted(z.files):
            a = np.ascontiguousarray(z[k])
            h.update(json.dumps([k, a.dtype.str, a.shape]).encode())
            h.update(a.tobytes())
    return h.hexdigest()[:16]


def job_key(*parts) -> str:
    """A 16-hex-digit hash of JSON-able ``parts``: a job's inputs, settings and version."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()
                          ).hexdigest()[:16]

