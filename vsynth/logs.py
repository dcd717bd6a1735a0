"""One log format for every ``vsynth`` command and both daemons.

Lines read ``NAME: LEVEL: message`` (``vsynth.say: warning: dropped words: ...``), the
shape of argparse's own ``vsynth say: error: ...``. A daemon (``timestamps=True``) starts
each line with the local time, except under systemd's journal, which stamps lines itself:
there each line starts with a syslog priority prefix (``<4>``) that journald turns into
the entry's priority and strips, so ``journalctl -p warning`` works.
"""

from __future__ import annotations

import logging
import os
import sys

__all__ = ["setup_logging", "under_journal", "LEVELS"]

#: Names accepted for a level (``service.log_level`` in the daemons' TOML).
LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
          "error": logging.ERROR}
_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
             logging.CRITICAL: 2}


class _Formatter(logging.Formatter):
    def __init__(self, timestamps: bool, journal: bool):
        super().__init__(("%(asctime)s " if timestamps and not journal else "")
                         + "%(name)s: %(level)s: %(message)s", datefmt="%Y-%m-%d %H:%M:%S")
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        record.level = record.levelname.lower()
        text = super().format(record)
        if self.journal:  # every line of a multi-line message (a traceback) gets the prefix
            prefix = f"<{_PRIORITY.get(record.levelno, 6)}>"
            text = "\n".join(prefix + line for line in text.split("\n"))
        return text


def under_journal(stream=None) -> bool:
    """True if ``stream`` (default stderr) is the systemd journal (``$JOURNAL_STREAM``)."""
    want = os.environ.get("JOURNAL_STREAM", "")
    if not want:
        return False
    try:
        st = os.fstat((stream or sys.stderr).fileno())
    except (OSError, ValueError, AttributeError):  # no real file descriptor (pytest capture)
        return False
    return want == f"{st.st_dev}:{st.st_ino}"


def setup_logging(level: int | str = logging.WARNING, timestamps: bool = False,
                  stream=None) -> None:
    """Send every log record to ``stream`` (default stderr) in the one vsynth format.

    Parameters
    ----------
    level : int or str
        A :mod:`logging` level or one of :data:`LEVELS`' names.
    timestamps : bool
        Start lines with the time (daemons); never under the journal.
    stream : file, optional

    Raises
    ------
    ValueError
        For an unknown level name.
    """
    if isinstance(level, str):
        if level.lower() not in LEVELS:
            raise ValueError(f"unknown log level {level!r} (choose from {', '.join(LEVELS)})")
        level = LEVELS[level.lower()]
    stream = stream or sys.stderr
    handler = logging.StreamHandler(stream)
    handler.setFormatter(_Formatter(timestamps, under_journal(stream)))
    handler.vsynth = True
    root = logging.getLogger()
    for h in list(root.handlers):  # replace ours and basicConfig's; keep others (pytest's)
        if getattr(h, "vsynth", False) or type(h) is logging.StreamHandler:
            root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)
