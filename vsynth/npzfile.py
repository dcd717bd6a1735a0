"""Versioned ``.npz`` files with a JSON header, written atomically, loaded without pickle.

Every persistent vsynth artefact (model, track, codebook) is one ``.npz`` whose ``header``
entry is a UTF-8 JSON object holding at least ``kind`` and ``format_version``. Loading
checks both and refuses anything else with the error class the caller names.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from vsynth.errors import FormatError, missing_file

__all__ = ["save_npz", "load_npz", "atomic_write_bytes", "atomic_path", "is_temporary"]

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the zip format's epoch
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_path(path: str | os.PathLike, suffix: str = "") -> tuple[Path, Path]:
    """Return ``(tmp, final)``: write ``tmp`` then ``os.replace(tmp, final)``.

    The temporary file sits in the destination folder so the rename is atomic.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp" + suffix, dir=final.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
    return Path(tmp), final


#: The names :func:`atomic_path` gives: ``.NAME.XXXXXXXX.tmp[SUFFIX]``.
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp(\.[^.]+)?$")


def is_temporary(name: str) -> bool:
    """Whether a file name is one of :func:`atomic_path`'s temporaries (left behind only
    by a writer that died before its rename)."""
    return bool(_TEMPORARY.match(name))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file, fsync, rename)."""
    tmp, final = atomic_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_npz(path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray],
             compress: bool = True) -> None:
    """Save ``arrays`` and a JSON ``header`` to ``path`` atomically.

    Parameters
    ----------
    path : path-like
        Destination; the file appears complete or not at all.
    header : dict
        JSON-serialisable; must contain ``kind`` and ``format_version``.
    arrays : dict of str to ndarray
        Plain numeric arrays (object arrays are refused).
    compress : bool
        Use zip deflate.
    """
    if "kind" not in header or "format_version" not in header:
        raise ValueError("header needs 'kind' and 'format_version'")
    if "header" in arrays:
        raise ValueError("'header' is reserved")
    for k, a in arrays.items():
        if np.asarray(a).dtype == object:
            raise ValueError(f"array {k!r} has dtype object; only numeric arrays are stored")
    tmp, final = atomic_path(path, ".npz")
    payload = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
    payload.update({k: np.asarray(v) for k, v in arrays.items()})
    try:
        with open(tmp, "wb") as f:
            _write_zip(f, payload, compress)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_zip(f, arrays: dict[str, np.ndarray], compress: bool) -> None:
    """What ``np.savez`` writes, with fixed entry dates: the same arrays give the same bytes
    (``np.savez`` stamps each entry with the current time)."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(f, "w", method, allowZip64=True) as z:
        for k, a in arrays.items():
            info = zipfile.ZipInfo(f"{k}.npy", date_time=_ZIP_DATE)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            with z.open(info, "w", force_zip64=True) as out:
                np.lib.format.write_array(out, np.asanyarray(a), allow_pickle=False)


def load_npz(path: str | os.PathLike, kind: str, versions: tuple[int, ...],
             error: type[FormatError] = FormatError,
             required: tuple[str, ...] = ()) -> tuple[dict, dict[str, np.ndarray]]:
    """Load a file written by :func:`save_npz`, checking kind, version and keys.

    Parameters
    ----------
    path : path-like
    kind : str
        Expected ``header["kind"]``.
    versions : tuple of int
        Accepted ``format_version`` values.
    error : FormatError subclass
        Raised, naming the file, for any problem.
    required : tuple of str
        Array names that must be present.

    Returns
    -------
    header : dict
    arrays : dict of str to ndarray
        Every array, fully read into memory.
    """
    path = Path(path)
    if not path.is_file():
        raise missing_file(path, error)
    what = kind.replace(".", " ").replace("_", " ")
    with open(path, "rb") as f:  # not a zip at all: np.load would try to unpickle it
        if f.read(4) not in (b"PK\x03\x04", b"PK\x05\x06"):
            raise error(f"{path}: not a {what} file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "header" not in z.files:
                raise error(f"{path}: not a {what} file (no vsynth header)")
            arrays = {k: z[k] for k in z.files}
    except FormatError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as e:
        # np.load raises ValueError for pickled object arrays when allow_pickle=False,
        # BadZipFile / OSError for truncated or corrupted archives, zlib errors as OSError.
        raise error(f"{path}: unreadable or corrupt ({type(e).__name__}: {e})") from e
    except Exception as e:  # zlib.error and friends from deep inside zipfile
        raise error(f"{path}: unreadable or corrupt ({type(e).__name__}: {e})") from e
    raw = arrays.pop("header")
    try:
        header = json.loads(raw.astype(np.uint8).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise error(f"{path}: header is not valid JSON ({e})") from e
    if not isinstance(header, dict):
        raise error(f"{path}: header is not a JSON object")
    if header.get("kind") != kind:
        raise error(f"{path}: is a {header.get('kind')!r} file, expected {kind!r}")
    if header.get("format_version") not in versions:
        raise error(f"{path}: format_version {header.get('format_version')!r} is not "
                    f"supported (this vsynth reads {list(versions)})")
    missing = [k for k in required if k not in arrays]
    if missing:
        raise error(f"{path}: missing arrays {missing}")
    return header, arrays
