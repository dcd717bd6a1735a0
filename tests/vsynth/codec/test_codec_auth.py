from __future__ import annotations

import pytest

from vsynth.codec import Authenticator, AuthError, ReplayWindow, parse_key
from vsynth.errors import CodecError

KEY = bytes(range(32))


def test_sign_verify_and_roles():
    s, r = Authenticator(KEY, "sender"), Authenticator(KEY, "receiver")
    data = s.sign(b"packet", b"ctx")
    assert len(data) == len(b"packet") + 16            # a control packet: 16-byte tag
    assert len(s.sign(b"\x85frames")) == 7 + 4         # FRAMES: 4-byte tag
    assert r.verify(data, b"ctx") == b"packet"
    with pytest.raises(AuthError):
        r.verify(data, b"other session")
    with pytest.raises(AuthError):
        s.verify(data, b"ctx")   # a sender refuses its own (reflected) packets
    with pytest.raises(AuthError):
        r.verify(data[:-1] + bytes([data[-1] ^ 1]), b"ctx")
    with pytest.raises(AuthError):
        r.verify(b"x" + data[1:], b"ctx")
    with pytest.raises(AuthError):
        Authenticator(bytes(32), "receiver").verify(data, b"ctx")
    with pytest.raises(AuthError):
        r.verify(b"short")


def test_replay_window():
    w = ReplayWindow(8)
    assert [w.accept(s) for s in (5, 5, 3, 4, 3, 13, 5, 6, 100, 93, 92, 101)] == \
        [True, False, True, True, False, True, False, True, True, True, False, True]


def test_parse_key():
    assert parse_key("hex:" + KEY.hex()) == KEY
    assert parse_key(KEY.hex()) == KEY
    import base64
    assert parse_key("base64:" + base64.b64encode(KEY).decode()) == KEY
    for bad in ("abc", "hex:zz", "00" * 8):
        with pytest.raises(CodecError):
            parse_key(bad)
