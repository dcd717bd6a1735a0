"""Sound beside the picture: the microphones, a take on one clock, the click-and-flash
offset of the recording (within one frame), retakes."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from firmware_host.audio import (
    MICROPHONES,
    AudioChunk,
    MicrophoneGone,
    MicrophoneTimeout,
    open_microphone,
)
from firmware_host.camera import open_camera
from firmware_host.enrol.session import line_keys, run_session
from firmware_host.enrol.sync import av_offset, click_time, flash_time, sync_clip
from firmware_host.enrol.take import (
    place_sound,
    record_take,
    take_done,
    write_take,
    write_wav,
)

FRAME_S = 1 / 25


@pytest.fixture(scope="module")
def sync_corpus(tmp_path_factory):
    """A corpus of one click-and-flash clip: flash and click at 1.0 s, 3 s long."""
    d = tmp_path_factory.mktemp("sync")
    (d / "video").mkdir()
    sync_clip(d / "video" / "sync.mp4", seconds=3.0, flash_at=1.0)
    return d


def _urls(corpus, session: str, mic_extra: str = "") -> tuple[str, str]:
    base = f"mock://?clips={corpus}&n=1&session={session}&start=0.3"
    return base + "&format=MJPG", base + mic_extra


def test_sync_clip_is_in_sync(sync_corpus):
    assert abs(av_offset(sync_corpus / "video" / "sync.mp4")) < 0.002


@pytest.mark.parametrize("late", [0.0, 0.1])
def test_recorded_av_offset_is_measured_within_a_frame(sync_corpus, tmp_path, late):
    """The mock camera flashes and its microphone clicks at the same instant; the take's
    files show them within one frame (the target: 20 ms) -- and a microphone whose sound
    is 100 ms late is measured as 100 ms late, not assumed in sync."""
    cam_url, mic_url = _urls(sync_corpus, f"late{late}", f"&offset={late}")
    with open_camera(cam_url) as cam, open_microphone(mic_url) as mic:
        take = record_take(cam, mic, 3.0)
    assert take.info["frames"] == 75 and take.info["dropped"] == 0
    files = write_take(take, tmp_path, "s", "sync")
    for sound in (files["wav"], None):          # the WAV, and the MP4's own AAC track
        off = av_offset(files["video"], sound)
        assert abs(off - late) <= 0.020, (sound, off)
    assert abs(flash_time(np.stack(take.frames), 25.0) - 1.0) < FRAME_S / 2
    assert abs(click_time(take.audio, take.rate) - 1.0 - late) < 0.005
    info = json.loads(files["info"].read_text())
    assert info["frames"] == 75 and take_done(tmp_path, "s")


def test_sound_is_placed_by_its_stamps():
    """A microphone that started 30 ms after the first frame and lost 10 ms: silence in
    both places, the rest where its stamps say."""
    rate = 1000
    c1 = AudioChunk(np.full(20, 100, np.int16), 10.030, 0, rate)
    c2 = AudioChunk(np.full(20, 200, np.int16), 10.060, 30, rate)  # 10 samples lost
    audio, info = place_sound([c1, c2], 10.0, 100)
    assert (audio[:30] == 0).all() and (audio[30:50] == 100).all()
    assert (audio[50:60] == 0).all() and (audio[60:80] == 200).all() and (audio[80:] == 0).all()
    assert info == {"audio_lead_ms": 30.0, "audio_gaps": 10, "audio_drift_ms": 0.0}


def test_file_microphone_paces_and_ends(tmp_path):
    wav = write_wav(tmp_path / "one.wav", np.arange(16000, dtype=np.int16) % 1000, 16000)
    mic = open_microphone(f"file://{wav}?chunk=0.25")
    first = mic.read(1.0)
    assert first.index == 0 and len(first.samples) == 4000 and first.rate == 16000
    assert np.abs(first.samples - np.arange(4000) % 1000).max() <= 1   # float round trip
    with pytest.raises(MicrophoneTimeout):
        mic.read(0.0)                       # the next quarter second is not captured yet
    rest = [mic.read(1.0) for _ in range(3)]
    assert [c.index for c in rest] == [4000, 8000, 12000]
    assert rest[-1].timestamp - first.timestamp == pytest.approx(0.75)
    with pytest.raises(MicrophoneGone):
        mic.read(1.0)


def test_bad_microphone_urls_are_refused():
    for url, why in [("bogus://x", "unknown microphone scheme"),
                     ("mock://?rate=10", "rate=10"), ("mock://?wat=1", "unknown option"),
                     ("alsa://", "no device")]:
        with pytest.raises(ValueError, match=why):
            MICROPHONES.check(url)


def test_one_key_retakes(sync_corpus, tmp_path):
    """'r' records the sentence again; Enter keeps the second take."""
    cam_url, mic_url = _urls(sync_corpus, "{take}")
    res = run_session([("s1", "sync")], cam_url, mic_url, tmp_path, 1.0,
                      line_keys(io.StringIO("r\n\n")))
    assert res.retakes == 1 and res.recorded == ["s1"] and take_done(tmp_path, "s1")
    again = run_session([("s1", "sync")], cam_url, mic_url, tmp_path, 1.0,
                        line_keys(io.StringIO("")))
    assert again.resumed == ["s1"] and again.recorded == []


class _FakeAlsa:
    """What ``av.open('hw:1', format='alsa')`` gives: a stream of stereo s16 frames at
    44.1 kHz stamped with the wall clock (as FFmpeg's ALSA input stamps them)."""

    def __init__(self, wall0: float, n: int = 10, samples: int = 441):
        from fractions import Fraction

        import av

        self.streams = type("S", (), {"audio": [object()]})()
        self.frames = []
        for i in range(n):
            a = np.full((1, 2 * samples), 1000 * (i + 1), np.int16)     # packed stereo
            f = av.AudioFrame.from_ndarray(a, format="s16", layout="stereo")
            f.sample_rate = 44100
            f.time_base = Fraction(1, 1_000_000)
            f.pts = int(round((wall0 + i * samples / 44100) * 1e6))
            self.frames.append(f)

    def decode(self, stream):
        yield from self.frames

    def close(self):
        pass


def test_alsa_microphone_stamps_on_the_monotonic_clock():
    import time

    from firmware_host.audio.alsa import AlsaMicrophone

    wall0 = time.time() - 0.5                 # the device captured these half a second ago
    u = MICROPHONES.parse("alsa://hw:1?rate=16000&channels=2")
    mic = AlsaMicrophone(u, opener=lambda *a, **k: _FakeAlsa(wall0))
    chunks = [mic.read(2.0) for _ in range(3)]
    mic.close()
    mono_then = time.monotonic() - (time.time() - wall0)
    assert abs(chunks[0].timestamp - mono_then) < 0.05
    assert chunks[0].rate == 16000 and chunks[0].samples.dtype == np.int16
    assert [c.index for c in chunks[1:]] == [sum(len(c.samples) for c in chunks[:k])
                                             for k in (1, 2)]
    assert abs(np.median(chunks[1].samples) - 2000) <= 2     # stereo averaged to mono
