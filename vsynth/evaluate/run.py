"""A whole evaluation: choose on validation, measure on the test, write everything out.

1. :func:`vsynth.evaluate.learn.choose` picks, on validation sentences split from the
   training sentences, the unit-selection setting, the learned model's settings and the
   default mode; the learned model is then trained on every training sentence.
2. The test sentences (never in the codebook, never seen in training or choosing) are
   synthesised by the two chosen settings, the baselines and the diagnostic rows (the
   rest of the unit-selection sweep, the oracle, ...: reported, never chosen from).
3. ``results.json``, plots, contact sheets of mouths, ``report.md`` and a side-by-side
   video of the default mode go to the output folder.
"""

from __future__ import annotations

import json
import logging
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from vsynth.codebook import MODES
from vsynth.errors import VsynthError
from vsynth.evaluate.ceiling import repeatability
from vsynth.evaluate.learn import CRITERION, DEFAULT_GRID, choose, train_final, validation_split
from vsynth.evaluate.learn_audio import AUDIO_GRID, choose_audio, train_audio
from vsynth.evaluate.machine_test import machine_turing_test, within_take
from vsynth.evaluate.protocol import (
    Evaluator,
    Setting,
    Sweep,
    _landmarks,
    background_frame,
)
from vsynth.evaluate.report import (
    _nan,
    plot_correlation,
    plot_learned_validation,
    plot_lips,
    plot_rms,
    side_by_side,
    summary_line,
    targets,
    write_json,
    write_report,
)
from vsynth.evaluate.sheet import contact_sheet, write_png
from vsynth.speech import load_audio
from vsynth.speech.acoustic import RATE, acoustic_frames
from vsynth.synth import LEARNED_MODES, Synthesiser, SynthesisOptions
from vsynth.video import read_frames

__all__ = ["evaluate_corpus", "ReportOptions", "diagnostics", "rewrite_report",
           "leave_one_out", "CRITERION", "time_synthesis"]

log = logging.getLogger(__name__)


def diagnostics(base: SynthesisOptions) -> list[Setting]:
    """Extra rows that show what each change to the paper's synthesis buys (C = 1):
    ``*_still`` without the pose-conditioned offset (a still head at the pooled mean), and
    ``paper_*`` the paper's raw cut-and-join (no centring, no cross-fade, smoothing 2), and
    ``oracle_*`` unit selection that looks at the answer (the method's ceiling)."""
    out = [Setting(f"oracle_separate_C1_n{n}", "oracle",
                   replace(base, mode="separate", n_best=n, context=1)) for n in (1, 10)]
    for n in (3, 10):
        out.append(Setting(f"separate_C1_n{n}_still", "synth",
                           replace(base, mode="separate", n_best=n, context=1,
                                   pose_offset=False)))
        out.append(Setting(f"paper_separate_C1_n{n}", "synth",
                           replace(base, mode="separate", n_best=n, context=1, centre=False,
                                   overlap=0.0, smoothing=2.0, pose_offset=False)))
    return out


def time_synthesis(ev: Evaluator, setting: Setting, repeats: int = 3) -> float:
    """Median CPU milliseconds of one sentence's synthesis, scaled to 3 s of speech.

    What a user pays per sentence once the synthesiser is loaded: phones in, parameter
    trajectory out (``Synthesiser.trajectory``), timed with ``time.process_time`` (best of
    ``repeats`` per sentence, median over the test sentences).
    """
    syn = Synthesiser(ev.model, ev.cb, learned=setting.learned)
    o = replace(setting.options, mode="learned") if setting.kind == "learned" \
        else setting.options
    per = []
    for s, excl in ev.tests:
        rest = background_frame(s.params)
        best = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            syn.trajectory(s.phones, o, rest=rest, exclude=excl)
            best = min(best, time.process_time() - t0)
        per.append(1000.0 * best * 3.0 / max(s.phones[-1][2], 1e-3))
    return float(statistics.median(per))


