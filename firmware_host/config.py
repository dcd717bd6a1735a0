"""TOML configuration of the two services, with the schema declared as data.

Every key has a type and a default; an unknown section or key is refused with its name
and the file, as is a value of the wrong type (``ConfigError``; the services exit with
``EX_CONFIG`` = 78 so systemd does not restart them in a loop:
``RestartPreventExitStatus=78``).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

__all__ = ["ConfigError", "EX_CONFIG", "DEFAULT_KEY_FILE", "CAPTURE_SCHEMA", "RECEIVE_SCHEMA",
           "load_config", "parse_config", "defaults"]

EX_CONFIG = 78
#: Where the daemons keep (and at first start create) the link key: their StateDirectory.
DEFAULT_KEY_FILE = "/var/lib/vsynth/link.key"

_ANY_INT = {str: (str,), float: (int, float), int: (int,), bool: (bool,), dict: (dict,)}

#: ``[record]`` keys both daemons have: segments and retention.
_RECORD_COMMON: dict[str, tuple] = {
    "segment_s": (float, 600.0, "seconds of video a recorded file (0: one file a run)"),
    "keep_days": (float, 0.0, "delete recordings older than this many days (0: keep)"),
    "keep_mb": (float, 0.0, "delete the oldest recordings beyond this many MB per "
                            "recording (0: no limit)"),
    "keep_free_mb": (float, 500.0, "delete the oldest recordings while the disk has less "
                                   "than this many MB free (0: no limit)"),
}

#: ``[link]`` keys both daemons have: reopening, giving up, authentication.
_LINK_COMMON: dict[str, tuple] = {
    "reopen_interval": (float, 1.0, "seconds between attempts to reopen a lost link"),
    "missing_timeout": (float, 120.0, "seconds a link may stay unopenable before the "
                                      "service fails, reporting it (0: retry for ever)"),
    "key_file": (str, DEFAULT_KEY_FILE, "file holding the HMAC key (hex; created with "
                                        "mode 0600 at first start if missing)"),
    "allow_unauthenticated": (bool, False, "run without a key (key_file empty): "
                                           "packets can be forged"),
}

#: ``vsynth-capture``: section -> key -> (type, default, help).
CAPTURE_SCHEMA: dict[str, dict[str, tuple]] = {
    "camera": {
        "url": (str, "v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG",
                "camera URL (v4l2://, file://, mock://)"),
        "read_timeout": (float, 1.0, "seconds to wait for one frame"),
        "reopen_interval": (float, 1.0, "seconds between attempts to open a missing camera"),
        "stall_reset": (float, 3.0, "seconds without frames before the camera is closed, "
                                    "USB-reset and reopened"),
        "controls": (dict, {}, "V4L2 controls to lock, name = integer value"),
        "usb_vendor": (int, -1, "USB idVendor of the camera (-1: do not use pyusb)"),
        "usb_product": (int, -1, "USB idProduct (-1: any)"),
        "usb_serial": (str, "", "USB serial number string (empty: any)"),
    },
    "tracker": {
        "model": (str, "", "face model .npz or speaker folder (empty: the bundled speaker)"),
        "algorithm": (str, "project-out-ic", "AAM search: project-out-ic or cootes-gd"),
        "detector": (str, "", "YuNet .onnx for (re)initialisation (empty: Haar cascade)"),
        "decode_octave": (int, -1, "decode camera frames at 1/2**N of their size, 0-3 (-1: "
                                   "chosen from the face's size)"),
    },
    "link": {
        "url": (str, "serial:///dev/ttyUSB0?baud=19200", "link URL (serial://, udp://, "
                                                          "file://)"),
        **_LINK_COMMON,
        "bundle": (int, 6, "frames per packet, 1-8 (6 at 25 fps adds 200 ms)"),
        "hello_interval": (float, 2.0, "seconds without a packet sent before a keepalive "
                                       "HELLO (none while frames flow)"),
        "timestamps": (bool, False, "a 16-bit timestamp in every FRAMES packet (2 bytes; "
                                    "latency measurement when both ends share a clock)"),
        "bitrate": (float, 1300.0, "target payload rate, bit/s (the model's stored stream "
                                   "coding is rescaled to it)"),
    },
    "pipeline": {
        "queue": (int, 2, "frames waiting for the tracker (the oldest is dropped)"),
        "max_frames": (int, 0, "stop after this many camera frames (0: run until stopped)"),
        "status_interval": (float, 1.0, "seconds between STATUS packets during an outage"),
        "stats_file": (str, "", "write the final counters here as JSON on exit"),
    },
    "record": {
        "params": (str, "", "record the parameter stream to this .npz (empty: off)"),
        "frames": (str, "", "record raw camera frames to this .mp4 (empty: off)"),
        "frames_every": (int, 1, "record every N-th frame"),
        **_RECORD_COMMON,
    },
    "service": {
        "log_level": (str, "info", "debug, info, warning or error"),
        "watchdog_while_camera_missing": (bool, True, "keep pinging the watchdog while "
                                          "the camera is known to be missing"),
    },
}

#: ``vsynth-receive``: section -> key -> (type, default, help).
RECEIVE_SCHEMA: dict[str, dict[str, tuple]] = {
    "link": {
        "url": (str, "udp://@:5005", "link URL to listen on"),
        **_LINK_COMMON,
        "sessions_file": (str, "", "one-way links (no back channel for challenges): "
                                   "record of accepted sender sessions (empty: off)"),
        "bitrate": (float, 1300.0, "target payload rate, bit/s (must match the sender)"),
    },
    "model": {
        "path": (str, "", "face model .npz or speaker folder (empty: the bundled speaker)"),
        "background": (str, "", "background image for rendering (empty: black)"),
    },
    "output": {
        "url": (str, "null:", "file:PATH.mp4 (fragmented, stamped names), stdout: (raw "
                              "BGR frames), http://HOST:PORT/ (live page), "
                              "v4l2:///dev/videoN (v4l2loopback), null: (a sink)"),
        "width": (int, 720, "output width"),
        "height": (int, 576, "output height"),
        "fps": (float, 25.0, "display rate"),
        "max_frames": (int, 0, "stop after this many rendered frames (0: until stopped)"),
        "idle_exit": (float, 0.0, "stop after this many seconds of link lost (0: never)"),
        "overlay": (bool, True, "draw the link state on the frame when not good"),
    },
    "playout": {
        "depth": (int, 2, "frames buffered before playback"),
        "hold": (int, 5, "frames a lost frame is held"),
        "decay": (int, 20, "frames over which a held face decays to the mean"),
        "lost_after": (int, 25, "frames without data before the link is shown as lost"),
        "slack": (int, 2, "frames tolerated above depth before the oldest are dropped "
                          "(bounds the latency a bursty link adds)"),
        "max_interp": (int, 3, "longest run of lost frames bridged by interpolation"),
    },
    "record": {
        "params": (str, "", "record the received parameter stream to this .npz"),
        **_RECORD_COMMON,
    },
    "pipeline": {
        "stats_file": (str, "", "write the final counters here as JSON on exit"),
    },
    "service": {
        "log_level": (str, "info", "debug, info, warning or error"),
    },
}


class ConfigError(ValueError):
    """A configuration file is unreadable, has an unknown key or a bad value."""


def defaults(schema: dict) -> dict:
    """The configuration when no file sets anything."""
    return {s: {k: (dict(v[1]) if isinstance(v[1], dict) else v[1]) for k, v in keys.items()}
            for s, keys in schema.items()}


def parse_config(data: dict, schema: dict, where: str = "<config>", base=None) -> dict:
    """Check ``data`` (parsed TOML) against ``schema``; return defaults updated by it."""
    cfg = base if base is not None else defaults(schema)
    for section, values in data.items():
        if section not in schema:
            raise ConfigError(f"{where}: unknown section [{section}] (allowed: "
                              f"{', '.join(schema)})")
        if not isinstance(values, dict):
            raise ConfigError(f"{where}: {section} must be a table [{section}]")
        for key, value in values.items():
            if key not in schema[section]:
                raise ConfigError(f"{where}: unknown key {section}.{key} (allowed in "
                                  f"[{section}]: {', '.join(schema[section])})")
            typ = schema[section][key][0]
            if isinstance(value, bool) and typ is not bool or not isinstance(
                    value, _ANY_INT[typ]):
                raise ConfigError(f"{where}: {section}.{key} must be {typ.__name__}, not "
                                  f"{type(value).__name__} ({value!r})")
            if typ is dict and not all(isinstance(v, int) and not isinstance(v, bool)
                                       for v in value.values()):
                raise ConfigError(f"{where}: {section}.{key}: every value must be an integer")
            cfg[section][key] = float(value) if typ is float else value
    return cfg


def load_config(paths, schema: dict) -> dict:
    """Read TOML files in order (later ones override earlier ones) against ``schema``.

    Raises
    ------
    ConfigError
        Naming the file and the key.
    """
    cfg = defaults(schema)
    for p in paths:
        p = Path(p)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{p}: no such configuration file") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{p}: cannot read ({e})") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{p}: not valid TOML ({e})") from None
        parse_config(data, schema, str(p), cfg)
    return cfg
