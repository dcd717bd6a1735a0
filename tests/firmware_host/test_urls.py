import pytest

from firmware_host.camera import CAMERAS
from firmware_host.link import LINKS, LinkError
from firmware_host.urls import Spec, convert_option, read_options, refuse_unknown, split_url


def test_split_url_refuses_no_scheme_and_repeated_options():
    u, opts = split_url("udp://127.0.0.1:5005?bundle=4", "link", "udp://", LinkError)
    assert (u.scheme, u.port, opts) == ("udp", 5005, {"bundle": "4"})
    with pytest.raises(LinkError, match="no scheme"):
        split_url("/dev/ttyUSB0", "link", "serial://", LinkError)
    with pytest.raises(ValueError, match="given 2 times"):
        split_url("v4l2:///dev/video0?fps=25&fps=30", "camera", "v4l2://", ValueError)


def test_options_convert_and_unknown_ones_are_named():
    opts = {"auth": "off", "baud": "19200x"}
    assert convert_option(opts, "auth", True, bool, "link", LinkError) is False
    assert convert_option(opts, "missing", 7, int, "link", LinkError) == 7
    with pytest.raises(LinkError, match="baud='19200x' is not a valid int"):
        convert_option(opts, "baud", 9600, int, "link", LinkError)
    with pytest.raises(LinkError, match=r"unknown option\(s\) \['baud'\]"):
        refuse_unknown(opts, {"auth"}, "serial:// link", LinkError)


def test_camera_and_link_urls_share_the_rules():
    specs = {"width": Spec(int, 0), "loop": Spec(bool, False)}
    cam = CAMERAS.parse("mock://clip?width=720&loop=yes")
    assert (cam.scheme, cam.location, cam.read(specs)) == \
        ("mock", "clip", {"width": 720, "loop": True})
    link = LINKS.parse("serial:///dev/ttyUSB0?baud=19200")
    assert (link.path, link.read({"baud": Spec(int, 9600)})) == ("/dev/ttyUSB0",
                                                                 {"baud": 19200})
    with pytest.raises(LinkError, match="bad port"):
        LINKS.parse("udp://host:99999")


def test_option_limits_are_declared_and_named():
    specs = {"repeat": Spec(int, 1, minval=1, maxval=4), "loss": Spec(float, 0.0, below=1),
             "mode": Spec(str, "r", choices=("r", "w"))}
    assert read_options({}, specs, "x", "link", LinkError) == {"repeat": 1, "loss": 0.0,
                                                                "mode": "r"}
    for opts, match in (({"repeat": "9"}, "repeat=9: must be 1..4"),
                        ({"loss": "1"}, "loss=1: must be < 1"),
                        ({"loss": "nan"}, "loss=nan: must be finite"),
                        ({"mode": "x"}, "mode='x': must be one of r, w")):
        with pytest.raises(LinkError, match=match):
            read_options(opts, specs, "x", "link", LinkError)


def test_messages_list_the_registered_schemes():
    with pytest.raises(LinkError, match=r"unknown link scheme 'tcp' in 'tcp://x' \(serial:///"
                                        r"dev/ttyUSB0, udp://HOST:PORT, loop://, file:///PATH\)"):
        LINKS.backend("tcp://x")
    assert CAMERAS.forms() == "v4l2:///dev/videoN, file://PATH, mock://?clips=DIR"
