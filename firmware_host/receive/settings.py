"""``vsynth-receive``'s settings: the schema of ``/etc/vsynth/receive.toml``."""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_host.daemon.checks import check_recording
from firmware_host.daemon.config import redefault, setting
from firmware_host.daemon.settings import (
    LinkSettings,
    ModelSettings,
    PipelineSettings,
    RecordSettings,
    ServiceSettings,
)
from firmware_host.receive.outputs import OUTPUTS, check_output_url
from firmware_host.receive.sessions import check_sessions_file

#: Largest output side (pixels): 4K is the most a v4l2loopback reader or a page shows.
MAX_SIDE = 4096

__all__ = ["MAX_SIDE", "ReceiveSettings", "ReceiveLinkSettings", "OutputSettings",
           "PlayoutSettings", "ReceiveRecordSettings"]


@dataclass
class ReceiveLinkSettings(LinkSettings):
    """``[link]`` of the receiver: where it listens; sessions on record for one-way links."""

    sessions_file: str = setting("", "one-way links (no back channel for challenges): "
                                     "record of accepted sender sessions (empty: off)",
                                 check=check_sessions_file)


@dataclass
class OutputSettings:
    """``[output]``: where the rendered face goes, its size and rate, when to stop."""

    url: str = setting("null:", f"output URL ({OUTPUTS.forms()})", check=check_output_url)
    width: int = setting(720, "output width", minval=16, maxval=MAX_SIDE, even=True,
                         unit="px")
    height: int = setting(576, "output height", minval=16, maxval=MAX_SIDE, even=True,
                          unit="px")
    fps: float = setting(25.0, "display rate", above=0, maxval=120, unit="fps")
    max_frames: int = setting(0, "stop after this many rendered frames (0: until stopped)",
                              minval=0)
    idle_exit: float = setting(0.0, "stop after the link was lost this long (0: never)",
                               minval=0, unit="s")
    overlay: bool = setting(False, "draw the link state on frames that are not decoded "
                                   "ones (the live page shows it beside the picture anyway)")


@dataclass
class PlayoutSettings:
    """``[playout]``: the jitter buffer and its concealment
    (:class:`vsynth.codec.PlayoutBuffer`)."""

    depth: int = setting(0, "frames buffered (0: the bundle the sender announces plus a "
                            "margin for the measured jitter; a fixed depth below bundle + 1 "
                            "is a configuration error when the sender connects)", minval=0,
                         maxval=250)
    hold: int = setting(5, "frames a lost frame is held", minval=0)
    decay: int = setting(20, "frames over which a held face decays to the rest face",
                         minval=0)
    lost_after: int = setting(25, "frames without data before the link is shown as lost",
                              minval=0)
    slack: int = setting(2, "frames tolerated above depth before the oldest are dropped "
                            "(bounds the latency a bursty link adds)", minval=0)
    max_interp: int = setting(0, "longest run of lost frames bridged by interpolation (0: "
                                 "two bundles)", minval=0, maxval=250)


@dataclass
class ReceiveRecordSettings(RecordSettings):
    """``[record]`` of the receiver."""

    params: str = redefault(RecordSettings, "params", "",
                            "record the received parameter stream to this .npz (empty: off)")
    display: str = setting("", "record what the display showed to this .npz, a row a tick: "
                               "frame index, playout state, parameters drawn (empty: off)",
                           check=check_recording)


@dataclass
class ReceiveSettings:
    """Everything ``vsynth-receive`` is configured with, one field a TOML section."""

    link: ReceiveLinkSettings = field(default_factory=ReceiveLinkSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    playout: PlayoutSettings = field(default_factory=PlayoutSettings)
    record: ReceiveRecordSettings = field(default_factory=ReceiveRecordSettings)
    pipeline: PipelineSettings = field(default_factory=PipelineSettings)
    service: ServiceSettings = field(default_factory=ServiceSettings)