def time_audio_synthesis(ev: Evaluator, setting: Setting, repeats: int = 3) -> float:
    """Median CPU milliseconds of one sentence's audio-driven synthesis, scaled to 3 s.

    From decoded samples to the parameter trajectory: the acoustic analysis
    (:func:`~vsynth.speech.acoustic.acoustic_frames`) and the model, timed as
    :func:`time_synthesis` (file decoding is not counted: a caller has the samples)."""
    syn = Synthesiser(ev.model, ev.cb)
    lm = setting.learned
    o = replace(setting.options, mode="learned")
    per = []
    for s, _ in ev.tests:
        audio = load_audio(s.source, RATE)
        rest = background_frame(s.params)
        n = len(s.params)
        best = np.inf
        for _ in range(repeats):
            t0 = time.process_time()
            A = acoustic_frames(audio, RATE, lm.config.audio.acoustic)
            syn.audio_trajectory(A, n, s.phones if lm.config.phones else None, rest, lm, o)
            best = min(best, time.process_time() - t0)
        per.append(1000.0 * best * 3.0 / max(len(audio) / RATE, 1e-3))
    return float(statistics.median(per))


def _raw(setting: Setting) -> Setting:
    """A learned setting before any output gain, closure rule or fast motion (gain 1, no
    closure, no fast motion)."""
    lm = replace(setting.learned, gain=1.0, fast_motion=None,
                 closure=dict(setting.learned.closure, strength=0.0))
    return Setting(f"{setting.label}_raw", setting.kind, setting.options, False, learned=lm)


def _progress(name: str) -> Callable:
    t0 = time.perf_counter()

    def report(i, n, s):
        if i == n or i % 10 == 0:
            log.info("%s: %d/%d sentences (%.0f s)", name, i, n, time.perf_counter() - t0)
    return report


@dataclass(frozen=True)
class ReportOptions:
    """What :func:`evaluate_corpus` shows beside the numbers.

    Attributes
    ----------
    sheets : int
        Contact sheets of this many test sentences (with their recorded video where the
        sentence knows its ``source``).
    video : str, optional
        The test sentence of the side-by-side video (default: the first).
    notes : str
        A paragraph for the top of ``report.md``.
    """

    sheets: int = 3
    video: str | None = None
    notes: str = ""


