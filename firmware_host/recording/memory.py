"""Handing freed heap pages back to the system after each finished recording file.

glibc keeps freed pages otherwise, and a process running for months would see its RSS
creep up with every burst of allocations (an encoder's buffers, a chunk of rows).
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["release_memory"]

_LIBC = None


def release_memory() -> bool:
    """``malloc_trim(0)``: return free heap memory to the system (glibc only; a no-op
    elsewhere). Returns whether anything was released."""
    global _LIBC
    if _LIBC is None:
        try:
            _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _LIBC.malloc_trim.argtypes = [ctypes.c_size_t]
        except (OSError, AttributeError):
            _LIBC = False
    if not _LIBC:
        return False
    return bool(_LIBC.malloc_trim(0))
