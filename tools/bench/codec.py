"""The shipped box's wire on a 30 s session of held-out clips, against x264, x265 and SVT-AV1.

    python tools/bench/codec.py --data ../shared/data/grid_s1 [--out /tmp/vsynth-rate]
        [--clips 10] [--offset 7] [--clip NAME ...] [--plot docs/rate_loss.png]
        [--capture-config systemd/capture.toml] [--receive-config systemd/receive.toml]
        [--codecs x264-veryslow,...] [--jobs 1] [--quick] [--refit]

**What is measured is the box.**  Both daemons' pipelines are built by their own
``build_pipeline`` from the shipped ``systemd/capture.toml`` and ``receive.toml``
(:class:`tools.harness.wire.ShippedBox`): the bundled model's own stream coding
(:func:`vsynth.codec.coding_for_model` at the configs' ``link.bitrate``), the configs'
``bundle``, ``timestamps``, ``hello_interval``, authentication on (a fresh key), the
shipped ``serial://`` link opened by the real serial link code on an in-memory port pair.
The tracks are replayed through the capture pipeline's own frame step, so the keyframes
are whatever the shipped packetiser sends (the session's clips are played back to back:
it has cuts).  ``shipped`` is true only when the table measured is, by hash, the one both
daemons build from the shipped configs (``--model`` or other configs make it false).

**Held out means held out.**  The clips are chosen among those the model was never
labelled, refined or validated on (:mod:`vsynth.model.provenance`): ``--clips`` of them
spread evenly from ``--offset``, played back to back (>= 30 s).  ``--clip`` names the clips
instead; one the model learned from is refused (exit 2).  ``heldout_overlap`` counts
session clips the model learned from (0).  ``coding_fit_overlap``: session clips the
bundled model's stream coding may have been fitted on, by its build recipe
(``tools/build_default_speaker.py`` fits it on the train half only: 0 when the session
is in the test half; the model does not record its coding's clips); None for another model.

**Every byte counts.**  ``serial_bps``: every byte the capture box writes to the serial
line in the session, 8N1 (10 line bits a byte) -- the HELLO sent when the link opens, the
challenge handshake, FRAMES, tags, keepalives (none while frames flow), STATUS, the closing
``sender_stopping``, the framing exactly as the link code writes it (COBS, CRC-16,
delimiters, the link's resync byte); ``wire_bps`` the same bytes at 8 bits;
``udp_bps`` the same packets as UDP datagrams with 28 bytes of IPv4 + UDP headers each;
``back_bps`` receiver to sender (framed).  ``wire_components``: what each part costs on
the serial line (payload, FRAMES header, its frame-index byte, FRAMES tags, control
packets and their tags, CRC, COBS, delimiters, start and stop bits), so what a removal
saves can be read off.  The session's fresh still is a one-off cost the far-end bench
reports; it is not in the stream's rate.

**Quality.**  The receiver's decoded frames (a frame not sent or not yet decoded is held)
are rendered over the speaker's own background (shipped with the model) and compared with
the source video in the model's face region: ``psnr_loss_db`` against the unquantised
track's rendering; ``stream_frozen_mouth_frac`` is our mouth's frozen share under the
criterion the codecs get (:mod:`vsynth.evaluate.stream.metrics`);
``stream_mouth_motion_ratio`` how much our mouth moves against the camera's (mean
frame-to-frame change in the mouth box), beside the unquantised track's own
(``unquantised_mouth_motion_ratio``: what the coding can at best keep).  The ``*_3s`` figures:
every clip as a session of its own.

**Fair codecs.**  The session is encoded with one keyframe by each setting at its CRF
sweep and, below its CRF floor, at rate targets (x264 ABR, SVT-AV1 VBR: ``bit_rate``
targets ``--codec-targets``); and clip by clip for the cut-free estimate and the 3 s
figures.  A codec's rate at our face PSNR (or for a living mouth: <= 5 % frozen) is
interpolated log-linearly; when its lowest point already meets ours, the rate reported is
that point's, an upper bound, and ``codec_floor_clamped`` says so.  ``psnr_ratio`` and
``mouth_alive_ratio`` are the cheapest codec's rate over our ``serial_bps``.

**The rate/loss curve.**  The same coding at other ``link.bitrate`` values (built as the
daemons would build it) over the same session, serial bit/s 600-3000 against PSNR loss;
``--plot PATH`` draws it with the operating point and the 1800 / 1200 bit/s lines.

``--refit`` adds the former measurement, a coding refitted on ``--train`` other clips
with ``--keyframe-interval`` (not shipped; its figures under ``refit``, apart).

Caches (``--out``): tracks and codec encodings, keyed by content (model id, code hashes,
settings, the videos' SHA-256).  Prints tables on stderr and, as its last line, one JSON
object.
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

from vsynth.codec import QUANT_OFFSET  # noqa: E402
from vsynth.evaluate.stream.videocodec import SETTINGS as VIDEO_SETTINGS  # noqa: E402
from vsynth.evaluate.stream.videocodec import CodecSetting  # noqa: E402

#: ``link.bitrate`` values of the rate/loss curve (the x axis is the serial rate each gives).
CURVE = (120, 200, 300, 420, 550, 700, 850, 1000, 1050, 1100, 1300, 1500, 1750, 2000)
CURVE_RANGE = (600.0, 3000.0)        # serial bit/s the curve spans
LINES = (1800.0, 1200.0)             # a 2400-baud link with 25 % headroom; a 1200-baud one
TARGET_LOSS = 0.5
_X26 = (51, 45, 39, 33, 27)  # lean sweeps: five CRF points, ~3-60 kbit/s on these clips
_AV1 = (63, 55, 47, 39, 31)
#: Rate targets (bit/s) below the CRF floors: x264's ABR, SVT-AV1's VBR (``bit_rate``).
TARGETS = (1000, 2000, 3000)
TARGET_ENCODERS = ("libx264", "libsvtav1")
REFIT_CURVE = (700, 1000, 1300, 1700, 2400)
SHIPPED_CONFIGS = (ROOT / "systemd" / "capture.toml", ROOT / "systemd" / "receive.toml")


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


# --- which clips ----------------------------------------------------------------------------

class LearnedClip(SystemExit):
    """An explicitly requested clip the model learned from (the bench exits 2)."""

    def __init__(self, names: list[str]):
        super().__init__(2)
        self.names = names
        self.message = (f"refusing clips the model learned from (labelled, refined or "
                        f"validated on): {' '.join(names)}; choose among the clips "
                        f"vsynth.model.provenance.held_out leaves")


def clip_names(data: Path) -> list[str]:
    return sorted(p.stem for p in (data / "video").glob("*.mpg"))


def select_clips(names: list[str], model, n: int, offset: int,
                 explicit: list[str] | None = None) -> tuple[list[str], list[str]]:
    """The session's clips and the rest.

    Without ``explicit``: ``n`` clips spread evenly over the clips the model never learned
    from, starting at ``offset``.  With it: those clips, in that order; any the model
    learned from raises :class:`LearnedClip`.
    """
    from vsynth.model.provenance import clips_seen, held_out
    if explicit:
        seen = clips_seen(model)
        bad = [c for c in explicit if c in seen]
        if bad:
            raise LearnedClip(bad)
        missing = [c for c in explicit if c not in set(names)]
        if missing:
            raise SystemExit(f"no such clips in the corpus: {' '.join(missing)}")
        held = list(explicit)
    else:
        free = held_out(model, names)
        if not free:
            raise SystemExit("every clip of the corpus was seen by the model")
        step = max(1, len(free) // max(1, n))
        held = free[offset % len(free)::step][:n]
    return held, [x for x in names if x not in set(held)]


def coding_fit_overlap(held: list[str], names: list[str], model_path: Path) -> int | None:
    """Session clips the bundled model's stream coding may have been fitted on, by its
    build recipe; None for another model (nothing records a coding's clips)."""
    from vsynth.paths import default_model_path
    if Path(model_path).resolve() != Path(default_model_path()).resolve():
        return None
    sys.path.insert(0, str(ROOT / "tools"))
    from build_default_speaker import split_test
    kept_out = set(split_test(names))
    return sum(c not in kept_out for c in held)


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

def codec_points(setting: CodecSetting) -> list[str]:
    """The setting's operating points: ``crfQ`` along its sweep, and ``rateB`` targets
    below its floor for the encoders with a rate mode compared (x264 ABR, SVT-AV1 VBR)."""
    pts = [f"{setting.quality}{q}" for q in setting.qualities]
    if setting.encoder in TARGET_ENCODERS:
        pts += [f"rate{b}" for b in TARGETS]
    return pts


def _point_args(point: str) -> tuple[int | None, int | None]:
    """``(quality, bit_rate)`` of an operating point name."""
    if point.startswith("rate"):
        return None, int(point[4:])
    return int(point.lstrip("abcdefghijklmnopqrstuvwxyz")), None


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
    """One setting at one operating point: the session (one keyframe) and the clips."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    data, tracks, names, setting, point, path, model_path = args
    from vsynth.evaluate.stream.compare import measure_encoding
    from vsynth.evaluate.stream.sessions import codec_session
    from vsynth.model import load_model
    from vsynth.npzfile import atomic_write_bytes
    s = SETTINGS[setting]
    quality, bit_rate = _point_args(point)
    model = load_model(model_path)
    inputs = [_clip_inputs(Path(data), Path(tracks), n, model) for n in names]
    clips = [measure_encoding(fr, s, mb, fb, quality, bit_rate, face_mask=m)
             for fr, (mb, fb), m in inputs]
    sess = codec_session([x[0] for x in inputs], [x[1] for x in inputs], s, quality,
                         [x[2] for x in inputs], bit_rate)
    res = {"session": sess, "clips": clips}
    atomic_write_bytes(Path(path), json.dumps(res).encode())
    return res


def run_codecs(a, held, tracks: Path, settings: dict, model_path: Path, model_id: str
               ) -> dict:
    """Encode (or read from the content-keyed cache) every setting x operating point."""
    cache = a.out / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    videos = [sha_file(a.data / "video" / f"{n}.mpg") for n in held]
    tracks_key = [sha_file(tracks / f"{n}.npz") for n in held]
    code = code_hash("vsynth/evaluate/stream")
    out: dict = {s: {} for s in settings}
    todo = []
    for name, s in settings.items():
        for point in codec_points(s):
            k = key_of(setting=name, encoder=s.encoder, options=s.options, point=point,
                       videos=videos, tracks=tracks_key, code=code, model=model_id)
            f = cache / f"codec-{name}-{point}-{k}.json"
            if f.is_file():
                out[name][point] = json.loads(f.read_text())
            else:
                todo.append((str(a.data), str(tracks), held, name, point, str(f),
                             str(model_path)))
    _log(f"video codecs: {len(todo)} setting x point tasks to encode "
         f"({len(held)} clips and their session each)")
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=max(1, a.jobs),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        for args, res in zip(todo, ex.map(_codec_task, todo), strict=True):
            out[args[3]][args[4]] = res
            _log(f"  {args[3]} {args[4]}: session "
                 f"{res['session']['bits'] / res['session']['frames'] * 25:.0f} bit/s "
                 f"({time.time() - t0:.0f} s)")
    return out


def front(points: list[dict], key: str, above: bool) -> list[dict]:
    """The points no cheaper point beats on ``key`` (higher when ``above``, else lower):
    a rate target the encoder's rate control could not keep (a worse picture for more
    bits than a CRF point) is not one of its operating points."""
    out, best = [], None
    for p in sorted(points, key=lambda q: q["bps"]):
        v = p[key]
        if best is None or (v > best if above else v < best):
            out.append(p)
            best = v
    return out


def crossing(points: list[dict], key: str, target: float, above: bool
             ) -> tuple[float | None, bool]:
    """``(rate, clamped)``: the rate where ``key`` crosses ``target`` along the setting's
    best operating points (:func:`front`; log-linear between them), and whether even the
    lowest-rate point meets it (then the rate is that point's: an upper bound of the
    codec's)."""
    from vsynth.evaluate.stream.compare import interpolate_rate
    pts = front(points, key, above)
    r = interpolate_rate(pts, key, target, above)
    if r is None:
        return None, False
    low = pts[0]
    ok = low[key] >= target if above else low[key] <= target
    return r, bool(ok)


def summarise_codecs(codec_res: dict, our_face: float, our_face_3s: float) -> dict:
    """Per setting: rates at our face PSNR and for a living mouth, session / cut-free /
    3 s clips (interpolated log-linearly along all its operating points, by rate), and
    which of them are clamped at the setting's lowest point."""
    from vsynth.evaluate.stream.compare import FROZEN_TARGET, pool
    from vsynth.evaluate.stream.sessions import cut_free
    out = {}
    for name, by_p in codec_res.items():
        if not by_p:
            continue
        sess, free, clips = [], [], []
        for p, r in by_p.items():
            sess.append(dict(pool([r["session"]]), quality=p))
            free.append(dict(cut_free(r["clips"]), quality=p))
            clips.append(dict(pool(r["clips"]), quality=p))

        def rates(points, face):
            return (crossing(points, "psnr_face_db", face, above=True),
                    crossing(points, "mouth_frozen_frac", FROZEN_TARGET, above=False))
        ((ps, psc), (ms, msc)), ((pf, pfc), (mf, mfc)), ((p3, p3c), (m3, m3c)) = (
            rates(sess, our_face), rates(free, our_face), rates(clips, our_face_3s))

        def best(*pairs):
            got = [(r, c) for r, c in pairs if r is not None]
            return min(got) if got else (None, False)
        (bp, bpc), (ba, bac) = best((ps, psc), (pf, pfc)), best((ms, msc), (mf, mfc))
        for pts in (sess, free, clips):
            pts.sort(key=lambda q: q["bps"])
            for q in pts:
                q.pop("motion", None)
        out[name] = {"kind": SETTINGS[name].kind, "options": SETTINGS[name].options,
                     "bps_at_our_face_psnr": bp, "mouth_alive_bps": ba,
                     "floor_clamped": {"psnr": bpc, "mouth_alive": bac},
                     "floor_bps": min(q["bps"] for q in sess),
                     "session": {"bps_at_our_face_psnr": ps, "mouth_alive_bps": ms,
                                 "clamped": [psc, msc]},
                     "cut_free": {"bps_at_our_face_psnr": pf, "mouth_alive_bps": mf,
                                  "clamped": [pfc, mfc]},
                     "clips_3s": {"bps_at_our_face_psnr": p3, "mouth_alive_bps": m3,
                                  "clamped": [p3c, m3c]},
                     "sweep": {"session": sess, "cut_free": free, "clips_3s": clips}}
    return out


# --- the stream -----------------------------------------------------------------------------

def replay_clips(names: list[str], tracks: Path) -> list[tuple]:
    """``(params, converged, landmarks)`` of each clip's track, for the box."""
    from vsynth.fit import load_track
    out = []
    for n in names:
        t = load_track(tracks / f"{n}.npz")
        out.append((np.asarray(t.params, np.float32), np.asarray(t.converged, bool),
                    np.asarray(t.landmarks)))
    return out


def _trim(clips, replay):
    """Tracks cut to the frames their video has (as the quality measure reads them)."""
    return [(p[:len(c.params)], v[:len(c.params)], lm[:len(c.params)])
            for c, (p, v, lm) in zip(clips, replay, strict=True)]


def session_quality(model, renderer, clips, coding, session, refs: dict) -> dict:
    """Quality of what the receiver has for every source frame of ``session``."""
    from vsynth.evaluate.stream.metrics import motion_summary
    from vsynth.evaluate.stream.ratequality import clip_quality
    from vsynth.evaluate.stream.sessions import split
    shown = coding.inverse(session.shown(coding.table.mean))
    q = [clip_quality(model, renderer, c, d, refs.setdefault(c.name, {}))
         for c, d in zip(clips, split(shown, [len(c.params) for c in clips]), strict=True)]
    mo = motion_summary([x["motion"] for x in q], [x["source_motion"] for x in q])
    return {"psnr_loss_db": float(np.mean([x["psnr_loss_db"] for x in q])),
            "psnr_face_db": float(np.mean([x["psnr_face_decoded_db"] for x in q])),
            "psnr_face_unquantised_db": float(np.mean([x["psnr_face_unquantised_db"]
                                                       for x in q])),
            "psnr_facebox_db": float(np.mean([x["psnr_facebox_db"] for x in q])),
            "psnr_mouth_db": float(np.mean([x["psnr_mouth_db"] for x in q])),
            "landmark_rms_added_px": float(np.sqrt(np.mean(
                [x["landmark_rms_added_px"] ** 2 for x in q]))),
            "mouth_frozen_frac": mo["mouth_frozen_frac"],
            "mouth_motion_ratio": mo["mouth_motion_ratio"],
            "per_clip_psnr_loss_db": [x["psnr_loss_db"] for x in q]}


def keyframe_summary(session) -> dict:
    """Where the session's keyframes fell: how many, how many within a bundle after a cut,
    how many cuts had none."""
    kf = session.keyframes()
    near = [any(0 <= k - c < 8 for k in kf) for c in session.cuts]
    return {"keyframes": len(kf), "at_frames": kf, "cuts": session.cuts,
            "cuts_with_keyframe": int(sum(near)), "keyframes_elsewhere": int(sum(
                not any(0 <= k - c < 8 for c in session.cuts) for k in kf if k > 0))}


def stream_sessions(box, held: list[str], tracks: Path, data: Path, bg, curve) -> dict:
    """The shipped box over the held-out session and each clip alone, every byte counted,
    and the quality of what the receiver decoded; the rate/loss curve over ``curve``
    ``link.bitrate`` values."""
    from vsynth.evaluate.stream.metrics import motion_summary, mouth_motion
    from vsynth.pipelines.stream import load_clips
    from vsynth.render import Renderer
    model = box.model
    clips = load_clips(held, data, tracks, bg)
    replay = _trim(clips, replay_clips(held, tracks))
    renderer = Renderer(model, size=clips[0].size)
    refs: dict = {}
    _, coding = box.codings()
    t0 = time.time()
    s = box.session(replay)
    rates = s.rates()
    q = session_quality(model, renderer, clips, coding, s, refs)
    # the unquantised rendering is already in refs (the loss is measured against it)
    q["unquantised_mouth_motion_ratio"] = motion_summary(
        [mouth_motion(refs[c.name]["y"], c.mouth_box) for c in clips],
        [refs[c.name]["source_motion"] for c in clips])["mouth_motion_ratio"]
    _log(f"stream session ({time.time() - t0:.0f} s): {s.seconds:.1f} s, serial "
         f"{rates['serial_bps']:.0f} bit/s, loss {q['psnr_loss_db']:.3f} dB")
    per = [box.session([r]) for r in replay]
    n3 = sum(p.frames for p in per)
    q3 = [session_quality(model, renderer, [c], coding, p, refs)
          for c, p in zip(clips, per, strict=True)]

    def pooled(key):
        return sum(p.rates()[key] * p.seconds for p in per) / (n3 / s.fps)
    fps = coding.table.fps
    out = {"session_s": s.seconds, "frames": s.frames, **rates, **q,
           "packet_latency_ms": (box.capture_settings.link.bundle - 1) / fps * 1000.0,
           "keyframes": keyframe_summary(s), "sender": s.sender, "receiver": s.receiver,
           "frames_not_sent": int((s.index_of < 0).sum()),
           "wire_bps_3s": pooled("wire_bps"), "serial_bps_3s": pooled("serial_bps"),
           "udp_bps_3s": pooled("udp_bps"), "payload_bps_3s": pooled("payload_bps"),
           "psnr_loss_db_3s": float(np.mean([x["psnr_loss_db"] for x in q3])),
           "psnr_face_db_3s": float(np.mean([x["psnr_face_db"] for x in q3]))}
    # The curve: rates of every link.bitrate (cheap), the quality of those in the range
    # and of the nearest one on either side of it (so the curve brackets the range).
    points, sessions = [], {}
    for b in curve:
        cs = box.session(replay, bitrate=b)
        r = cs.rates()
        sessions[b] = cs
        points.append({"link_bitrate": float(b), "serial_bps": r["serial_bps"],
                       "wire_bps": r["wire_bps"], "udp_bps": r["udp_bps"],
                       "payload_bps": r["payload_bps"]})
    points.sort(key=lambda p: p["serial_bps"])
    lo, hi = CURVE_RANGE
    inside = [i for i, p in enumerate(points) if lo <= p["serial_bps"] <= hi]
    if inside:
        inside = list(range(max(0, inside[0] - 1), min(len(points), inside[-1] + 2)))
    for i in inside:
        pt, t0 = points[i], time.time()
        b = pt["link_bitrate"]
        qq = session_quality(model, renderer, clips, box.codings(b)[1], sessions[b], refs)
        pt.update({k: qq[k] for k in ("psnr_loss_db", "psnr_face_db", "psnr_mouth_db",
                                      "mouth_frozen_frac", "landmark_rms_added_px")})
        _log(f"  curve: link.bitrate {b:5.0f}: serial {pt['serial_bps']:6.0f} bit/s, "
             f"loss {qq['psnr_loss_db']:.3f} dB, frozen {qq['mouth_frozen_frac']:.3f} "
             f"({time.time() - t0:.0f} s)")
    out["curve"] = points
    return out


def serial_at_loss(points: list[dict], target: float) -> float | None:
    """The lowest serial rate on the curve whose PSNR loss is at most ``target`` dB
    (log-linear between points)."""
    from vsynth.evaluate.stream.compare import interpolate_rate
    pts = [dict(bps=p["serial_bps"], neg=-p["psnr_loss_db"]) for p in points
           if "psnr_loss_db" in p]
    return interpolate_rate(pts, "neg", -target, above=True) if pts else None


def plot_curve(path: Path, ours: dict, title: str) -> None:
    """Serial bit/s against PSNR loss: the curve, the operating point, 1800 / 1200 lines."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vsynth.npzfile import atomic_write_bytes
    pts = sorted((p for p in ours["curve"] if "psnr_loss_db" in p),
                 key=lambda p: p["serial_bps"])
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    right = max(CURVE_RANGE[1], ours["serial_bps"] * 1.06)
    ax.plot([p["serial_bps"] for p in pts], [p["psnr_loss_db"] for p in pts], "o-",
            color="tab:blue", label="the shipped coding, other link.bitrate (labelled)")
    for p in pts:
        ax.annotate(f"{p['link_bitrate']:.0f}", (p["serial_bps"], p["psnr_loss_db"]),
                    textcoords="offset points", xytext=(4, 4), fontsize=7, color="tab:blue")
    ax.plot([ours["serial_bps"]], [ours["psnr_loss_db"]], "r*", ms=15,
            label=f"operating point (shipped): {ours['serial_bps']:.0f} bit/s, "
                  f"{ours['psnr_loss_db']:.2f} dB")
    for x, text in zip(LINES, ("1800: 2400 baud, 25 % headroom", "1200: 1200 baud"),
                       strict=True):
        ax.axvline(x, color="grey", ls="--", lw=1)
        ax.annotate(text, (x, 0.98), xycoords=("data", "axes fraction"), rotation=90,
                    textcoords="offset points", xytext=(3, 0), va="top", ha="left",
                    fontsize=8, color="grey")
    ax.axhline(TARGET_LOSS, color="green", lw=0.8, ls=":")
    ax.text(right, TARGET_LOSS, f"{TARGET_LOSS} dB target ", ha="right",
            va="bottom", fontsize=8, color="green")
    ax.set_xlim(CURVE_RANGE[0], right)
    top = max([p["psnr_loss_db"] for p in pts
               if CURVE_RANGE[0] <= p["serial_bps"] <= right] + [ours["psnr_loss_db"]])
    ax.set_ylim(0, min(top * 1.08, 12))
    ax.set_xlabel("serial line bit/s (8N1, every byte of the session)")
    ax.set_ylabel("face-region PSNR loss vs unquantised (dB)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())


def attacks(box) -> dict:
    """The four attack figures against ``vsynth-receive``'s pipeline (the shipped
    ``receive.toml``, the link a UDP port) over UDP, the sender as the shipped one."""
    import tempfile
    from dataclasses import replace as dc_replace

    from firmware_host.daemon.keyfile import create_key_file, read_key_file
    from tools.harness.attack import attack_receiver, threaded_receiver
    base = box.receive_settings
    with tempfile.TemporaryDirectory(prefix="vsynth-attack-") as tmp:
        key_file = Path(tmp) / "link.key"
        create_key_file(key_file)

        def start(port):
            cfg = dc_replace(base, link=dc_replace(base.link), output=dc_replace(base.output))
            return threaded_receiver(cfg, port, str(key_file), join_s=10)

        return attack_receiver(start, box.capture.coding.table, read_key_file(key_file),
                               bundle=box.capture_settings.link.bundle)


# --- the former measurement: a refitted coding ------------------------------------------------

def refit(a, held, rest, model_path, model, bg) -> dict:
    """A coding refitted on training clips (``--keyframe-interval``), measured through
    the box with the refitted model; not the shipped configuration."""
    from tools.harness.wire import ShippedBox
    from vsynth.evaluate.stream.report import _jsonable, write_report
    from vsynth.npzfile import atomic_write_bytes
    from vsynth.pipelines.stream import IMPAIRMENTS, run_stream
    step = max(1, len(rest) // max(1, a.train))
    a.train_names = rest[::step][: a.train]
    ensure_tracks(a.train_names, a.data, a.tracks, model_path, model.model_id, a.jobs)
    a.model, a.bundle, a.background = model_path, a.bundle_shipped, bg
    a.impairments = IMPAIRMENTS[1:2] if a.quick else (IMPAIRMENTS[1], IMPAIRMENTS[4],
                                                      IMPAIRMENTS[6])
    skey = key_of(code=code_hash("vsynth/codec", "vsynth/evaluate/stream", "vsynth/render",
                                 "vsynth/pipelines"),
                  model=model.model_id, held=held, train=a.train_names,
                  tracks=[sha_file(a.tracks / f"{n}.npz") for n in held + a.train_names],
                  calibrate=a.calibrate_tracks, kf=a.keyframe_interval, bundle=a.bundle,
                  offset=a.quant_offset, target=a.target_loss, quality=a.quality_clips,
                  curve=list(REFIT_CURVE), impairments=list(a.impairments))
    cached = a.out / f"stream-{skey}.json"
    if cached.is_file():
        stream = json.loads(cached.read_text())
        _log(f"refit: reusing {cached}")
    else:
        stream = run_stream(a, held, rest, REFIT_CURVE, 1300.0)
        atomic_write_bytes(cached, json.dumps(stream, default=_jsonable).encode())
    write_report(a.out, stream, {}, held)
    rbox = ShippedBox(a.capture_config, a.receive_config,
                      model=stream["coding"]["model_file"], work=a.out / "refit-box")
    s = rbox.session(replay_clips(held, a.tracks))
    r = s.rates()
    op = stream["operating"]
    return {"shipped": False, "table_hash": stream["coding"]["table_hash"],
            "keyframe_interval": a.keyframe_interval, "train_clips": len(a.train_names),
            "serial_bps": r["serial_bps"], "wire_bps": r["wire_bps"],
            "udp_bps": r["udp_bps"], "payload_bps": r["payload_bps"],
            "psnr_loss_db_3s": op["psnr_loss_db"], "payload_bps_3s": op["payload_bps"],
            "keyframes": keyframe_summary(s)["keyframes"]}


# --- main -----------------------------------------------------------------------------------

def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="GRID s1 folder (video/*.mpg)")
    ap.add_argument("--model", type=Path, default=None,
                    help="face model for both daemons (default: the configs' [model] path, "
                         "the bundled one; another one is not the shipped box)")
    ap.add_argument("--capture-config", type=Path, default=SHIPPED_CONFIGS[0])
    ap.add_argument("--receive-config", type=Path, default=SHIPPED_CONFIGS[1])
    ap.add_argument("--out", type=Path, default=Path("/tmp/vsynth-rate"))
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--offset", type=int, default=7)
    ap.add_argument("--clip", action="append", default=None, metavar="NAME",
                    help="a session clip (repeat; instead of --clips/--offset); a clip the "
                         "model learned from is refused (exit 2)")
    ap.add_argument("--plot", type=Path, default=None,
                    help="write the rate/loss curve as a PNG here (e.g. docs/rate_loss.png)")
    ap.add_argument("--no-curve", action="store_true", help="skip the rate/loss curve")
    ap.add_argument("--codecs", default=None, metavar="NAME,...",
                    help=f"codec settings to compare (default all: {','.join(SETTINGS)}; "
                         "--quick: x264-veryfast)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: 3 clips, one codec setting, a short curve")
    g = ap.add_argument_group("--refit: the former measurement (not the shipped box)")
    g.add_argument("--refit", action="store_true",
                   help="also refit a coding on training clips and measure it (own keys)")
    g.add_argument("--train", type=int, default=40, help="training tracks")
    g.add_argument("--calibrate-tracks", type=int, default=20,
                   help="training tracks the rate calibration codes")
    g.add_argument("--keyframe-interval", type=int, default=750)
    g.add_argument("--quant-offset", type=float, default=QUANT_OFFSET)
    g.add_argument("--target-loss", type=float, default=TARGET_LOSS)
    g.add_argument("--quality-clips", type=int, default=8)
    a = ap.parse_args(argv)
    names = a.codecs.split(",") if a.codecs else list(QUICK if a.quick else SETTINGS)
    bad = [n for n in names if n not in SETTINGS]
    if bad:
        ap.error(f"unknown codec settings {bad} (known: {', '.join(SETTINGS)})")
    a.codec_settings = {n: SETTINGS[n] for n in names}
    if a.quick:
        a.clips, a.train, a.calibrate_tracks, a.quality_clips = 3, 8, 4, 2
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    from firmware_host.capture.settings import CaptureSettings
    from firmware_host.daemon.config import load_settings
    from tools.harness.wire import ShippedBox
    from vsynth.evaluate.stream.report import _jsonable
    from vsynth.model import load_model
    from vsynth.model.provenance import clips_seen
    from vsynth.npzfile import atomic_write_bytes
    from vsynth.paths import model_path as resolve_model
    from vsynth.pipelines.stream import speaker_background
    t_start = time.time()
    model_path = Path(a.model) if a.model else Path(resolve_model(
        load_settings([a.capture_config], CaptureSettings).model.path))
    model = load_model(model_path)
    names = clip_names(a.data)
    try:
        held, rest = select_clips(names, model, a.clips, a.offset, a.clip)
    except LearnedClip as e:
        print(e.message, file=sys.stderr)
        return 2
    overlap = len(set(held) & clips_seen(model))
    # The box measured (the configs given, --model), and the daemons as shipped.
    box = ShippedBox(a.capture_config, a.receive_config, model=a.model, work=a.out / "box")
    as_shipped = a.model is None and all(
        Path(x).read_bytes() == Path(y).read_bytes()
        for x, y in zip(box.configs, SHIPPED_CONFIGS, strict=True))
    daemons = box if as_shipped else ShippedBox(work=a.out / "box-shipped")
    measured, shipped_hashes = box.table_hashes, daemons.table_hashes
    shipped = as_shipped and len(set(measured.values()) | set(shipped_hashes.values())) == 1
    if box.model.model_id != model.model_id:
        raise SystemExit(f"the daemons load model {box.model.model_id}, not {model_path}")
    a.tracks = a.out / f"tracks-{key_of(model=model.model_id, code=code_hash('vsynth/fit'))}"
    _log("session clips (held out from the model):", " ".join(held))
    _log(f"tables: measured {measured}, the shipped daemons' {shipped_hashes}: shipped "
         f"{str(shipped).lower()}")
    ensure_tracks(held, a.data, a.tracks, model_path, model.model_id, a.jobs)
    bg = speaker_background(a.data / "video" / f"{held[0]}.mpg")
    op = box.capture_settings.link.bitrate
    curve = () if a.no_curve else (CURVE[::3] + (op,) if a.quick else CURVE)
    ours = stream_sessions(box, held, a.tracks, a.data, bg, curve)
    codec_res = run_codecs(a, held, a.tracks, a.codec_settings, model_path, model.model_id)
    codecs = summarise_codecs(codec_res, ours["psnr_face_db"], ours["psnr_face_db_3s"])
    t0 = time.time()
    att = attacks(box)
    _log(f"attacks ({time.time() - t0:.0f} s): {att}")
    ser, ser3 = ours["serial_bps"], ours["serial_bps_3s"]

    def cheapest(part, key):
        got = [c[part][key] if part else c[key] for c in codecs.values()]
        got = [x for x in got if x]
        return min(got) if got else None
    at_psnr, alive = cheapest(None, "bps_at_our_face_psnr"), cheapest(None, "mouth_alive_bps")
    at3, al3 = (cheapest("clips_3s", "bps_at_our_face_psnr"),
                cheapest("clips_3s", "mouth_alive_bps"))
    clamped = any(c["floor_clamped"]["psnr"] or c["floor_clamped"]["mouth_alive"]
                  for c in codecs.values())
    lk = box.capture_settings.link
    comps = {k: {"bytes": v["bytes"], "serial_bps": round(v["serial_bps"], 1),
                 "share": round(v["share"], 4)} for k, v in ours["components"].items()}
    summary = {
        "wire_bps": ours["wire_bps"], "serial_bps": ser, "payload_bps": ours["payload_bps"],
        "back_bps": ours["back_bps"], "psnr_loss_db": ours["psnr_loss_db"],
        "packet_latency_ms": ours["packet_latency_ms"], "session_s": ours["session_s"],
        "codec_bps_at_our_face_psnr_min": at_psnr,
        "psnr_ratio": at_psnr / ser if at_psnr else None,
        "codec_mouth_alive_bps_min": alive,
        "mouth_alive_ratio": alive / ser if alive else None,
        **{k: att[k] for k in ("forged_accepted", "replayed_accepted", "reply_hijacked",
                               "clock_step_recovery_s")},
        "our_face_psnr_db": ours["psnr_face_db"],
        "wire_bps_3s": ours["wire_bps_3s"], "serial_bps_3s": ser3,
        "payload_bps_3s": ours["payload_bps_3s"],
        "psnr_loss_db_3s": ours["psnr_loss_db_3s"],
        "codec_bps_at_our_face_psnr_min_3s": at3,
        "codec_mouth_alive_bps_min_3s": al3,
        "psnr_ratio_3s": at3 / ser3 if at3 else None,
        "mouth_alive_ratio_3s": al3 / ser3 if al3 else None,
        "shipped": shipped, "heldout_overlap": overlap,
        "coding_fit_overlap": coding_fit_overlap(held, names, model_path),
        "udp_bps": ours["udp_bps"], "back_serial_bps": ours["back_serial_bps"],
        "stream_frozen_mouth_frac": ours["mouth_frozen_frac"],
        "stream_mouth_motion_ratio": ours["mouth_motion_ratio"],
        "unquantised_mouth_motion_ratio": ours["unquantised_mouth_motion_ratio"],
        "codec_floor_clamped": clamped,
        "serial_bps_at_0p5db": serial_at_loss(ours["curve"], TARGET_LOSS),
        "keyframes": {k: ours["keyframes"][k] for k in ("keyframes", "cuts_with_keyframe",
                                                        "keyframes_elsewhere")},
        "wire_components": comps,
        "codecs": {n: {k: c[k] for k in ("bps_at_our_face_psnr", "mouth_alive_bps",
                                          "floor_clamped", "floor_bps", "session",
                                          "cut_free", "clips_3s")}
                   for n, c in codecs.items()},
        "curve": [{k: round(v, 3) for k, v in p.items()} for p in ours["curve"]
                  if "psnr_loss_db" in p],
        "settings": {"bundle": lk.bundle, "timestamps": lk.timestamps,
                     "hello_interval": lk.hello_interval, "link_bitrate": lk.bitrate,
                     "link": lk.url, "table_hash": measured["capture"],
                     "shipped_table_hash": shipped_hashes["capture"],
                     "coding_build": box.capture.coding.build,
                     "auth": "HMAC-SHA256, 4-byte FRAMES tags, 16-byte control tags"
                     if box.capture.packetiser.auth else "none",
                     "clips": held, "quick": a.quick, "codecs": list(a.codec_settings),
                     "configs": [str(p) for p in box.configs]},
    }
    if a.refit:
        a.bundle_shipped = lk.bundle
        summary["refit"] = refit(a, held, rest, model_path, model, bg)
    if a.plot and ours["curve"]:
        plot_curve(a.plot, ours, f"the shipped box, {len(held)} held-out GRID s1 clips "
                   f"back to back ({ours['session_s']:.0f} s, {len(held) - 1} cuts), "
                   f"table {measured['capture']}")
        _log(f"rate/loss curve: {a.plot}")
    atomic_write_bytes(a.out / "results_wire.json",
                       json.dumps({"summary": summary, "stream_session": ours,
                                   "codecs": codecs, "attacks": att},
                                  indent=1, default=_jsonable).encode())
    _print_tables(summary, codecs)
    _log(f"done in {time.time() - t_start:.0f} s")
    print(json.dumps(summary, default=_jsonable))
    return 0


def _print_tables(summary: dict, codecs: dict) -> None:
    _log("the wire, serial line (8N1) bit/s by component:")
    for k, v in summary["wire_components"].items():
        _log(f"  {k:<18} {v['serial_bps']:8.1f}  {100 * v['share']:5.1f} %")
    _log(f"  {'total':<18} {summary['serial_bps']:8.1f}   (wire {summary['wire_bps']:.0f}, "
         f"UDP {summary['udp_bps']:.0f}, back {summary['back_bps']:.0f})")
    _log("rate/loss curve: link.bitrate -> serial bit/s, PSNR loss, frozen mouth")
    for p in summary["curve"]:
        _log(f"  {p['link_bitrate']:6.0f} {p['serial_bps']:8.0f} {p['psnr_loss_db']:7.3f} dB "
             f"{p['mouth_frozen_frac']:6.3f}")
    for n, c in codecs.items():
        _log(f"  {n:<14} at our face PSNR {c['bps_at_our_face_psnr']}, mouth alive "
             f"{c['mouth_alive_bps']}, clamped {c['floor_clamped']} (session "
             f"{c['session']}, cut-free {c['cut_free']}, 3 s {c['clips_3s']})")


if __name__ == "__main__":
    sys.exit(main())
