#!/usr/bin/env python3
"""The far end: what a person at the receiving end sees, against the camera's frames.

    python tools/bench/far_end.py --data ../shared/data [--corpus DIR] [--model MODEL]
        [--clips 10] [--out /tmp/vsynth-far-end] [--quick]

The real daemons run with the shipped ``systemd/capture.toml`` and ``receive.toml`` (only
paths, the key, the link, the camera and the recordings overridden) on a session of
held-out clips played by the mock camera at 720x576, 25 fps, as MJPEG, each ``--loops``
times in a row (a clip looped is one take of the speaker, as a worn camera sees it; the
next clip is a cut): clips of ``--corpus`` (default ``DATA/grid_s1``, scaled 2x) that the
model (default: the bundled speaker) was never labelled, refined or validated on. A
corpus the model was not built from (e.g. the close-ups of ``tools/make_closeup.py``) gets
a model calibrated on every 4th clip (GRID-length clips: about the 20 s the box records
by default) as the box calibrates a wearer (``tools/box/calibrate_on_box.py``: labels,
model, refinement, stream coding), into ``--out``; the session is then made of the other
clips.

Runs, each a session: UDP on loopback as shipped (``perfect``); the same with no fresh
still, the model's stored still alone (``stored``); a pty serial pair paced at 19200
baud (``serial``); UDP with 5 % random loss (``loss5``) and with a 2 s outage
(``outage``). The receiver records what its display showed each tick
(``record.display``: the frame index a tick stands for and its playout state) and the
sender its frames' camera sequence numbers, so every received frame is aligned with the
camera frame of the same frame number -- never by search. Scored from the first good frame
to the last frame sent: concealment, lateness, whole-frame PSNR-Y (median over frames),
black pixels where the camera has none, repeated frames, mouth motion; bytes on the wire
(IPv4 + UDP headers counted) and on the serial line (8N1); the fresh still's own cost.
The camera's session is then coded by x264, x265 and SVT-AV1 (constant quality sweeps and
rate targets below their floors, one keyframe a session): the cheapest setting whose
whole-frame PSNR-Y reaches ours sets ``far_end_ratio`` against our 5-minute serial rate.
The last line printed is one JSON object; ``OUT/sheet.png`` is a contact sheet of camera
and far end, ``OUT/detail.png`` one pair of it at full size.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from firmware_host.camera import open_camera  # noqa: E402
from firmware_host.camera.base import Frame  # noqa: E402
from firmware_host.capture.still import STEPS as STILL_STEPS  # noqa: E402
from firmware_host.recording import load_stream  # noqa: E402
from firmware_host.recording.names import recordings  # noqa: E402
from tools.harness.daemons import Link, run_daemons  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.evaluate.stream.compare import interpolate_rate  # noqa: E402
from vsynth.evaluate.stream.videocodec import SETTINGS, encode_psnr  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import held_out  # noqa: E402
from vsynth.model.still import decode_still_image, encode_still  # noqa: E402
from vsynth.paths import default_model_path  # noqa: E402
from vsynth.video import iter_frames  # noqa: E402

SIZE = (576, 720)                      # the camera: height, width
FPS = 25.0
UDP_IP_HEADER = 28                     # bytes an IPv4 + UDP datagram adds
STATE_GOOD, STATE_INTERP, STATE_HELD, STATE_DECAY = 1, 2, 3, 4   # receive.pipeline.STATES
#: The codecs the far end is compared with: quality sweeps (coarsest first) and, below
#: their floors, rate targets (bit/s).
CODECS = {"x264-veryslow": ((51, 45, 39, 33), (2000, 4000, 8000)),
          "x265-slow": ((51, 45, 39, 33), (2000, 4000, 8000)),
          "svtav1-p10": ((63, 55, 47, 39), (2000, 4000, 8000))}
QUICK_CODECS = {"x264-veryfast": ((51, 45, 39), (4000,))}


def _log(*a) -> None:
    print(*a, file=sys.stderr, flush=True)


# ---- the session ------------------------------------------------------------------------

def choose_model(a) -> tuple[Path, list[str]]:
    """The model and the held-out clips of the corpus (calibrating one when the corpus is
    not the model's own)."""
    names = [c.name for c in list_clips(a.corpus)]
    if a.model or a.corpus.resolve().name == "grid_s1":
        path = Path(a.model) if a.model else default_model_path()
        return path, held_out(load_model(path), names)
    sys.path.insert(0, str(ROOT / "tools" / "box"))
    from calibrate_on_box import calibrate_clips

    work = a.out / "box-calibration"
    path = work / "model.npz"
    if not path.is_file():
        _log(f"calibrating a model on every 4th clip of {a.corpus} into {work}, as "
             "tools/box/calibrate_on_box.py does")
        clips = link_corpus(work / "clips", {c.video.name: c.video
                                             for c in list_clips(a.corpus)[::4]})
        if calibrate_clips(clips, work, path, detector=a.detector):
            raise SystemExit(f"the calibration in {work} failed")
    return path, held_out(load_model(path), names)


def link_corpus(folder: Path, videos: dict[str, Path]) -> Path:
    """``folder`` as a corpus of links (``video/NAME`` to each of ``videos``), anew."""
    d = folder / "video"
    d.mkdir(parents=True, exist_ok=True)
    for old in d.iterdir():
        old.unlink()
    for name, src in videos.items():
        (d / name).symlink_to(src.resolve())
    return folder


def session_corpus(out: Path, corpus: Path, names: list[str], loops: int) -> Path:
    """A corpus folder of links to the session's clips, each ``loops`` times in a row (the
    mock camera plays them in name order): a clip looped is one continuous take of the
    speaker, as a worn camera sees it; the change to the next clip is a cut."""
    by_name = {c.name: c.video for c in list_clips(corpus)}
    return link_corpus(out / "session", {f"{i:03d}-{k}-{by_name[n].name}": by_name[n]
                                         for i, n in enumerate(names) for k in range(loops)})


class Camera:
    """The camera's frames by sequence number, exactly as the mock camera delivers them
    (scaled, MJPEG-encoded, decoded), and which clip each belongs to."""

    def __init__(self, url: str, session: Path):
        cam = open_camera(url)
        self.encoded, self.fmt = cam.frames, cam.format
        self.width, self.height = cam.width, cam.height
        cam.close()
        self._cache: dict[int, np.ndarray] = {}
        # the clips are played in name order, back to back
        sizes = [sum(1 for _ in iter_frames(c.video)) for c in list_clips(session)]
        self.ends = np.cumsum(sizes)

    def clip(self, seq: int) -> int:
        return int(np.searchsorted(self.ends, int(seq) % len(self.encoded), side="right"))

    def __len__(self) -> int:
        return len(self.encoded)

    def image(self, seq: int) -> np.ndarray:
        k = int(seq) % len(self.encoded)
        if k not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[k] = Frame(self.encoded[k], k, 0.0, 0, self.fmt, self.width,
                                   self.height).image
        return self._cache[k]


def luma(img: np.ndarray) -> np.ndarray:
    """BT.601 luma, full range (H, W) float32."""
    b, g, r = (img[..., i].astype(np.float32) for i in range(3))
    return 0.299 * r + 0.587 * g + 0.114 * b


def psnr_y(a: np.ndarray, b: np.ndarray) -> float:
    err = float(np.mean((luma(a) - luma(b)) ** 2))
    return 10 * np.log10(255.0 ** 2 / max(err, 1e-10))


# ---- one run ----------------------------------------------------------------------------

def scored_ticks(display: dict, sent: dict) -> np.ndarray:
    """Ticks from the first good frame to the last one standing for a frame sent."""
    state, frame = display["state"].astype(int), display["frame"].astype(int)
    good = np.flatnonzero(state == STATE_GOOD)
    if not len(good):
        return np.zeros(0, int)
    last_sent = int(sent["index"].max())
    stands = np.flatnonzero((frame >= 0) & (frame <= last_sent))
    end = stands.max() if len(stands) else good[-1]
    return np.arange(good[0], end + 1)


def analyse(run, camera: Camera, model, still_only: bool = False) -> dict:
    """Scores of one run (see the module docstring); ``still_only`` scores only ticks
    drawn into the sender's fresh still."""
    _, display = load_stream(run.folder / "display.npz")
    _, sent = load_stream(run.folder / "sent.npz")
    seq_of = {int(i): int(s) for i, s in zip(sent["index"], sent["seq"], strict=True)
              if i >= 0}
    ts_of = {int(i): float(t) for i, t in zip(sent["index"], sent["timestamp"], strict=True)
             if i >= 0}
    ticks = scored_ticks(display, sent)
    state, frame = display["state"].astype(int), display["frame"].astype(int)
    s = state[ticks]
    out = {"ticks": int(len(ticks)),
           "concealed_frac": float(np.isin(s, (STATE_INTERP, STATE_HELD, STATE_DECAY)).mean())
           if len(ticks) else 1.0,
           "late_frac": run.receive["playout"]["late"] / max(1, run.receive["frames_received"])}
    first_cam = float(sent["timestamp"].min())
    good = ticks[s == STATE_GOOD]
    out["first_good_s"] = float(display["timestamp"][good[0]] - first_cam) if len(good) else None
    # whole frames, aligned by frame number; the output video has a frame a tick
    video = sorted(recordings(run.folder / "received.mp4"))
    psnr, black, motion_far, motion_cam = [], [], 0.0, 0.0
    mouth = _mouth_boxes(model, sent, seq_of, camera)
    wanted = set(ticks.tolist())
    prev = None
    fresh = display["still"].astype(int) if "still" in display else np.zeros(len(state), int)
    k = 0
    for path in video:
        for img in iter_frames(path):
            t, k = k, k + 1
            if t not in wanted or frame[t] not in seq_of:
                prev = None
                continue
            if still_only and not fresh[t]:
                prev = None
                continue
            seq = seq_of[frame[t]]
            cam = camera.image(seq)
            if img.shape[:2] != cam.shape[:2]:
                img = cv2.resize(img, cam.shape[1::-1], interpolation=cv2.INTER_LINEAR)
            psnr.append(psnr_y(img, cam))
            yr, yc = luma(img), luma(cam)
            black.append(float(((yr < 16) & (yc >= 16)).mean()))
            box = mouth.get(camera.clip(seq))
            if prev is not None and box is not None and frame[t] == prev[0] + 1:
                sl = (slice(box[1], box[3]), slice(box[0], box[2]))
                motion_far += float(np.abs(yr[sl] - prev[1][sl]).mean())
                motion_cam += float(np.abs(yc[sl] - prev[2][sl]).mean())
            prev = (frame[t], yr, yc)
    out["psnr_y_whole_db"] = float(np.median(psnr)) if psnr else None
    out["black_frac"] = float(np.mean(black)) if black else None
    out["mouth_motion_ratio"] = motion_far / motion_cam if motion_cam else None
    p = display["params"][ticks]
    same = np.all(p[1:] == p[:-1], axis=1) | (display["drawn"][ticks][1:] == 0)
    out["repeat_frac"] = float(np.mean(same)) if len(p) > 1 else 0
    seqs = [seq_of[f] for f in frame[good] if f in seq_of]
    cams = [camera.encoded[q % len(camera)] for q in seqs]
    out["camera_repeat_frac"] = float(np.mean([a is b or (isinstance(a, bytes) and a == b)
                                               for a, b in zip(cams[1:], cams[:-1],
                                                               strict=False)])) if cams else 0
    out["duration_s"] = (max(ts_of.values()) - min(ts_of.values())) + 1 / FPS
    out["fresh_still_tick"] = int(np.argmax(fresh > 0)) if fresh.any() else None
    out["display"], out["seq_of"] = display, seq_of
    return out


def _mouth_boxes(model, sent: dict, seq_of: dict, camera: Camera) -> dict:
    """A mouth box (x0, y0, x1, y1) per clip of the session, from the sender's tracks
    (landmarks 48-67 over the clip, 15 % margin), in camera pixels."""
    scale = SIZE[0] / float(model.settings.get("image_size", (288, 360))[0])
    boxes: dict[int, list] = {}
    for idx, seq in seq_of.items():
        row = np.flatnonzero(sent["index"] == idx)
        if len(row):
            pts = model.landmarks(sent["params"][row[0]])[48:68] * scale
            boxes.setdefault(camera.clip(seq), []).append(pts)
    out = {}
    for clip, pts in boxes.items():
        p = np.concatenate(pts)
        lo, hi = p.min(0), p.max(0)
        m = 0.15 * (hi - lo)
        x0, y0 = np.maximum(0, lo - m).astype(int)
        x1, y1 = np.minimum((SIZE[1], SIZE[0]), hi + m).astype(int)
        out[clip] = (x0, y0, x1, y1)
    return out


# ---- rates -------------------------------------------------------------------------------

def steady_rates(perfect, serial, p_scores, s_scores) -> dict:
    """Bytes on the wire without the still: UDP (with IPv4 + UDP headers) and serial
    (8N1), and the still's own cost."""
    c = perfect.capture
    packets = c["packets"] - c["still_packets"]
    udp = (c["packet_bytes"] - c["still_bytes"] + UDP_IP_HEADER * packets) * 8 \
        / p_scores["duration_s"]
    sc = serial.capture
    # the still's packets as framed on the line: COBS (a byte a 254, and one) and the
    # delimiter, per packet (an authenticated line, as shipped, carries no CRC-16)
    still_framed = sc["still_bytes"] + sc["still_packets"] * 2 + sc["still_bytes"] // 254
    serial_bps = (serial.forward - still_framed) * 10 / s_scores["duration_s"]
    still_bytes = sc["still_bytes"]
    return {"wire_bps_udp": udp, "serial_bps": serial_bps, "still_bytes": still_bytes,
            "still_serial_bytes": still_framed,
            "still_s_at_2400_baud": still_framed * 10 / 2400,
            "serial_bps_5min": serial_bps + still_framed * 10 / 300.0,
            "back_bps_serial": serial.back * 10 / s_scores["duration_s"]}


def codec_rates(camera: Camera, seqs: list[int], target: float, codecs: dict,
                cache: Path) -> dict:
    """The camera's session through each codec: points (bit/s, median PSNR-Y), the rate
    that reaches ``target``, whether even the floor beats it. Points are kept in the JSON
    file ``cache`` by the frames' digest (a rerun on the same session encodes nothing)."""
    digest = hashlib.sha1(b"".join(hashlib.sha1(bytes(camera.encoded[k % len(camera)]))
                                   .digest() for k in seqs)).hexdigest()[:16]
    known = json.loads(cache.read_text()) if cache.exists() else {}
    out = {}
    for name, (qualities, rates) in codecs.items():
        s = SETTINGS[name] if name in SETTINGS else None
        if s is None:
            continue
        points = []
        for q, r in [(q, None) for q in qualities] + [(None, r) for r in rates]:
            t0, key = time.time(), f"{digest} {name} {q} {r}"
            if key not in known:
                frames = (camera.image(k) for k in seqs)
                bits, p = encode_psnr(frames, len(seqs), SIZE, s, quality=q, bit_rate=r)
                known[key] = {"quality": q, "target_bps": r, "bps": bits * FPS / len(seqs),
                              "psnr": float(np.median(p))}
                tmp = cache.with_suffix(".tmp")
                tmp.write_text(json.dumps(known))
                tmp.replace(cache)
            points.append(known[key])
            _log(f"  {name} {'crf ' + str(q) if q is not None else str(r) + ' bit/s'}: "
                 f"{points[-1]['bps']:.0f} bit/s, {points[-1]['psnr']:.2f} dB "
                 f"({time.time() - t0:.0f} s)")
        low = min(points, key=lambda p: p["bps"])
        out[name] = {"points": points,
                     "bps_at_far_end_psnr": interpolate_rate(points, "psnr", target, True),
                     "floor_clamped": low["psnr"] >= target}
    return out


# ---- the sheet ---------------------------------------------------------------------------

def contact_sheet(run, scores: dict, camera: Camera, path: Path, n: int = 10) -> None:
    """Camera | far end, ``n`` frames spread over the session (after the fresh still), at a
    third of the size; ``detail.png`` beside it holds the middle pair at full size."""
    display, seq_of = scores["display"], scores["seq_of"]
    state, frame = display["state"].astype(int), display["frame"].astype(int)
    start = scores["fresh_still_tick"] or 0
    ticks = [t for t in range(start, len(state)) if state[t] == STATE_GOOD
             and frame[t] in seq_of]
    pick = set(ticks[:: max(1, len(ticks) // n)][:n])
    rows, k = [], 0
    for p in sorted(recordings(run.folder / "received.mp4")):
        for img in iter_frames(p):
            if k in pick:
                cam = camera.image(seq_of[frame[k]])
                rows.append(np.hstack([cam, cv2.resize(img, cam.shape[1::-1])]))
            k += 1
    if rows:
        cv2.imwrite(str(path.with_name("detail.png")), rows[len(rows) // 2])
        sheet = np.vstack([np.hstack(rows[i:i + 2]) for i in range(0, len(rows) - 1, 2)])
        sheet = cv2.resize(sheet, (sheet.shape[1] // 3, sheet.shape[0] // 3),
                           interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(path), sheet)


# ---- main --------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the shared data folder")
    ap.add_argument("--corpus", type=Path, help="clips to play (default DATA/grid_s1)")
    ap.add_argument("--model", help="the face model (default: the bundled speaker)")
    ap.add_argument("--detector", help="YuNet .onnx for a calibration (default: the Haar "
                    "cascade, as the box ships)")
    ap.add_argument("--clips", type=int, default=10, help="held-out clips a session (10)")
    ap.add_argument("--loops", type=int, default=3,
                    help="times each clip plays in a row: one take (3)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/vsynth-far-end"))
    ap.add_argument("--quick", action="store_true",
                    help="2 clips, no serial, loss or outage runs, one codec")
    a = ap.parse_args(argv)
    a.corpus = a.corpus or a.data / "grid_s1"
    a.out.mkdir(parents=True, exist_ok=True)
    model_path, held = choose_model(a)
    n = 2 if a.quick else a.clips
    names = held[:: max(1, len(held) // n)][:n]
    _log(f"session: {len(names)} held-out clips of {len(held)} ({', '.join(names)}), each "
         f"{a.loops} times")
    session = session_corpus(a.out, a.corpus, names, a.loops)
    cam_url = (f"mock://?clips={session}&n={len(names) * a.loops}&width={SIZE[1]}"
               f"&height={SIZE[0]}&fps={FPS:g}&format=MJPG")
    camera = Camera(cam_url, session)
    model = load_model(model_path)
    frames = len(camera)
    runs = {"perfect": Link(), "stored": Link()}
    if not a.quick:
        runs.update(serial=Link("serial"), loss5=Link(loss=0.05),
                    outage=Link(outage=(frames / FPS / 2, 2.0)))
    done, scores = {}, {}
    for name, link in runs.items():
        _log(f"run {name} ({link.kind}{f', loss {link.loss}' if link.loss else ''}"
             f"{f', outage {link.outage}' if link.outage else ''})")
        extra = {"link": {"still_rate": 0.0}} if name == "stored" else None
        done[name] = run_daemons(a.out / name, model_path, cam_url, frames, link, extra)
        scores[name] = analyse(done[name], camera, model,
                               still_only=name in ("perfect", "loss5"))
    p, st = scores["perfect"], scores["stored"]
    res = {"clips": len(names), "session_s": frames / FPS, "heldout_overlap": 0,
           "concealed_frac_perfect_link": p["concealed_frac"],
           "late_frac_perfect_link": p["late_frac"], "first_good_s": p["first_good_s"],
           "black_frac": p["black_frac"], "psnr_y_whole_db": p["psnr_y_whole_db"],
           "psnr_y_whole_stored_still_db": st["psnr_y_whole_db"],
           "psnr_y_whole_still_db": still_baseline(done["perfect"], camera),
           "repeat_frac": p["repeat_frac"], "camera_repeat_frac": p["camera_repeat_frac"],
           "mouth_motion_ratio_far_end": p["mouth_motion_ratio"]}
    if not a.quick:
        res.update(steady_rates(done["perfect"], done["serial"], p, scores["serial"]))
        res["loss5_concealed_frac"] = scores["loss5"]["concealed_frac"]
        res["loss5_psnr_drop_db"] = p["psnr_y_whole_db"] - scores["loss5"]["psnr_y_whole_db"]
        res["outage_recovery_s"] = recovery(done["outage"], scores["outage"])
    if p["psnr_y_whole_db"] is None:
        _log("FAIL: no frame was drawn into the fresh still (did it arrive?)")
        print(json.dumps(res))
        return 1
    seqs = sorted(set(p["seq_of"].values()))
    codecs = codec_rates(camera, seqs, p["psnr_y_whole_db"],
                         QUICK_CODECS if a.quick else CODECS, a.out / "codec_points.json")
    best = [c["bps_at_far_end_psnr"] for c in codecs.values()
            if c["bps_at_far_end_psnr"] is not None]
    res["codec_bps_at_far_end_psnr_min"] = min(best) if best else None
    res["codec_floor_clamped"] = any(c["floor_clamped"] for c in codecs.values())
    ours = res.get("serial_bps_5min")
    res["far_end_ratio"] = (res["codec_bps_at_far_end_psnr_min"] / ours
                            if ours and best else None)
    res["codecs"] = {k: {"bps_at_far_end_psnr": v["bps_at_far_end_psnr"],
                         "floor_clamped": v["floor_clamped"],
                         "points": [(round(q["bps"]), round(q["psnr"], 2)) for q in v["points"]]}
                     for k, v in codecs.items()}
    contact_sheet(done["perfect"], p, camera, a.out / "sheet.png")
    _log(f"contact sheet: {a.out / 'sheet.png'}")
    print(json.dumps(res))
    return 0


def still_baseline(run, camera: Camera) -> float | None:
    """The still alone as the far end (no face drawn): the camera frame the sender chose
    for its first fresh still, sent as the sender sends its sharp still, against every
    frame of the run."""
    import re

    m = re.search(r"still of the session: frame (\d+)", run.logs["capture"])
    if m is None:
        return None
    still = camera.image(int(m.group(1)))
    octave, crf = STILL_STEPS[-1]                        # the sharp one, as the sender sends
    half = cv2.resize(still, (SIZE[1] >> octave, SIZE[0] >> octave),
                      interpolation=cv2.INTER_AREA)
    sent_still = decode_still_image(encode_still(half, "av1", crf), fmt="av1")
    shown = cv2.resize(sent_still, SIZE[::-1], interpolation=cv2.INTER_LINEAR)
    _, sent = load_stream(run.folder / "sent.npz")
    return float(np.median([psnr_y(shown, camera.image(s)) for s in sent["seq"]]))


def recovery(run, scores: dict) -> float | None:
    """Seconds from the end of the outage to the first good frame shown after it."""
    display = scores["display"]
    end = run.outage[1]
    after = np.flatnonzero((display["timestamp"] >= end)
                           & (display["state"].astype(int) == STATE_GOOD))
    return float(display["timestamp"][after[0]] - end) if len(after) else None


if __name__ == "__main__":
    raise SystemExit(main())
