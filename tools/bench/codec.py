"""The face-parameter stream on the wire, on 30 s sessions, against x264, x265 and SVT-AV1.

    python tools/bench/codec.py --data ../shared/data/grid_s1 [--out /tmp/vsynth-rate]
        [--model MODEL.npz] [--clips 10] [--offset 7] [--train 40] [--jobs 2] [--quick]

Held-out clips: every 32nd of the sorted clip names starting at ``--offset`` (10 of GRID
s1's 320), played back to back as one session (>= 30 s).  Every clip the bench needs and
lacks a track for is tracked into ``--out/tracks-KEY`` (KEY: model id and tracker code;
each track also records its video's SHA-256).  The stream's coding is fitted on
``--train`` other clips and its operating point (the coarsest step whose PSNR loss is at
most ``--target-loss`` dB) is set on ``--quality-clips`` of those training clips only;
the held-out clips only measure it.

Measured at the shipped configuration (authentication on, ``bundle`` 6 = 200 ms, serial
framing): ``wire_bps`` counts every byte the capture box sends in a session -- HELLO, the
challenge handshake, FRAMES headers and payload, 4-byte FRAMES tags and 16-byte control
tags, keepalives (none while frames flow), the closing STATUS, COBS + CRC-16 +
delimiter; ``serial_bps`` the same with 8N1 start and stop bits.  The receiver renders
over the speaker's own background (shipped with the model), so nothing else has to be
sent before the first frame.  Video codecs encode the session with one keyframe, and the
clips one by one for the cut-free estimate and the 3 s figures.

Caches (``--out/cache``) are keyed by content: model id, code hashes, settings, the
input videos' SHA-256.  Prints tables and, as its last line, one JSON object.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from vsynth.evaluate.stream.videocodec import SETTINGS as VIDEO_SETTINGS  # noqa: E402
from vsynth.evaluate.stream.videocodec import CodecSetting  # noqa: E402

CURVE = (700, 1000, 1300, 1700, 2400)
OPERATING = 1300
BUNDLE = 6               # the shipped link.bundle: (6 - 1) / 25 fps = 200 ms
_X26 = (51, 45, 39, 33, 27)  # lean sweeps: five CRF points, ~3-60 kbit/s on these clips
_AV1 = (63, 55, 47, 39, 31)


def _lean(setting: CodecSetting) -> CodecSetting:
    """``setting`` with this bench's five-point sweep (fewer encodes of 30 s sessions)."""
    return replace(setting, qualities=_AV1 if setting.encoder == "libsvtav1" else _X26)


#: Real-time and best-offline presets per encoder (one keyframe a session or clip): the
#: stream evaluation's settings, x265 at its best offline preset (veryslow).
SETTINGS: dict[str, CodecSetting] = {}
for _s in VIDEO_SETTINGS.values():
    if _s.name == "x265-slow":
        _s = replace(_s, name="x265-veryslow", options={**_s.options, "preset": "veryslow"})
    SETTINGS[_s.name] = _lean(_s)
QUICK = {"x264-veryfast": SETTINGS["x264-veryfast"]}


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


