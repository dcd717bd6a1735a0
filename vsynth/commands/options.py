"""Argument types and checks shared by every ``vsynth`` command.

Numbers are checked when the command line is parsed (exit 2 with the usage line)::

    p.add_argument("--rate", type=positive_float, default=1.0)
    p.add_argument("--n", type=int_range(1, 50), default=10)
    p.add_argument("--size", type=frame_dim, nargs=2, metavar=("H", "W"))

Paths are marked by their type and checked by the CLI after parsing, before the command
runs: an input that does not exist exits 66; an output whose folder does not exist is a
usage error unless ``--mkdir`` is given (the CLI adds ``--mkdir`` to every command with an
output), and an output file's extension must be one the command can write::

    p.add_argument("-m", "--model", type=input_file)
    p.add_argument("corpus", type=input_dir)
    p.add_argument("-o", "--out", type=output_file(*VIDEO), required=True)
    p.add_argument("-o", "--output", type=output_dir)

All of them return the string given (commands wrap it in ``Path`` as before). A command
that finishes with some items failed returns :func:`partial_failure`'s code.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

from vsynth.errors import EXIT_OK, EXIT_PARTIAL, OutputError, UsageError, missing_file

__all__ = ["positive_float", "positive_int", "nonnegative_float", "nonnegative_int",
           "int_range", "float_range", "fraction", "frame_dim", "port", "input_file",
           "input_dir", "input_path", "output_file", "output_dir", "output_path", "VIDEO", "IMAGE",
           "check_paths", "has_outputs", "partial_failure", "given"]

log = logging.getLogger("vsynth")

#: Video containers ``vsynth.video.VideoWriter`` writes (tests check the two agree).
VIDEO = (".mp4", ".mkv", ".webm", ".gif")
IMAGE = (".png",)
#: Smallest and largest frame side a command renders (a face needs some pixels).
MIN_SIDE, MAX_SIDE = 64, 4096


# ---- numbers -------------------------------------------------------------------------
def _number(text: str, kind: type):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None


def float_range(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """A type accepting floats in [lo, hi] (``lo_open``: excluding ``lo``)."""
    def check(text: str) -> float:
        x = _number(text, float)
        if x != x or x in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, "
                                             f"got {text}")
        if hi is not None and x > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {text}")
        return x
    check.__name__ = "number"
    return check


def int_range(lo: int | None = None, hi: int | None = None):
    """A type accepting integers in [lo, hi]."""
    def check(text: str) -> int:
        x = _number(text, int)
        if lo is not None and x < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}, got {text}")
        if hi is not None and x > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi}, got {text}")
        return x
    check.__name__ = "integer"
    return check


positive_float = float_range(0, lo_open=True)
nonnegative_float = float_range(0)
fraction = float_range(0, 1)
positive_int = int_range(1)
nonnegative_int = int_range(0)
port = int_range(0, 65535)


def frame_dim(text: str) -> int:
    """A frame height or width: an even integer from 64 to 4096 (H.264 needs even)."""
    x = int_range(MIN_SIDE, MAX_SIDE)(text)
    if x % 2:
        raise argparse.ArgumentTypeError(f"must be even (video frames), got {text}")
    return x


# ---- paths ---------------------------------------------------------------------------
def _path_type(kind: str, want: str | None, doc: str, check=None):
    """An argparse type returning the text given, marked for :func:`check_paths`:
    ``kind`` "input" or "output", ``want`` "file", "dir" or None (either)."""
    def path(text: str) -> str:
        return check(text) if check else text
    path.path_kind, path.want, path.__doc__ = kind, want, doc
    path.__name__ = f"{kind} {want or 'path'}"
    return path


input_file = _path_type("input", "file", "An existing file (exit 66 if missing).")
input_dir = _path_type("input", "dir", "An existing folder (exit 66 if missing).")
input_path = _path_type("input", None, "An existing file or folder (exit 66 if missing).")
output_dir = _path_type("output", "dir", "An output folder the command creates; its parent "
                                         "must exist (or --mkdir).")
output_path = _path_type("output", None, "An output file or folder (the command decides); "
                                         "its parent must exist (or --mkdir).")


def output_file(*suffixes: str):
    """A type for an output file whose extension is one of ``suffixes`` (case-insensitive).

    The extension picks the format, so an unknown one is refused at parse time.
    """
    allowed = tuple(s.lower() for s in suffixes)

    def check(text: str) -> str:
        suffix = Path(text).suffix.lower()
        if suffix not in allowed:
            got = f"{suffix!r} is not a format this command writes" if suffix else \
                "no file extension to choose the format from"
            raise argparse.ArgumentTypeError(f"{text}: {got} (use {', '.join(allowed)})")
        return text
    return _path_type("output", "file", f"An output file ({', '.join(allowed)}).", check)


def _path_actions(parser: argparse.ArgumentParser):
    for a in parser._actions:
        if getattr(a.type, "path_kind", None):
            yield a


def has_outputs(parser: argparse.ArgumentParser) -> bool:
    """True if ``parser`` has an option typed :func:`output_file` or :func:`output_dir`."""
    return any(a.type.path_kind == "output" for a in _path_actions(parser))


def check_paths(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Check the path-typed options of the command that ran (see the module docstring).

    Raises
    ------
    VsynthError
        exit 66 for a missing input, 2 (:class:`UsageError`) for an output in a missing
        folder (without ``--mkdir``) or on top of a folder, 73 (:class:`OutputError`) for
        a folder that cannot be created or written.
    """
    for a in _path_actions(parser):
        value = getattr(args, a.dest, None)
        if value is None:
            continue
        name = a.option_strings[-1] if a.option_strings else a.metavar or a.dest
        for text in value if isinstance(value, list) else [value]:
            if a.type.path_kind == "input":
                _check_input(name, Path(text), a.type.want)
            else:
                _check_output(name, Path(text), a.type.want, getattr(args, "mkdir", False))


