"""``tools/bench/codec.py`` measures the shipped box: the daemons' table, every byte, held-out
clips only."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from firmware_host.capture import daemon as capture
from firmware_host.capture.settings import CaptureSettings
from firmware_host.daemon.config import load_settings
from firmware_host.daemon.keyfile import create_key_file
from firmware_host.daemon.notify import Notifier
from firmware_host.receive import daemon as receive
from firmware_host.receive.settings import ReceiveSettings
from firmware_host.receive.sink import FrameSink
from tools.bench import codec as bench
from tools.harness.wire import CONFIGS, UDP_IP_HEADER, ShippedBox
from vsynth.codec import Hello, Kind, StreamCoding, frame, peek, tag_length, unpack_packet
from vsynth.model import load_model
from vsynth.model.provenance import clips_seen
from vsynth.paths import default_model_path


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    return ShippedBox(work=tmp_path_factory.mktemp("box"))


@pytest.fixture(scope="module")
def bundled():
    return load_model(default_model_path())


def _daemon_tables(tmp_path) -> dict:
    """The tables ``build_pipeline`` builds from the shipped configs (key, recordings and
    output kept off this machine's paths)."""
    key = tmp_path / "link.key"
    create_key_file(key)
    cs = load_settings([CONFIGS[0]], CaptureSettings)
    rs = load_settings([CONFIGS[1]], ReceiveSettings)
    cs.link.key_file = rs.link.key_file = str(key)
    rs.record.params = ""
    stop = threading.Event()
    cap = capture.build_pipeline(cs, stop, Notifier({}), tracker=object())
    rx = receive.build_pipeline(rs, stop, Notifier({}), output=FrameSink())
    return {"capture": cap.coding.table.hash, "receive": rx.coding.table.hash}


def test_the_bench_table_is_the_bundled_models_and_the_daemons(box, bundled, tmp_path):
    assert StreamCoding.in_extras(bundled.extras)   # the model carries its stream coding
    bitrate = load_settings([CONFIGS[0]], CaptureSettings).link.bitrate
    own = StreamCoding.from_model(bundled, bitrate).table.hash
    assert box.table_hashes == {"capture": own, "receive": own}
    assert _daemon_tables(tmp_path) == box.table_hashes
    # and the HELLO on the measured line names that table
    mean = box.capture.coding.inverse(box.capture.coding.table.mean[None])[0]
    n = 30
    s = box.session([(np.repeat(mean[None], n, 0), np.ones(n, bool),
                      np.zeros((n, 68, 2), np.float32))])
    hellos = [unpack_packet(p[: len(p) - tag_length(p)]).payload
              for _, p in s.packets() if peek(p)[0] == Kind.HELLO]
    assert hellos and all(isinstance(h, Hello) and h.table_hash ==
                          box.capture.coding.table.hash_bytes for h in hellos)


def test_every_byte_is_counted_as_the_serial_link_frames_it(box):
    c = box.capture.coding
    rng = np.random.default_rng(0)
    n = 60
    # motion the model makes (half a typical step a frame), and another scene from frame 30
    z = c.table.mean + 0.5 * c.z_delta_std * rng.standard_normal((n, len(c.z_std)))
    z[30:] += c.z_std
    params = c.inverse(z)
    s = box.session([(params[:30], np.ones(30, bool), np.zeros((30, 68, 2))),
                     (params[30:], np.ones(30, bool), np.zeros((30, 68, 2)))])
    assert len(s.decoded) == n and (s.index_of >= 0).all() and s.cuts == [30]
    pairs = s.packets()
    # what the line carries is the daemons' framing of each packet (+ the link's resync
    # zero): authenticated packets carry no CRC, their tags check them
    assert pairs[0][0] == b"\x00" + frame(pairs[0][1], crc=False)
    assert all(w == frame(p, crc=False) for w, p in pairs[1:])
    firsts = [unpack_packet(p[: len(p) - tag_length(p)]).payload.first_index
              for _, p in pairs if peek(p)[0] == Kind.FRAMES]
    assert 30 in firsts                 # the sender split its bundle at the cut
    kinds = [peek(p)[0] for _, p in pairs]
    assert kinds[0] == Kind.HELLO and kinds[-1] == Kind.STATUS and Kind.FRAMES in kinds
    r = s.rates()
    secs = n / s.fps
    assert r["serial_bps"] == pytest.approx(10 * sum(map(len, s.forward)) / secs)
    assert r["wire_bps"] == pytest.approx(8 * sum(map(len, s.forward)) / secs)
    assert r["udp_bps"] == pytest.approx(
        8 * sum(len(p) + UDP_IP_HEADER for _, p in pairs) / secs)
    assert r["back_bps"] > 0          # the challenge and the keyframe request came back
    parts = r["components"]
    assert sum(c["serial_bps"] for c in parts.values()) == pytest.approx(r["serial_bps"])
    assert parts["frames_tag"]["bytes"] == 4 * r["frames_packets"]
    assert parts["control_tag"]["bytes"] == 16 * r["control_packets"]
    assert parts["crc"]["bytes"] == 0


def test_the_bench_chooses_only_clips_the_model_never_learned_from(bundled, grid_dir):
    names = bench.clip_names(grid_dir)
    seen = clips_seen(bundled)
    held, rest = bench.select_clips(names, bundled, 10, 7)
    assert len(held) == 10 and not set(held) & seen
    assert set(held).isdisjoint(rest) and len(held) + len(rest) == len(names)


def test_the_bench_refuses_a_clip_from_the_models_training_set(bundled, grid_dir, capsys,
                                                             tmp_path):
    names = bench.clip_names(grid_dir)
    learned = sorted(clips_seen(bundled) & set(names))[0]
    with pytest.raises(bench.LearnedClip) as e:
        bench.select_clips(names, bundled, 10, 7, explicit=[learned])
    assert e.value.names == [learned]
    assert bench.main(["--data", str(grid_dir), "--clip", learned, "--out",
                       str(tmp_path)]) == 2
    assert learned in capsys.readouterr().err


def test_a_codec_whose_lowest_point_beats_us_is_flagged_clamped():
    pts = [{"bps": 3000.0, "psnr_face_db": 33.0}, {"bps": 9000.0, "psnr_face_db": 36.0}]
    assert bench.crossing(pts, "psnr_face_db", 32.0, above=True) == (3000.0, True)
    r, clamped = bench.crossing(pts, "psnr_face_db", 34.5, above=True)
    assert 3000 < r < 9000 and not clamped
    assert bench.crossing(pts, "psnr_face_db", 40.0, above=True) == (None, False)
    # a rate target the encoder missed (more bits, a worse picture) is no operating point
    missed = pts + [{"bps": 5000.0, "psnr_face_db": 20.0}]
    assert bench.crossing(missed, "psnr_face_db", 34.5, above=True) == (r, False)


def test_the_link_rate_rule_scores_training_clips_only(bundled, grid_dir, tmp_path, capsys):
    # the shipped link rate is set on clips the coding was fitted on, never the bench's
    import json

    from tools import link_rate
    from tools.build_default_speaker import split_test
    from vsynth.pipelines.track import TrackerSetup, track_clip
    names = bench.clip_names(grid_dir)
    train = [n for n in names if n not in set(split_test(names))]
    picked = train[3::len(train) // 2][:2]
    for n in picked:
        r = track_clip(TrackerSetup(str(default_model_path()), bundled.model_id),
                       str(grid_dir / "video" / f"{n}.mpg"), str(tmp_path / f"{n}.npz"))
        assert not r["error"]
    assert link_rate.main(["--data", str(grid_dir), "--tracks", str(tmp_path), "--clips", "2",
                           "--rates", "1050", "--target-loss", "5"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["clips"] == picked and out["chosen"] == 1050.0
    assert 0 < out["rates"][0]["psnr_loss_db"] < 5 and out["rates"][0]["payload_bps"] > 0