def evaluate_corpus(model, train, test, out_dir, sweep: Sweep = Sweep(), grid=DEFAULT_GRID,
                    pixel_every: int = 10, report: ReportOptions = ReportOptions(),
                    audio_grids: dict | None = AUDIO_GRID,
                    alternative: dict | None = None) -> dict:
    """Choose on validation, measure on ``test``, write the outputs; return the bench line.

    Parameters
    ----------
    model : FaceModel
    train, test : list of EvalSentence
        Disjoint (checked).
    out_dir : path
    sweep : Sweep
        The unit-selection settings (chosen from on validation).
    grid : sequence of LearnedConfig
        The learned settings searched on validation.
    pixel_every : int
        Pixel errors on every this many-th frame (0: none).
    report : ReportOptions
    audio_grids : dict, optional
        The audio models' grids (:data:`~vsynth.evaluate.learn_audio.AUDIO_GRID`); used when
        every sentence has its acoustic frames (None: no audio-driven rows).
    alternative : dict, optional
        Source label (``other_fitter``, ``dlib``) -> test sentence name -> image landmarks
        (n_frames, n_points, 2) of a second, independent track of it: the within-take
        bound (:func:`~vsynth.evaluate.machine_test.within_take`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = sweep.base
    swept = sweep.settings()
    baselines = [s for s in swept if s.label.startswith("baseline_")]
    t0 = time.process_time()
    choice, learned_fit = choose(model, train, grid, swept, fps=25.0)
    hears = audio_grids is not None and all(s.acoustic is not None for s in [*train, *test])
    audio_chosen, audio_fit, audio_rows = (choose_audio(model, train, audio_grids)
                                           if hears else ({}, {}, []))
    ev = Evaluator(model, train, test, pixel_every)
    learned = train_final(model, train, choice, ev.cb.phone_map)
    audio_models = (train_audio(model, train, audio_chosen, ev.cb.phone_map, fitted=audio_fit)
                    if hears else {})
    log.info("chosen on validation and trained in %.0f s CPU", time.process_time() - t0)
    chosen_us = Setting.from_description(choice.unit_selection)
    # the blend as learned.info records it (train_final: the choice's weight and units)
    chosen = [chosen_us, Setting("learned", "learned", base, learned=learned),
              Setting("blend", "blend", base, learned=learned)]
    heard = [Setting(name, "audio", base, learned=lm) for name, lm in audio_models.items()]
    raws = [_raw(st) for st in chosen[1:2] + heard]
    rest = [s for s in swept if s.label not in {c.label for c in chosen} and
            not s.label.startswith("baseline_")] if sweep.on_test else []
    settings = baselines + chosen + heard + raws + rest + diagnostics(base)
    res = ev.run(settings, _progress("heldout"))
    timing = {st.label: time_synthesis(ev, st) for st in chosen}
    timing.update({st.label: time_audio_synthesis(ev, st) for st in heard})
    default = choice.default_mode if choice.default_mode in LEARNED_MODES else chosen_us.label
    rows = {r["setting"]["label"]: r for r in res["settings"]}
    line = summary_line(res, rows[default], rows[chosen_us.label], timing[default])
    line["mode"] = choice.default_mode
    val_rows = choice.to_dict()
    val_rows["rows"] += audio_rows
    val_rows["audio"] = audio_chosen
    everything = {"model_id": model.model_id, "train": [s.name for s in train],
                  "test": [s.name for s in test], "validation": val_rows,
                  "heldout": res, "default": default, "timing": timing}
    everything["turing_machine"] = _machine_test(model, train, ev, choice, learned_fit,
                                                 audio_fit, chosen, heard)
    everything["within_take"] = {k: within_take(ev, v) for k, v in (alternative or {}).items()}
    line.update(extra_line(rows, default, chosen_us.label, timing, everything))
    everything["line"], everything["targets"] = line, targets(line)
    everything["repeatability"] = _repeatability(ev, train, chosen)
    everything["sheets"] = _sheets(ev, out, chosen, report.sheets)
    if heard:
        everything["sheets"] += _lipsync_sheets(ev, out, chosen[1], heard)
    sent = next((s for s in test if s.name == report.video), test[0])
    syn = ev.synthetic_track(next(st for st in chosen if st.label == default), sent)
    side_by_side(out / f"side_by_side_{sent.name}.mp4", model, sent.params, syn, ev.cb.fps)
    everything["video"] = str(out / f"side_by_side_{sent.name}.mp4")
    lm_header, lm_arrays = learned.to_record()
    if model.shape.n_points == 68:  # the run's codebook, with its learned model, to inspect
        ev.cb.learned = {"header": lm_header, "arrays": lm_arrays}
        ev.cb.save(out / "codebook_learned.npz")
    write_json(out / "results.json", everything)
    _write_outputs(out, everything, report.notes)
    return line


def _machine_test(model, train, ev: Evaluator, choice, learned_fit, audio_fit: dict,
                  chosen: list[Setting], heard: list[Setting]) -> dict:
    """:func:`~vsynth.evaluate.machine_test.machine_turing_test` of unit selection, the
    learned mode, their blend and each audio model: trained on the validation sentences
    (synthesised by the fit-trained models), tested on the held-out ones."""
    fit_i, val_i = validation_split([s.name for s in train])
    val_ev = Evaluator(model, [train[i] for i in fit_i], [train[i] for i in val_i],
                       pixel_every=0)
    us, learned, blend = chosen
    blend_fit = replace(learned_fit, info={"choice": {"unit_selection": choice.unit_selection,
                                                      "blend": choice.blend}})
    modes = {"unit_selection": (us, us),
             "learned": (Setting("learned", "learned", us.options, learned=learned_fit),
                         learned),
             "blend": (Setting("blend", "blend", us.options, learned=blend_fit), blend)}
    for st in heard:
        modes[st.label] = (Setting(st.label, "audio", st.options,
                                   learned=audio_fit[st.label]), st)
    return machine_turing_test(val_ev, ev, modes, ev.cb.fps)


def _mean(rows: dict, label: str, metric: str):
    r = rows.get(label)
    return None if r is None else r["summary"][metric]["mean"]


def extra_line(rows: dict, default: str, unit_label: str, timing: dict, everything: dict
               ) -> dict:
    """The bench line's keys of issue 28: speech-only figures, raw lip figures, the
    audio-driven mode, the within-take bound and the machine Turing test."""
    tm = everything.get("turing_machine") or {}
    wts = everything.get("within_take") or {}
    wt = wts.get("other_fitter") or {}
    wd = wts.get("dlib") or {}

    def acc(mode):
        return tm[mode]["best"]["accuracy"]["mean"] if mode in tm else None
    raw = f"{default}_raw" if f"{default}_raw" in rows else "learned_raw"
    return {
        "corr_mouth3_speech": _mean(rows, default, "corr_mouth3_mean_speech"),
        "unit_selection_corr_mouth3_speech": _mean(rows, unit_label, "corr_mouth3_mean_speech"),
        "audio_corr_mouth3_mean": _mean(rows, "audio", "corr_mouth3_mean"),
        "audio_corr_mouth3_speech": _mean(rows, "audio", "corr_mouth3_mean_speech"),
        "audio_phones_corr_mouth3_mean": _mean(rows, "audio_phones", "corr_mouth3_mean"),
        "audio_phones_corr_mouth3_speech": _mean(rows, "audio_phones",
                                                 "corr_mouth3_mean_speech"),
        "within_take_bound_mouth3": wt["bound"]["mean"] if wt else None,
        "within_take_bound_mouth3_speech": wt["bound_speech"]["mean"] if wt else None,
        "within_take_bound_mouth3_dlib": wd["bound"]["mean"] if wd else None,
        "within_take_bound_mouth3_dlib_speech": wd["bound_speech"]["mean"] if wd else None,
        "mouth_amplitude_ratio_raw": _mean(rows, raw, "mouth_amplitude_ratio"),
        "bilabial_gap_ratio_raw": _mean(rows, raw, "bilabial_gap_ratio"),
        "audio_mouth_amplitude_ratio_raw": _mean(rows, "audio_raw", "mouth_amplitude_ratio"),
        "audio_bilabial_gap_ratio_raw": _mean(rows, "audio_raw", "bilabial_gap_ratio"),
        "discriminator_acc_text": acc(default if default in LEARNED_MODES else "unit_selection"),
        "discriminator_acc_learned": acc("learned"),
        "discriminator_acc_blend": acc("blend"),
        "discriminator_acc_audio": acc("audio"),
        "discriminator_acc_audio_phones": acc("audio_phones"),
        "discriminator_acc_unit_selection": acc("unit_selection"),
        "audio_av_lag_ms": _mean(rows, "audio", "av_lag_ms"),
        "audio_ms_per_3s_sentence": timing.get("audio"),
    }


def _repeatability(ev: Evaluator, train, chosen: list[Setting]) -> dict:
    """:func:`vsynth.evaluate.ceiling.repeatability` of the test sentences against the
    training takes, with the chosen settings' tracks over the same spans."""
    def mouth(params):
        return ev.mouth.params(_landmarks(ev.model, params))
    real = {s.name: mouth(s.params) for s in train}
    real.update({s.name: mouth(s.params) for s, _ in ev.tests})
    synthetic = {st.label: {s.name: mouth(ev.synthetic_track(st, s, e)) for s, e in ev.tests}
                 for st in chosen}
    return repeatability(train, [s for s, _ in ev.tests], real, synthetic, ev.cb.fps)