def _check_input(name: str, p: Path, want: str | None) -> None:
    if not p.exists():
        raise missing_file(p, what=f"no such {'folder' if want == 'dir' else 'file'} ({name})")
    if want == "file" and p.is_dir():
        raise missing_file(p, what=f"is a folder, expected a file ({name})")
    if want == "dir" and not p.is_dir():
        raise missing_file(p, what=f"is not a folder ({name})")
    if not os.access(p, os.R_OK):
        raise missing_file(p, what=f"cannot be read: permission denied ({name})")


def _check_output(name: str, p: Path, want: str, mkdir: bool) -> None:
    if want == "file" and p.is_dir():
        raise UsageError(f"{name} {p}: is a folder; give a file name")
    if want == "dir" and p.exists() and not p.is_dir():
        raise UsageError(f"{name} {p}: is a file; give a folder")
    parent = p.parent
    if not parent.exists():
        if not mkdir:
            raise UsageError(f"{name} {p}: folder {parent} does not exist (create it, or "
                             "add --mkdir)")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"{name} {p}: cannot create folder {parent}: "
                              f"{e.strerror}") from None
        log.info("created folder %s", parent)
    elif not parent.is_dir():
        raise UsageError(f"{name} {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{name} {p}: cannot write in {parent}: permission denied")


def given(**values) -> dict:
    """The options the user gave (``None``: not given, so the callee's default applies)."""
    return {k: v for k, v in values.items() if v is not None}


# ---- results -------------------------------------------------------------------------
def partial_failure(failures: dict[str, str], logger: logging.Logger | None = None,
                    what: str = "items", total: int | None = None) -> int:
    """Log each failure (``name: reason``) and return 1 if there were any, else 0."""
    logger = logger or log
    for name, why in failures.items():
        logger.error("%s: %s", name, why)
    if failures:
        of = f" of {total}" if total is not None else ""
        logger.error("%d%s %s failed", len(failures), of, what)
    return EXIT_PARTIAL if failures else EXIT_OK
