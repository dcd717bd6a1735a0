"""The exception hierarchy.

Broken input raises a :class:`VsynthError` subclass whose message says what is wrong and
where (file, key, line, offset). Expected failures (a fit that lost the face) are values,
not exceptions.
"""

__all__ = [
    "VsynthError",
    "FormatError",
    "ModelError",
    "LandmarkError",
    "SpeechError",
    "CodebookError",
    "CodecError",
    "VideoError",
]


class VsynthError(Exception):
    """Base class of every error vsynth raises on bad input."""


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