def _sheets(ev: Evaluator, out: Path, chosen: list[Setting], k: int) -> list[str]:
    """Contact sheets of ``k`` test sentences (evenly spaced): learned, the blend, then unit
    selection in each driving mode at the chosen n and C."""
    us = chosen[0].options
    rows = chosen[1:] + [Setting(f"{m}_C{us.context}_n{us.n_best}", "synth",
                                  replace(us, mode=m)) for m in MODES]
    paths = []
    step = max(1, len(ev.tests) // max(k, 1))
    for s, excl in ev.tests[::step][:k]:
        tracks = {"real (model)": s.params}
        tracks.update({st.label: ev.synthetic_track(st, s, excl) for st in rows})
        video = None
        if s.source:
            try:
                video = read_frames(s.source)
            except VsynthError as e:  # a sheet without the source row is still useful
                log.warning("%s: no source video for the contact sheet (%s)", s.name, e)
        img = contact_sheet(ev.model, video, tracks, s.phones, ev.cb.fps, ev.mouth_index,
                            title=f"{s.name}: " + " ".join(p for p, _, _ in s.phones
                                                           if p not in ("sil", "sp")))
        path = out / f"sheet_{s.name}.png"
        write_png(path, img)
        paths.append(str(path))
    return paths


def _lipsync_sheets(ev: Evaluator, out: Path, text: Setting, heard: list[Setting],
                    k: int = 2) -> list[str]:
    """Contact sheets ``lipsync_NAME.png`` of ``k`` held-out sentences (the first and the
    middle one): the recording, its track, text-driven and audio-driven synthesis."""
    picks = [ev.tests[0], ev.tests[len(ev.tests) // 2]][:k] if len(ev.tests) > 1 \
        else ev.tests[:1]
    paths = []
    for s, excl in picks:
        tracks = {"real (model)": s.params, "text-driven": ev.synthetic_track(text, s, excl)}
        for st in heard:
            tracks[{"audio": "audio-driven"}.get(st.label, st.label.replace("_", "+"))] = \
                ev.synthetic_track(st, s, excl)
        try:
            video = read_frames(s.source) if s.source else None
        except VsynthError as e:  # a sheet without the source row is still useful
            log.warning("%s: no source video for the contact sheet (%s)", s.name, e)
            video = None
        img = contact_sheet(ev.model, video, tracks, s.phones, ev.cb.fps, ev.mouth_index,
                            title=f"{s.name} (held out): " + " ".join(
                                p for p, _, _ in s.phones if p not in ("sil", "sp")))
        path = out / f"lipsync_{s.name}.png"
        write_png(path, img)
        paths.append(str(path))
    return paths


def _write_outputs(out: Path, everything: dict, notes: str) -> None:
    """Plots and report.md from a run's results (as in results.json)."""
    res, val = everything["heldout"], everything["validation"]
    plots = {}
    vres = {"protocol": "validation", "sentences": val["validation"],
            "settings": [{"setting": r["setting"], "summary": r["summary"]} for r in val["rows"]
                         if r["kind"] == "synth"]}
    if vres["settings"] and "corr_shape1" in vres["settings"][0]["summary"]:
        plots["validation"] = out / "corr_validation.png"
        plot_correlation(vres, plots["validation"])
    plots["learned_validation"] = out / "learned_validation.png"
    plot_learned_validation(val["rows"], plots["learned_validation"])
    if any(r["setting"]["label"] == f"{m}_C1_n1" for r in res["settings"] for m in MODES):
        plots["corr"], plots["rms"] = out / "corr_heldout.png", out / "rms_heldout.png"
        plot_correlation(res, plots["corr"])
        plot_rms(res, plots["rms"])
    labels = ["learned", val["unit_selection"]["label"], "baseline_phone_mean_pose",
              "baseline_phone_mean", "baseline_dominance", "oracle_separate_C1_n10"]
    plots["lips"] = out / "lips_heldout.png"
    plot_lips(res, labels, plots["lips"])
    for p in everything.get("sheets", []):
        plots[f"sheet_{Path(p).stem}"] = Path(p)
    write_report(out / "report.md", everything, plots, notes)


def rewrite_report(out_dir, notes: str | None = None) -> dict:
    """Redraw the plots and rewrite ``report.md`` of a finished run from its results.json;
    returns the bench line."""
    out = Path(out_dir)
    everything = json.loads((out / "results.json").read_text())
    for rows in (everything["heldout"]["settings"], everything["validation"]["rows"]):
        for r in rows:
            r["summary"] = _nan(r["summary"])
    if notes is None and (out / "report.md").is_file():
        notes = "\n".join((out / "report.md").read_text().split("\n## ")[0].splitlines()[2:])
    _write_outputs(out, everything, notes or "")
    return everything["line"]


def leave_one_out(model, train, names: Sequence[str], settings: Sequence[Setting],
                  pixel_every: int = 0) -> dict:
    """Unit selection and the baselines leave-one-sentence-out over ``names`` (the learned
    model cannot leave a sentence out: it is trained on all of them)."""
    ev = Evaluator(model, train, None, pixel_every, loo_names=names)
    return ev.run([s for s in settings if s.kind != "learned"], _progress("loo"))

