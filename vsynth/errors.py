"""The exception hierarchy and the exit codes the ``vsynth`` command gives for it.

Broken input raises a :class:`VsynthError` subclass whose message says what is wrong and
where (file, key, line, offset). Expected failures (a fit that lost the face) are values,
not exceptions. Each error carries the exit code the CLI returns for it (``exit_code``):

====  =====================================================================
0     success
1     finished, but some items failed (each is listed on stderr)
2     usage: a bad option or option value (the usage line is printed)
65    bad input data (:class:`VsynthError` and its subclasses)
66    a missing (or unreadable) input file
70    internal error: a bug (one line; ``--debug`` shows the traceback)
73    an output file cannot be created (:class:`OutputError`)
74    an input/output error while reading or writing (disk full, ...)
78    bad configuration (:class:`ConfigError`: a missing extra, a bad setting)
130   interrupted (Ctrl-C)
====  =====================================================================
"""

from __future__ import annotations

__all__ = [
    "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE", "EXIT_DATA", "EXIT_NOINPUT", "EXIT_INTERNAL",
    "EXIT_CANTCREAT", "EXIT_IOERR", "EXIT_CONFIG", "EXIT_INTERRUPTED",
    "VsynthError",
    "UsageError",
    "ConfigError",
    "OutputError",
    "FormatError",
    "ModelError",
    "LandmarkError",
    "SpeechError",
    "CodebookError",
    "CodecError",
    "VideoError",
    "missing_file",
]

EXIT_OK, EXIT_PARTIAL, EXIT_USAGE = 0, 1, 2
EXIT_DATA, EXIT_NOINPUT, EXIT_INTERNAL, EXIT_CANTCREAT, EXIT_IOERR, EXIT_CONFIG = (
    65, 66, 70, 73, 74, 78)
EXIT_INTERRUPTED = 130


class VsynthError(Exception):
    """Base class of every error vsynth raises on bad input (exit 65)."""

    exit_code = EXIT_DATA


class UsageError(VsynthError):
    """Options that parse but cannot be met together, e.g. audio asked for a GIF (exit 2)."""

    exit_code = EXIT_USAGE


class ConfigError(VsynthError):
    """The installation or a setting is unusable, e.g. an optional extra is missing (78)."""

    exit_code = EXIT_CONFIG


class OutputError(VsynthError):
    """An output file or its folder cannot be created (exit 73)."""

    exit_code = EXIT_CANTCREAT


class FormatError(VsynthError):
    """A file is truncated, corrupt, of the wrong kind or of an unknown version."""


class ModelError(FormatError):
    """A face model file cannot be used."""


class LandmarkError(FormatError):
    """A landmark file is malformed."""


class SpeechError(VsynthError):
    """Text, a lexicon entry, an alignment file or an audio file cannot be used."""


class CodebookError(FormatError):
    """A codebook file cannot be used, or does not belong to the model given."""


class CodecError(VsynthError):
    """A packet or coded frame is malformed."""


class VideoError(VsynthError):
    """A video file cannot be read or written."""


def missing_file(path, error: type[VsynthError] = VsynthError, what: str = "no such file"
                 ) -> VsynthError:
    """``error("PATH: no such file")`` marked as a missing input, so the CLI exits 66.

    The error keeps its class (callers catching, say, :class:`ModelError` still catch it).
    """
    e = error(f"{path}: {what}")
    e.exit_code = EXIT_NOINPUT
    return e
