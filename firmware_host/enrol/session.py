"""An enrolment session: each prompt shown, recorded with sound, kept or retaken.

:func:`run_session` goes through the prompts in order, skipping those with a complete
take in the session folder (an interrupted session resumes at the first prompt not
recorded). For each it shows the words, records a take of ``seconds`` from the camera and
the microphone (opened for the take and closed after it, so the box's capture service
can have them between sessions), and asks: Enter keeps it, ``r`` records it again, ``q``
stops (the take is discarded; the session resumes there next time). Without keys
(``keys=None``: ``--auto``) every take is kept.

The camera and microphone URLs may hold ``{index}`` (the prompt's place in the list,
from 0) and ``{take}`` (a number new for every take): a mock camera and microphone then
play the corpus clip of that prompt from its start, as a reader would say it, e.g.
``mock://?clips=DIR&first={index}&n=1&session={take}``.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from firmware_host.audio import open_microphone
from firmware_host.camera import open_camera
from firmware_host.enrol.take import record_take, take_done, write_take
from vsynth.progress import progress

__all__ = ["SessionResult", "run_session", "line_keys", "terminal_keys"]

log = logging.getLogger("vsynth.enrol")


@dataclass
class SessionResult:
    """What a session did: takes ``recorded`` and ``resumed`` (found complete), the
    ``retakes``, whether it was ``stopped`` early, and each take's measurements."""

    recorded: list[str] = field(default_factory=list)
    resumed: list[str] = field(default_factory=list)
    retakes: int = 0
    stopped: bool = False
    takes: dict = field(default_factory=dict)


def line_keys(stream) -> Callable[[str], str]:
    """Keys read as lines from ``stream`` (a pipe, a test): the first character of each
    line, lower-cased ('' for an empty line; 'q' at the end of the stream)."""
    def ask(question: str) -> str:
        print(question, file=sys.stderr, flush=True)
        line = stream.readline()
        return "q" if not line else line.strip()[:1].lower()
    return ask


def terminal_keys() -> Callable[[str], str]:
    """One key press on the terminal, without Enter (Enter itself is '')."""
    import termios  # here: only an interactive terminal session needs it
    import tty  # here: only an interactive terminal session needs it

    def ask(question: str) -> str:
        print(question, file=sys.stderr, flush=True)
        fd = sys.stdin.fileno()
        old = termios.tcgetattr(fd)
        try:
            tty.setcbreak(fd)
            ch = sys.stdin.read(1)
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        return "" if ch in ("\n", "\r") else ch.lower()
    return ask


def _record(camera_url: str, mic_url: str, seconds: float, label: str):
    cam = open_camera(camera_url)
    try:
        mic = open_microphone(mic_url)
        try:
            bar = progress(total=int(round(seconds * cam.fps)), desc=label, unit="frame",
                           leave=False)
            take = record_take(cam, mic, seconds, on_frame=lambda k, n: bar.update())
            bar.close()
            return take
        finally:
            mic.close()
    finally:
        cam.close()


def run_session(prompts: Sequence[tuple[str, str]], camera_url: str, mic_url: str,
                folder: str | Path, seconds: float, keys: Callable[[str], str] | None = None,
                show: Callable[[str], None] | None = None, limit: int | None = None
                ) -> SessionResult:
    """Record the prompts not recorded yet (see the module docstring).

    Parameters
    ----------
    prompts : sequence of (name, words)
    camera_url, mic_url : str
        May hold ``{index}`` and ``{take}``.
    folder : path
        The session folder (takes as :func:`~firmware_host.enrol.take.write_take` names
        them).
    seconds : float
        Length of each take.
    keys : callable, optional
        ``keys(question) -> key``; None keeps every take.
    show : callable, optional
        Shows a prompt (default: printed to stderr).
    limit : int, optional
        Record at most this many takes in this run.

    Returns
    -------
    SessionResult
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    show = show or (lambda text: print(text, file=sys.stderr, flush=True))
    res = SessionResult()
    counter = int(time.time() * 1000) % 10**9
    for i, (name, words) in enumerate(prompts):
        if take_done(folder, name):
            res.resumed.append(name)
            continue
        if limit is not None and len(res.recorded) >= limit:
            break
        show(f"[{i + 1}/{len(prompts)}] {name}: say  \u00ab {words} \u00bb")
        while True:
            counter += 1
            take = _record(camera_url.format(index=i, take=counter),
                           mic_url.format(index=i, take=counter), seconds, name)
            key = "" if keys is None else keys("Enter: keep   r: retake   q: stop")
            if key == "r":
                res.retakes += 1
                continue
            if key == "q":
                res.stopped = True
                return res
            write_take(take, folder, name, words)
            res.recorded.append(name)
            res.takes[name] = take.info
            log.info("%s: %d frames (%d repeated for drops), sound lead %.1f ms "
                     "(compensated), drift %.1f ms", name, take.info["frames"],
                     take.info["dropped"], take.info["audio_lead_ms"],
                     take.info["audio_drift_ms"])
            break
    return res