def sha_file(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def code_hash(*folders: str) -> str:
    """Hash of the Python sources under ``folders`` (relative to the repository)."""
    h = hashlib.sha256()
    for f in folders:
        for p in sorted((ROOT / f).rglob("*.py")):
            h.update(p.relative_to(ROOT).as_posix().encode() + p.read_bytes())
    return h.hexdigest()[:16]


def key_of(**parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:20]


def select_clips(data: Path, offset: int, n: int) -> tuple[list[str], list[str]]:
    names = sorted(p.stem for p in (data / "video").glob("*.mpg"))
    step = max(1, len(names) // n)
    held = names[offset::step][:n]
    return held, [x for x in names if x not in set(held)]


# --- tracks -------------------------------------------------------------------------------

def ensure_tracks(names, data: Path, folder: Path, model_path: Path, model_id: str,
                  jobs: int) -> None:
    """Track every clip of ``names`` whose track is missing or of another video."""
    from vsynth.pipelines.track import TrackerSetup, track_clip
    folder.mkdir(parents=True, exist_ok=True)
    todo = []
    for n in names:
        video = data / "video" / f"{n}.mpg"
        stamp = folder / f"{n}.sha256"
        if (folder / f"{n}.npz").is_file() and stamp.is_file() and \
                stamp.read_text().strip() == sha_file(video):
            continue
        todo.append((str(video), str(folder / f"{n}.npz")))
    _log(f"tracks: {len(names) - len(todo)} cached, {len(todo)} to track into {folder}")
    if not todo:
        return
    t0 = time.time()
    setup = TrackerSetup(str(model_path), model_id)
    with ProcessPoolExecutor(max_workers=max(1, jobs),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        videos, outs = zip(*todo, strict=True)
        for video, out, r in zip(videos, outs, ex.map(track_clip, [setup] * len(todo), videos,
                                                      outs), strict=True):
            if r["error"]:
                raise SystemExit(f"tracking {video} failed: {r['error']}")
            (Path(out).with_suffix(".sha256")).write_text(sha_file(Path(video)))
    _log(f"tracks: {len(todo)} clips tracked in {time.time() - t0:.0f} s")


# --- video codecs -------------------------------------------------------------------------

def _clip_inputs(data: Path, tracks: Path, name: str, model):
    """Frames, (mouth box, face box) and the model's face region of one clip."""
    from vsynth.evaluate.stream.metrics import face_box, mouth_box
    from vsynth.evaluate.stream.ratequality import face_masks
    from vsynth.fit import load_track
    from vsynth.video import read_frames
    t = load_track(tracks / f"{name}.npz")
    fr = read_frames(data / "video" / f"{name}.mpg")
    k = min(len(fr), len(t.params))
    size = fr.shape[1:3]
    masks = face_masks(model, np.asarray(t.params[:k], np.float32), size)
    return fr[:k], (mouth_box(t.landmarks[:k], size), face_box(t.landmarks[:k], size)), masks


def _codec_task(args):
    """One setting at one quality: the session (one keyframe) and the clips one by one."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    data, tracks, names, setting, quality, path, model_path = args
    from vsynth.evaluate.stream.compare import measure_encoding
    from vsynth.evaluate.stream.sessions import codec_session
    from vsynth.model import load_model
    from vsynth.npzfile import atomic_write_bytes
    s = SETTINGS[setting]
    model = load_model(model_path)
    inputs = [_clip_inputs(Path(data), Path(tracks), n, model) for n in names]
    clips = [measure_encoding(fr, s, mb, fb, quality, face_mask=m)
             for fr, (mb, fb), m in inputs]
    sess = codec_session([x[0] for x in inputs], [x[1] for x in inputs], s, quality,
                         [x[2] for x in inputs])
    res = {"session": sess, "clips": clips}
    atomic_write_bytes(Path(path), json.dumps(res).encode())
    return res


def run_codecs(a, held, tracks: Path, settings: dict, model_path: Path, model_id: str
               ) -> dict:
    """Encode (or read from the content-keyed cache) every setting x quality."""
    cache = a.out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    videos = [sha_file(a.data / "video" / f"{n}.mpg") for n in held]
    tracks_key = [sha_file(tracks / f"{n}.npz") for n in held]
    code = code_hash("vsynth/evaluate/stream")
    out: dict = {s: {} for s in settings}
    todo = []
    for name, s in settings.items():
        for q in s.qualities:
            k = key_of(setting=name, encoder=s.encoder, options=s.options, quality=q,
                       videos=videos, tracks=tracks_key, code=code, model=model_id)
            f = cache / f"codec-{name}-{q}-{k}.json"
            if f.is_file():
                out[name][q] = json.loads(f.read_text())
            else:
                todo.append((str(a.data), str(tracks), held, name, q, str(f),
                             str(model_path)))
    _log(f"video codecs: {len(todo)} setting x quality tasks to encode "
         f"({len(held)} clips and their session each)")
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=max(1, a.jobs),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        for args, res in zip(todo, ex.map(_codec_task, todo), strict=True):
            out[args[3]][args[4]] = res
            _log(f"  {args[3]} crf {args[4]}: session "
                 f"{res['session']['bits'] / res['session']['frames'] * 25:.0f} bit/s "
                 f"({time.time() - t0:.0f} s)")
    return out


def summarise_codecs(codec_res: dict, our_face: float, our_face_3s: float) -> dict:
    """Per setting: rates at our face PSNR and for a living mouth, session / cut-free /
    3 s clips (interpolated log-linearly along the CRF sweep)."""
    from vsynth.evaluate.stream.compare import FROZEN_TARGET, interpolate_rate, pool
    from vsynth.evaluate.stream.sessions import cut_free
    out = {}
    for name, by_q in codec_res.items():
        if not by_q:
            continue
        sess, free, clips = [], [], []
        for q, r in sorted(by_q.items()):
            sess.append(dict(pool([r["session"]]), quality=q))
            free.append(dict(cut_free(r["clips"]), quality=q))
            clips.append(dict(pool(r["clips"]), quality=q))

        def rates(points, face):
            return (interpolate_rate(points, "psnr_face_db", face, above=True),
                    interpolate_rate(points, "mouth_frozen_frac", FROZEN_TARGET,
                                     above=False))
        (ps, ms), (pf, mf), (p3, m3) = (rates(sess, our_face), rates(free, our_face),
                                        rates(clips, our_face_3s))
        best = [x for x in (ps, pf) if x is not None]
        alive = [x for x in (ms, mf) if x is not None]
        out[name] = {"kind": SETTINGS[name].kind, "options": SETTINGS[name].options,
                     "bps_at_our_face_psnr": min(best) if best else None,
                     "mouth_alive_bps": min(alive) if alive else None,
                     "session": {"bps_at_our_face_psnr": ps, "mouth_alive_bps": ms},
                     "cut_free": {"bps_at_our_face_psnr": pf, "mouth_alive_bps": mf},
                     "clips_3s": {"bps_at_our_face_psnr": p3, "mouth_alive_bps": m3},
                     "sweep": {"session": sess, "cut_free": free, "clips_3s": clips}}
    for c in out.values():
        for pts in c["sweep"].values():
            for p in pts:
                p.pop("motion", None)
    return out


# --- the stream ---------------------------------------------------------------------------

def stream_sessions(a, stream: dict, held: list[str], tracks: Path, bg) -> dict:
    """The operating coding over the held-out session (and each clip as its own 3 s
    session), every byte counted, and the receiver's frames' quality."""
    from vsynth.codec import coding_for_model
    from vsynth.evaluate.stream.ratequality import clip_quality
    from vsynth.evaluate.stream.sessions import split, stream_session
    from vsynth.model import load_model
    from vsynth.pipelines.stream import load_clips
    from vsynth.render import Renderer
    model = load_model(stream["coding"]["model_file"])
    coding = coding_for_model(model)
    clips = load_clips(held, a.data, tracks, bg)
    key = os.urandom(32)
    z = np.concatenate([coding.forward(c.params) for c in clips])
    s = stream_session(coding.table, z, key, BUNDLE)
    renderer = Renderer(model, size=clips[0].size)
    shown = split(coding.inverse(s.pop("shown")), [len(c.params) for c in clips])
    q = [clip_quality(model, renderer, c, d) for c, d in zip(clips, shown, strict=True)]
    fps = coding.table.fps
    n = s["frames"]
    per_clip = [stream_session(coding.table, coding.forward(c.params), key, BUNDLE)
                for c in clips]
    n3 = sum(p["frames"] for p in per_clip)
    return {"session_s": n / fps, "frames": n,
            "wire_bps": s["wire_bits"] / n * fps, "serial_bps": s["serial_bits"] / n * fps,
            "payload_bps": 8 * s["payload_bytes"] / n * fps,
            "back_bps": 8 * s["back_bytes"] / n * fps,
            "psnr_loss_db": float(np.mean([x["psnr_loss_db"] for x in q])),
            "psnr_face_db": float(np.mean([x["psnr_face_decoded_db"] for x in q])),
            "psnr_facebox_db": float(np.mean([x["psnr_facebox_db"] for x in q])),
            "psnr_mouth_db": float(np.mean([x["psnr_mouth_db"] for x in q])),
            "packet_latency_ms": (BUNDLE - 1) / fps * 1000.0,
            "session": {k: v for k, v in s.items()},
            "wire_bps_3s": sum(p["wire_bits"] for p in per_clip) / n3 * fps,
            "serial_bps_3s": sum(p["serial_bits"] for p in per_clip) / n3 * fps,
            "payload_bps_3s": 8 * sum(p["payload_bytes"] for p in per_clip) / n3 * fps}


def attacks(model_path: Path) -> dict:
    """The four attack figures against ``vsynth-receive``'s pipeline over UDP."""
    import tempfile
    import threading

    from firmware_host.daemon.keyfile import create_key_file, read_key_file
    from firmware_host.daemon.notify import Notifier
    from firmware_host.receive import daemon as receive
    from firmware_host.receive.settings import ReceiveSettings
    from firmware_host.receive.sink import FrameSink
    from tools.harness.attack import attack_receiver
    from vsynth.codec import coding_for_model
    from vsynth.model import load_model
    d = Path(tempfile.mkdtemp(prefix="vsynth-attack-"))
    create_key_file(d / "link.key")
    key = read_key_file(d / "link.key")

    def start(port):
        cfg = ReceiveSettings()
        cfg.link.url, cfg.link.key_file = f"udp://127.0.0.1:{port}?listen=1", str(d / "link.key")
        cfg.model.path = str(model_path)
        cfg.output.width, cfg.output.height = 180, 144
        stop = threading.Event()
        pipe = receive.build_pipeline(cfg, stop, Notifier({}), output=FrameSink())
        t = threading.Thread(target=pipe.run, daemon=True)
        t.start()

        def halt():
            stop.set()
            t.join(10)
            receive.finish(pipe, cfg)
        return pipe, halt

    table = coding_for_model(load_model(model_path), 1300.0).table
    return attack_receiver(start, table, key)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="GRID s1 folder (video/*.mpg)")
    ap.add_argument("--model", type=Path, default=None,
                    help="face model (default: the bundled one)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/vsynth-rate"))
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--offset", type=int, default=7)
    ap.add_argument("--train", type=int, default=40, help="training tracks")
    ap.add_argument("--calibrate-tracks", type=int, default=20,
                    help="training tracks the rate calibration codes")
    ap.add_argument("--keyframe-interval", type=int, default=750,
                    help="stream keyframe interval (750: one a 30 s session; a receiver "
                         "asks for one after a loss)")
    ap.add_argument("--quant-offset", type=float, default=0.25,
                    help="quantiser rounding offset (dead zone (1 - offset) steps)")
    ap.add_argument("--target-loss", type=float, default=0.5,
                    help="operating point: the coarsest step whose PSNR loss on training "
                         "clips is at most this (dB)")
    ap.add_argument("--quality-clips", type=int, default=8,
                    help="training clips (with video) that set the operating point")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: 3 clips, 8 training tracks, one codec setting")
    a = ap.parse_args()
    if a.quick:
        a.clips, a.train, a.calibrate_tracks, a.quality_clips = 3, 8, 4, 2
    a.out.mkdir(parents=True, exist_ok=True)
    a.bundle = BUNDLE
    from vsynth.model import load_model
    from vsynth.paths import default_codebook_path, default_model_path
    from vsynth.pipelines.stream import IMPAIRMENTS
    model_path = a.model or default_model_path()
    model = load_model(model_path)
    held, rest = select_clips(a.data, a.offset, a.clips)
    step = max(1, len(rest) // max(1, a.train))
    a.train_names = rest[::step][: a.train]
    a.tracks = a.out / f"tracks-{key_of(model=model.model_id, code=code_hash('vsynth/fit'))}"
    _log("held-out clips:", " ".join(held))
    ensure_tracks(held + a.train_names, a.data, a.tracks, model_path, model.model_id, a.jobs)
    # The receiver renders over the speaker's own background (shipped with the model).
    bg = np.load(default_codebook_path(), allow_pickle=False)["background"]
    import cv2

    from vsynth.video import read_frames
    h, w = read_frames(a.data / "video" / f"{held[0]}.mpg")[0].shape[:2]
    a.background = cv2.resize(bg, (w, h)) if bg.shape[:2] != (h, w) else bg
    a.impairments = IMPAIRMENTS[1:2] if a.quick else (IMPAIRMENTS[1], IMPAIRMENTS[4],
                                                      IMPAIRMENTS[6])
    from vsynth.evaluate.stream.report import _jsonable, write_report
    from vsynth.npzfile import atomic_write_bytes
    from vsynth.pipelines.stream import run_stream
    skey = key_of(code=code_hash("vsynth/codec", "vsynth/evaluate/stream", "vsynth/render",
                                 "vsynth/pipelines"),
                  model=model.model_id, held=held, train=a.train_names,
                  tracks=[sha_file(a.tracks / f"{n}.npz") for n in held + a.train_names],
                  calibrate=a.calibrate_tracks, kf=a.keyframe_interval, bundle=BUNDLE,
                  offset=a.quant_offset, target=a.target_loss, quality=a.quality_clips,
                  curve=list(CURVE), impairments=list(a.impairments))
    cached = a.out / f"stream-{skey}.json"
    if cached.is_file():
        stream = json.loads(cached.read_text())
        _log(f"stream: reusing {cached}")
    else:
        stream = run_stream(a, held, rest, CURVE, OPERATING)
        atomic_write_bytes(cached, json.dumps(stream, default=_jsonable).encode())
    ours = stream_sessions(a, stream, held, a.tracks, a.background)
    _log(f"stream session: {ours['session_s']:.1f} s, wire {ours['wire_bps']:.0f} bit/s, "
         f"payload {ours['payload_bps']:.0f}, loss {ours['psnr_loss_db']:.3f} dB")
    settings = QUICK if a.quick else SETTINGS
    codec_res = run_codecs(a, held, a.tracks, settings, model_path, model.model_id)
    op = stream["operating"]
    codecs = summarise_codecs(codec_res, ours["psnr_face_db"], op["psnr_face_decoded_db"])
    t0 = time.time()
    att = attacks(model_path)
    _log(f"attacks ({time.time() - t0:.0f} s): {att}")
    at_psnr = [c["bps_at_our_face_psnr"] for c in codecs.values()
               if c["bps_at_our_face_psnr"]]
    alive = [c["mouth_alive_bps"] for c in codecs.values() if c["mouth_alive_bps"]]
    at3 = [c["clips_3s"]["bps_at_our_face_psnr"] for c in codecs.values()
           if c["clips_3s"]["bps_at_our_face_psnr"]]
    al3 = [c["clips_3s"]["mouth_alive_bps"] for c in codecs.values()
           if c["clips_3s"]["mouth_alive_bps"]]
    w = ours["wire_bps"]
    summary = {
        "wire_bps": w, "serial_bps": ours["serial_bps"], "payload_bps": ours["payload_bps"],
        "back_bps": ours["back_bps"], "psnr_loss_db": ours["psnr_loss_db"],
        "packet_latency_ms": ours["packet_latency_ms"], "session_s": ours["session_s"],
        "codec_bps_at_our_face_psnr_min": min(at_psnr) if at_psnr else None,
        "psnr_ratio": min(at_psnr) / w if at_psnr else None,
        "codec_mouth_alive_bps_min": min(alive) if alive else None,
        "mouth_alive_ratio": min(alive) / w if alive else None,
        **{k: att[k] for k in ("forged_accepted", "replayed_accepted", "reply_hijacked",
                               "clock_step_recovery_s")},
        "our_face_psnr_db": ours["psnr_face_db"],
        "wire_bps_3s": ours["wire_bps_3s"], "serial_bps_3s": ours["serial_bps_3s"],
        "payload_bps_3s": ours["payload_bps_3s"],
        "psnr_loss_db_3s": op["psnr_loss_db"],
        "codec_bps_at_our_face_psnr_min_3s": min(at3) if at3 else None,
        "codec_mouth_alive_bps_min_3s": min(al3) if al3 else None,
        "psnr_ratio_3s": min(at3) / ours["wire_bps_3s"] if at3 else None,
        "mouth_alive_ratio_3s": min(al3) / ours["wire_bps_3s"] if al3 else None,
        "codecs": {n: {k: c[k] for k in ("bps_at_our_face_psnr", "mouth_alive_bps",
                                          "session", "cut_free", "clips_3s")}
                   for n, c in codecs.items()},
        "settings": {"bundle": BUNDLE, "keyframe_interval": a.keyframe_interval,
                     "auth": "HMAC-SHA256, 4-byte FRAMES tags, 16-byte control tags",
                     "framing": "COBS + CRC-16 + 0x00", "clips": held,
                     "train_clips": len(a.train_names), "quick": a.quick},
    }
    write_report(a.out, stream, {}, held)
    atomic_write_bytes(a.out / "results_wire.json",
                       json.dumps({"summary": summary, "stream_session": ours,
                                   "codecs": codecs, "attacks": att},
                                  indent=1, default=_jsonable).encode())
    for n, c in codecs.items():
        _log(f"  {n:<14} at our face PSNR {c['bps_at_our_face_psnr']}, mouth alive "
             f"{c['mouth_alive_bps']} (session {c['session']}, cut-free {c['cut_free']}, "
             f"3 s {c['clips_3s']})")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
