"""Reading a recorded corpus laid out like GRID: ``video/NAME.mpg`` and ``align/NAME.align``."""

from vsynth.corpus.layout import Clip, list_clips

__all__ = ["Clip", "list_clips"]
