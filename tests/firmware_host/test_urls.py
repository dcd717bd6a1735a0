import pytest

from firmware_host.camera import parse_camera_url
from firmware_host.link import LinkError, parse_url
from firmware_host.urls import convert_option, refuse_unknown, split_url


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
    cam = parse_camera_url("mock://clip?width=720&loop=yes")
    assert (cam.scheme, cam.path, cam.get("width", 0, int), cam.get("loop", False, bool)) == \
        ("mock", "clip", 720, True)
    link = parse_url("serial:///dev/ttyUSB0?baud=19200")
    assert (link.path, link.option("baud", 9600, int)) == ("/dev/ttyUSB0", 19200)
    with pytest.raises(LinkError, match="bad port"):
        parse_url("udp://host:99999")
