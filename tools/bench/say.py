#!/usr/bin/env python3
"""Benchmark `vsynth say`: speed, audio, intelligibility, audio-visual sync, head motion
and blinks.

    python tools/bench/say.py [--model M --codebook C] [--repeats 5] [--cli-repeats 5]
                              [--voice VOICE] [--data GRID_DIR]

Runs on the bundled speaker (or the model and codebook given) and the default voice (or
``--voice``); needs no corpus.

- ``voice``, ``timing_source``: the default voice and where its phone timing comes from
  (``voice``: its own phoneme durations; ``alignment``: pocketsphinx on its audio).
- ``say_cli_s_median``: the whole ``vsynth say SENTENCE -o out.mp4`` process (a 3.4 s
  video: start-up, imports, loading speaker and voice, speaking, rendering, encoding),
  median wall time over ``--cli-repeats`` runs; ``say_cli_cpu_s_median`` its CPU time
  (user + system), which depends less on the machine's other load (``load_avg``).
- ``say_3s_total_s``: text to finished MP4 with the voice's audio (voice, synthesis, head
  motion, rendering, encoding), median over repeats in one process; the one-off load of
  model, codebook, voice and motion library is ``load_s``. Also CPU time. The same with
  eSpeak NG: ``say_3s_espeak_total_s``. The bench runs BLAS on one thread, as the
  command does.
- ``asr_word_acc_default`` / ``asr_word_acc_espeak``: how much of what the voice says a
  recogniser understands: pocketsphinx's general US English model, free recognition, on
  the ten Harvard sentences of list 1 (``tools/harness/asr.py``), each spoken by the
  default voice / eSpeak NG; HTK word accuracy ``(hits - insertions) / words``, pooled.
- ``has_audio``: 1 if the MP4 holds an audio stream within 0.1 s of the video's length.
- ``av_offset_ms``: the lag maximising the correlation between the speech envelope of the
  audio decoded back from the MP4 and the mouth opening of the frames (timed by their
  presentation stamps), pooled over five sentences; positive = mouth late. The same with
  the lips timed by pocketsphinx's alignment of the voice's audio instead of the voice's own
  timing is ``av_offset_aligned_ms``, and with eSpeak NG (its own phoneme events)
  ``av_offset_espeak_ms``; with ``--data`` (GRID clips) the lag measured on real recordings
  and their tracks is ``real_av_offset_ms``.
- ``head_motion_px_std``: RMS distance of the head's image position (the model's mean
  shape centre under each frame's pose) from its mean over a 10 s output, in output-frame
  pixels; ``real_head_motion_px_std`` the same within each of the codebook's real takes
  (median over takes). ``blinks_per_min`` / ``real_blinks_per_min``: blinks detected from
  the eye landmarks of the 10 s output / of all real takes.

Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# In-process, as the command runs: one BLAS thread (``vsynth say`` sets it before numpy)
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import av  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tools.harness.asr import HARVARD, recognise, reference_words, word_accuracy  # noqa: E402
from vsynth.codebook import load_codebook  # noqa: E402
from vsynth.errors import SpeechError  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.paths import default_codebook_path, default_model_path  # noqa: E402
from vsynth.pipelines.say import EDGE_SILENCE, Talker  # noqa: E402
from vsynth.speech import align_audio  # noqa: E402
from vsynth.speech.voice import load_voice  # noqa: E402
from vsynth.synth.motion import detect_blinks, eye_opening, head_position  # noqa: E402

SENTENCE = "please set the white chair by the window, then wait"  # 3.4 s spoken, with edges
SYNC = ["Hello there, how are you today?", "The quick brown fox jumps over the lazy dog.",
        "Please call Stella and ask her to bring these things with her from the store.",
        "We will meet at the station at half past nine.",
        "My mother bought a bigger map of the old city."]
LONG = ("When the sunlight strikes raindrops in the air, they act as a prism and form a "
        "rainbow. The rainbow is a division of white light into many beautiful colours. These "
        "take the shape of a long round arch, with its path high above.")  # over 10 s
HOP = 0.005  # s, time step of the correlation


def envelope(audio: np.ndarray, sr: int, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Times and log RMS energy (25 ms windows every HOP s) of mono audio starting at t0."""
    w, h = int(0.025 * sr), int(HOP * sr)
    n = max(0, (len(audio) - w) // h + 1)
    idx = np.arange(w)[None] + h * np.arange(n)[:, None]
    rms = np.sqrt((audio[idx].astype(np.float64) ** 2).mean(1) + 1e-10)
    return t0 + (np.arange(n) * h + w / 2) / sr, np.log(rms)


def mouth_opening(model, traj: np.ndarray) -> np.ndarray:
    """Inner-lip gap (n_frames,) in model-frame pixels: landmarks 61-63 to 67-65."""
    pts = model.shape.instance(np.asarray(traj, np.float64)[:, model.layout["shape"]])
    return np.linalg.norm(pts[:, [61, 62, 63]] - pts[:, [67, 66, 65]], axis=-1).mean(1)


def decode(path) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Video frame times, mono audio, its rate and start time, as a player would see them."""
    with av.open(str(path)) as c:
        vs = c.streams.video[0]
        times = [float(f.pts * vs.time_base) for f in c.decode(vs)]
    with av.open(str(path)) as c:
        a = c.streams.audio[0]
        chunks, start = [], None
        for f in c.decode(a):
            if start is None:
                start = float(f.pts * a.time_base)
            chunks.append(f.to_ndarray().reshape(f.to_ndarray().shape[0], -1).mean(0))
        return np.array(times), np.concatenate(chunks), a.rate, start


def lag_ms(pairs, max_lag: float = 0.25) -> float:
    """Lag (ms) maximising the pooled correlation of (envelope, mouth) signals.

    ``pairs``: list of ``(t_env, env, t_mouth, mouth)``; positive = mouth late.
    """
    lags = np.arange(-max_lag, max_lag + HOP / 2, HOP)
    score = np.zeros(len(lags))
    for te, e, tm, m in pairs:
        t = np.arange(te[0] + max_lag, te[-1] - max_lag, HOP)
        ez = np.interp(t, te, e)
        ez = (ez - ez.mean()) / (ez.std() + 1e-12)
        for i, lag in enumerate(lags):  # mouth at t + lag against audio at t
            mz = np.interp(t + lag, tm, m)
            mz = (mz - mz.mean()) / (mz.std() + 1e-12)
            score[i] += (ez * mz).mean() / len(pairs)
    k = int(np.argmax(score))
    if 0 < k < len(lags) - 1:  # parabolic refinement
        a, b, c = score[k - 1:k + 2]
        k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return float(1000 * (lags[0] + k * HOP))


def real_offset(model, cb, grid: Path, n: int = 20) -> float:
    """The same lag on real GRID clips: their audio against their tracked mouths."""
    from vsynth.speech import load_audio

    pairs = []
    for s in range(0, cb.n_sentences, max(1, cb.n_sentences // n))[:n]:
        clip = grid / "video" / f"{cb.names[s]}.mpg"
        if not clip.is_file():
            continue
        audio = load_audio(clip, 16000)
        traj = cb.params[cb.offsets[s]:cb.offsets[s + 1]]
        te, e = envelope(audio, 16000)
        pairs.append((te, e, np.arange(len(traj)) / cb.fps, mouth_opening(model, traj)))
    return lag_ms(pairs) if pairs else float("nan")


def asr_accuracy(voice) -> float:
    """Word accuracy of the recogniser on the Harvard sentences spoken by ``voice``."""
    pairs = []
    for text in HARVARD:
        sp = voice.synthesise(text).padded(EDGE_SILENCE, EDGE_SILENCE)
        pairs.append((reference_words(text), recognise(sp.audio, sp.sample_rate)))
    return word_accuracy(pairs)


def cli_runs(tmp: Path, repeats: int, voice: str | None) -> tuple[list, list]:
    """Wall and CPU seconds of ``repeats`` whole ``vsynth say`` processes (this tree's)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    walls, cpus = [], []
    for i in range(repeats):
        cmd = [sys.executable, "-m", "vsynth.cli", "say", SENTENCE, "-o",
               str(tmp / f"cli{i}.mp4")] + (["--voice", voice] if voice else [])
        r0, t = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        walls.append(time.perf_counter() - t)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return walls, cpus


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model")
    ap.add_argument("--codebook")
    ap.add_argument("--data", help="GRID clips (optional): also measure the real lag")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cli-repeats", type=int, default=5)
    ap.add_argument("--voice", help="the voice to measure (default: say's default voice)")
    args = ap.parse_args()
    t, c = time.perf_counter(), time.process_time()
    model = load_model(args.model or default_model_path())
    cb = load_codebook(args.codebook or default_codebook_path(), model.model_id)
    voice = load_voice(args.voice)
    talker = Talker(model, cb)
    voice.synthesise("warm up")
    load_s, load_cpu = time.perf_counter() - t, time.process_time() - c
    espeak = load_voice("espeak-ng")
    espeak.synthesise("warm up")

    def say(text, path, timing="voice"):
        sp = (espeak if timing == "espeak" else voice).synthesise(text).padded(
            EDGE_SILENCE, EDGE_SILENCE)
        phones = sp.phones
        if timing == "aligned":
            from scipy.signal import resample_poly
            audio16 = resample_poly(sp.audio, 16000, sp.sample_rate).astype(np.float32)
            phones = align_audio(audio16, 16000, text)
        traj = talker.trajectory(phones, sp.duration)
        talker.write(path, traj, sp.audio, sp.sample_rate)
        return sp, traj

    timings = ("voice", "aligned", "espeak")
    timed = ("voice", "espeak")
    totals, cpus = {t: [] for t in timed}, {t: [] for t in timed}
    with tempfile.TemporaryDirectory() as tmp:
        cli_wall, cli_cpu = cli_runs(Path(tmp), args.cli_repeats, args.voice)
        for i in range(args.repeats):
            for timing in totals:
                t, c = time.perf_counter(), time.process_time()
                sp, traj = say(SENTENCE, Path(tmp) / f"{timing}{i}.mp4", timing)
                totals[timing].append(time.perf_counter() - t)
                cpus[timing].append(time.process_time() - c)
        times, audio, rate, a0 = decode(Path(tmp) / "voice0.mp4")
        has_audio = int(abs(len(audio) / rate - len(times) / cb.fps) <= 0.1)

        offsets, align_failed = {}, 0
        for timing in timings:
            pairs = []
            for k, text in enumerate(SYNC):
                path = Path(tmp) / f"sync_{timing}_{k}.mp4"
                try:
                    _, traj = say(text, path, timing)
                except SpeechError as e:  # pocketsphinx on a voice's audio
                    print(f"aligning the {timing} voice's audio failed: {e}", file=sys.stderr)
                    align_failed += timing == "aligned"
                    continue
                vt, au, sr, start = decode(path)
                te, e = envelope(au, sr, start)
                pairs.append((te, e, vt, mouth_opening(model, traj)))
            offsets[timing] = lag_ms(pairs) if pairs else float("nan")

        _, traj = say(LONG, Path(tmp) / "long.mp4")
        traj = traj[:int(round(10 * cb.fps))]  # its first 10 s
    scale = talker.renderer.scale
    pos = head_position(model, traj) * scale
    spread = float(np.sqrt(((pos - pos.mean(0)) ** 2).sum(1).mean()))
    opening = eye_opening(model.shape.instance(np.asarray(traj, np.float64)[
        :, model.layout["shape"]]))
    blinks = 60.0 * len(detect_blinks(opening, cb.fps)) / (len(traj) / cb.fps)
    timing_source = voice.synthesise(SENTENCE).timing
    acc_default, acc_espeak = asr_accuracy(voice), asr_accuracy(espeak)
    out = {
        "voice": voice.name,
        "timing_source": timing_source,
        "asr_word_acc_default": acc_default,
        "asr_word_acc_espeak": acc_espeak,
        "say_cli_s_median": statistics.median(cli_wall),
        "say_cli_cpu_s_median": statistics.median(cli_cpu),
        "say_3s_total_s": statistics.median(totals["voice"]),
        "say_3s_cpu_s": statistics.median(cpus["voice"]),
        "has_audio": has_audio,
        "av_offset_ms": offsets["voice"],
        "av_offset_aligned_ms": offsets["aligned"],
        "av_offset_espeak_ms": offsets["espeak"],
        "aligned_failures": align_failed,
        "head_motion_px_std": spread,
        "real_head_motion_px_std": talker.motion.head_motion_px * scale,
        "blinks_per_min": blinks,
        "real_blinks_per_min": talker.motion.blinks_per_min,
        "load_s": load_s, "load_cpu_s": load_cpu,
        "sentence_s": len(times) / cb.fps,
        "motion_output_s": len(traj) / cb.fps,
        "load_avg": os.getloadavg()[0],
    }
    out["say_3s_espeak_total_s"] = statistics.median(totals["espeak"])
    out["say_3s_espeak_cpu_s"] = statistics.median(cpus["espeak"])
    if args.data:
        out["real_av_offset_ms"] = real_offset(model, cb, Path(args.data))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
