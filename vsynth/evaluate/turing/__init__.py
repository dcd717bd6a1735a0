"""The Turing test of section 6.1: which driving mode looks most natural?

Real (model-encoded tracker output) and synthetic clips of the same sentences, masked above
the eyes, are shown silently in a seeded random order; viewers say which are real; the
report gives, per mode, % correct with a 95% interval and χ² against chance (Table 1).

- :func:`write_study` (pure: frames in, study folder out), :func:`load_study`
- :func:`clips_from_folder` (existing MP4s), :func:`make_clips` (the synthesiser, later)
- :class:`AnswerStore` (SQLite, WAL), :func:`make_server` / :func:`serve` (the web app)
- :func:`summarise`, :func:`write_report`, :func:`simulate_viewers`
"""

from .clips import clips_from_folder, folder_fps, make_clips
from .report import write_report
from .server import make_server, serve
from .simulate import expected_accuracy, simulate_viewers
from .stats import chi2_vs_chance, fleiss_kappa, summarise, wilson_interval
from .store import AnswerStore, StoreError
from .study import SentenceClips, Study, load_study, mask_above, write_study

__all__ = [
    "SentenceClips",
    "Study",
    "mask_above",
    "write_study",
    "load_study",
    "clips_from_folder",
    "folder_fps",
    "make_clips",
    "AnswerStore",
    "StoreError",
    "make_server",
    "serve",
    "summarise",
    "wilson_interval",
    "chi2_vs_chance",
    "fleiss_kappa",
    "write_report",
    "simulate_viewers",
    "expected_accuracy",
]
