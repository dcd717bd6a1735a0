"""``vsynth-capture``'s settings: the schema of ``/etc/vsynth/capture.toml``."""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_host.camera import CAMERAS
from firmware_host.camera.controls import CONTROLS
from firmware_host.daemon.checks import check_camera_url, check_input_file, check_recording
from firmware_host.daemon.config import redefault, setting
from firmware_host.daemon.settings import (
    LinkSettings,
    ModelSettings,
    PipelineSettings,
    RecordSettings,
    ServiceSettings,
)
from vsynth.codec import MAX_WIRE_BUNDLE
from vsynth.fit import FITTERS

__all__ = ["CaptureSettings", "CameraSettings", "TrackerSettings", "CaptureLinkSettings",
           "CapturePipelineSettings", "CaptureRecordSettings", "CaptureServiceSettings"]


@dataclass
class CameraSettings:
    """``[camera]``."""

    url: str = setting("v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG",
                       f"camera URL ({CAMERAS.forms()})", check=check_camera_url)
    read_timeout: float = setting(1.0, "wait for one frame", above=0, unit="s")
    reopen_interval: float = setting(1.0, "time between attempts to open a missing camera",
                                     above=0, unit="s")
    stall_reset: float = setting(3.0, "time without frames before the camera is closed, "
                                      "USB-reset and reopened", above=0, unit="s")
    controls: dict = setting({}, "V4L2 controls to lock, name = integer value",
                             choices=tuple(CONTROLS))
    usb_vendor: int = setting(-1, "USB idVendor of the camera (-1: do not use pyusb)",
                              minval=-1, maxval=0xFFFF)
    usb_product: int = setting(-1, "USB idProduct (-1: any)", minval=-1, maxval=0xFFFF)
    usb_serial: str = setting("", "USB serial number string (empty: any)")


@dataclass
class TrackerSettings:
    """``[tracker]``."""

    algorithm: str = setting("project-out-ic", "AAM search", choices=tuple(FITTERS))
    detector: str = setting("", "YuNet .onnx for (re)initialisation (empty: Haar cascade)",
                            check=check_input_file)
    decode_octave: int = setting(-1, "decode camera frames at 1/2**N of their size (-1: "
                                     "chosen from the face's size)", minval=-1, maxval=3)


@dataclass
class CaptureLinkSettings(LinkSettings):
    """``[link]`` of the capture box: where packets go and how they are bundled."""

    url: str = redefault(LinkSettings, "url", "serial:///dev/ttyUSB0?baud=19200")
    bundle: int = setting(6, "frames per packet (6 at 25 fps adds 200 ms)", minval=1,
                          maxval=MAX_WIRE_BUNDLE)
    hello_interval: float = setting(2.0, "time without a packet sent before a keepalive "
                                         "HELLO (none while frames flow)", above=0, unit="s")
    keyframe_refresh: float = setting(30.0, "time between keyframes nothing asked for (a "
                                            "cut, a jump or the receiver's request sends "
                                            "one at once; a one-way link: 2)", above=0,
                                      unit="s")
    timestamps: bool = setting(False, "a 16-bit timestamp in every FRAMES packet (2 bytes; "
                                      "latency measurement when both ends share a clock)")
    still_rate: float = setting(8000.0, "rate of the fresh still of the session sent once "
                                        "beside the frames (0: none; on a narrow link, the "
                                        "capacity the frames leave free)", minval=0,
                                maxval=1e6, unit="bit/s")


@dataclass
class CapturePipelineSettings(PipelineSettings):
    """``[pipeline]`` of the capture box."""

    queue: int = setting(2, "frames waiting for the tracker (the oldest is dropped)",
                         minval=1)
    max_frames: int = setting(0, "stop after this many camera frames (0: run until "
                                 "stopped)", minval=0)
    status_interval: float = setting(1.0, "time between STATUS packets during an outage",
                                     above=0, unit="s")


@dataclass
class CaptureRecordSettings(RecordSettings):
    """``[record]`` of the capture box: also the raw camera frames."""

    frames: str = setting("", "record raw camera frames to this .mp4 (empty: off)",
                          check=check_recording)
    frames_every: int = setting(1, "record every N-th frame", minval=1)


@dataclass
class CaptureServiceSettings(ServiceSettings):
    """``[service]`` of the capture box."""

    watchdog_while_camera_missing: bool = setting(True, "keep pinging the watchdog while "
                                                        "the camera is known to be missing")


@dataclass
class CaptureSettings:
    """Everything ``vsynth-capture`` is configured with, one field a TOML section."""

    camera: CameraSettings = field(default_factory=CameraSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    link: CaptureLinkSettings = field(default_factory=CaptureLinkSettings)
    pipeline: CapturePipelineSettings = field(default_factory=CapturePipelineSettings)
    record: CaptureRecordSettings = field(default_factory=CaptureRecordSettings)
    service: CaptureServiceSettings = field(default_factory=CaptureServiceSettings)
