"""The configuration sections both daemons have; each daemon's settings extend them
(:mod:`firmware_host.capture.settings`, :mod:`firmware_host.receive.settings`)."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_host.daemon.checks import (
    check_key_file,
    check_link_url,
    check_model,
    check_output_file,
    check_recording,
)
from firmware_host.daemon.config import DEFAULT_KEY_FILE, setting
from firmware_host.link import LINKS
from vsynth.codec import LINK_BITRATE
from vsynth.logs import LEVELS

__all__ = ["LinkSettings", "ModelSettings", "RecordSettings", "PipelineSettings",
           "ServiceSettings"]


@dataclass
class LinkSettings:
    """``[link]``: the URL, reopening, giving up, authentication, the stream's rate."""

    url: str = setting("udp://@:5005", f"link URL ({LINKS.forms()})", check=check_link_url)
    reopen_interval: float = setting(1.0, "time between attempts to reopen a lost link",
                                     above=0, unit="s")
    missing_timeout: float = setting(120.0, "time a link may stay unopenable before the "
                                            "service fails, reporting it (0: retry for "
                                            "ever)", minval=0, unit="s")
    key_file: str = setting(DEFAULT_KEY_FILE, "file holding the HMAC key (hex; created with "
                                              "mode 0600 at first start if missing)",
                            check=check_key_file)
    allow_unauthenticated: bool = setting(False, "run without a key (key_file empty): "
                                                 "packets can be forged")
    allow_insecure_key_mode: bool = setting(False, "accept a key file its group or others "
                                                   "may read (only a warning)")
    bitrate: float = setting(LINK_BITRATE, "target payload rate (the model's stored stream "
                                     "coding is rescaled to it; both ends alike)",
                             minval=50, maxval=1e6, unit="bit/s")


@dataclass
class ModelSettings:
    """``[model]``: the face model both ends code with."""

    path: str = setting("", "face model .npz or speaker folder (empty: the bundled speaker)",
                        check=check_model)


@dataclass
class RecordSettings:
    """``[record]``: the parameter stream recorded, segments and retention."""

    params: str = setting("", "record the parameter stream to this .npz (empty: off)",
                          check=check_recording)
    segment_s: float = setting(600.0, "video a recorded file holds (0: one file a run)",
                               minval=0, unit="s")
    keep_days: float = setting(0.0, "delete recordings older than this (0: keep)", minval=0,
                               unit="days")
    keep_mb: float = setting(0.0, "delete the oldest recordings beyond this size per "
                                  "recording (0: no limit)", minval=0, unit="MB")
    keep_free_mb: float = setting(500.0, "delete the oldest recordings while the disk has "
                                         "less free space than this (0: no limit)",
                                  minval=0, unit="MB")


@dataclass
class PipelineSettings:
    """``[pipeline]``: the final counters."""

    stats_file: str = setting("", "write the final counters here as JSON on exit",
                              check=check_output_file)


@dataclass
class ServiceSettings:
    """``[service]``: logging."""

    log_level: str = setting("info", "the journal's detail", choices=tuple(LEVELS))
