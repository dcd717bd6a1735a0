"""The study folder: masking, opaque names, nothing but content tells real from synthetic."""

from __future__ import annotations

import json

import av
import numpy as np
import pytest
from turing_clips import MODES, make_frames, sentence_clips

from vsynth.cli import EXIT_DATA, main
from vsynth.errors import FormatError, VsynthError
from vsynth.evaluate.turing import (
    SentenceClips,
    clips_from_folder,
    load_study,
    make_clips,
    mask_above,
    write_study,
)
from vsynth.evaluate.turing.study import CLIP_ID_RE, MASK_GREY
from vsynth.video import read_frames


def test_mask_above_per_clip_and_per_frame():
    f = make_frames(1, n=3)
    m = mask_above(f, 10.2)
    assert np.all(m[:, :11] == MASK_GREY) and np.array_equal(m[:, 11:], f[:, 11:])
    m = mask_above(f, np.array([0, 5, 100]))
    assert np.array_equal(m[0], f[0])
    assert np.all(m[1, :5] == MASK_GREY) and np.array_equal(m[1, 5:], f[1, 5:])
    assert np.all(m[2] == MASK_GREY)
    assert np.array_equal(mask_above(f, None), f)
    with pytest.raises(VsynthError, match="one per frame"):
        mask_above(f, np.zeros(2))
    with pytest.raises(VsynthError, match="uint8"):
        mask_above(f.astype(np.float32), 3)


def test_study_layout_and_key(study):
    man = json.loads((study.path / "manifest.json").read_text())
    key = json.loads((study.path / "key.json").read_text())
    assert len(man["clips"]) == 8 and set(man["clips"]) == set(key["clips"])
    # the manifest says nothing about which clip is what
    assert set(man) == {"kind", "format_version", "study", "seed", "fps",
                        "per_viewer_shuffle", "clips"}
    names = sorted(p.name for p in (study.path / "clips").iterdir())
    assert names == sorted(f"{c}.mp4" for c in man["clips"])
    assert all(CLIP_ID_RE.fullmatch(c) for c in man["clips"])
    kinds = [(key["clips"][c]["real"], key["clips"][c]["mode"]) for c in man["clips"]]
    assert sum(r for r, _ in kinds) == 2
    assert sorted(m for r, m in kinds if not r) == sorted(MODES * 2)
    assert study.modes == MODES
    # the seeded order is not grouped: real clips are not all first or all last
    reals = [i for i, (r, _) in enumerate(kinds) if r]
    assert reals != [0, 1] and reals != [6, 7]


def test_order_is_seeded_and_ids_are_not(tmp_path):
    a = write_study(tmp_path / "a", sentence_clips(2), seed=3)
    b = write_study(tmp_path / "b", sentence_clips(2), seed=3)
    c = write_study(tmp_path / "c", sentence_clips(2), seed=4)

    def kinds(s):
        return [(s.key[c]["sentence"], s.key[c]["mode"]) for c in s.order]

    assert kinds(a) == kinds(b) != kinds(c)
    assert set(a.order).isdisjoint(b.order)  # ids are random, not derived from the content
    assert a.viewer_order("v1") == a.viewer_order("v1") != a.viewer_order("v2")
    assert sorted(a.viewer_order("v1")) == sorted(a.order)


def test_clips_are_masked_and_decodable(study):
    for c in study.key:
        frames = read_frames(study.clip_path(c))
        assert frames.shape == (10, 72, 96, 3)
        top = frames[:, :16].astype(float)  # eye line 30; coding noise blurs the edge
        assert np.abs(top - MASK_GREY).max() <= 10 and top.std(axis=(1, 2)).max() < 1.0
        assert frames[:, 32:].std() > 20
    with pytest.raises(KeyError):
        study.clip_path("../key")


def _container_facts(path):
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return (tuple(sorted(c.metadata.items())), tuple(sorted(s.metadata.items())),
                s.codec_context.name,
                s.codec_context.pix_fmt, s.codec_context.width, s.codec_context.height,
                str(s.average_rate), len(c.streams.audio), len(c.streams))


def test_real_and_synthetic_differ_only_in_content(tmp_path):
    """Same content gives byte-identical files; metadata and time stamps never differ."""
    f = make_frames(5)
    clips = [SentenceClips("same", real=f, synthetic={"shape": f.copy(), "combined": f.copy()},
                           eye_y=20),
             SentenceClips("other", real=make_frames(6),
                           synthetic={"shape": make_frames(7), "combined": make_frames(8)},
                           eye_y=20)]
    s = write_study(tmp_path / "st", clips, seed=1)
    same = [c for c in s.order if s.key[c]["sentence"] == "same"]
    blobs = {(s.path / "clips" / f"{c}.mp4").read_bytes() for c in same}
    assert len(blobs) == 1  # nothing beyond the picture distinguishes real from synthetic
    facts = {_container_facts(s.clip_path(c)) for c in s.order}
    assert len(facts) == 1
    md, smd, codec, pix, *_, n_audio, n_streams = facts.pop()
    assert codec == "h264" and pix == "yuv420p" and n_audio == 0 and n_streams == 1
    assert {k for k, _ in md} <= {"major_brand", "minor_version", "compatible_brands", "encoder"}
    assert {s.clip_path(c).stat().st_mtime for c in s.order} == {946684800}


def test_write_study_refuses_bad_input(tmp_path):
    good = sentence_clips(1)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(VsynthError, match="not an empty folder"):
        write_study(tmp_path / "full", good, seed=0)
    bad = [SentenceClips("a", make_frames(1), {"shape": make_frames(2, h=64)})]
    with pytest.raises(VsynthError, match="same size"):
        write_study(tmp_path / "o1", bad, seed=0)
    bad = sentence_clips(1) + [SentenceClips("s9", make_frames(1), {"shape": make_frames(2)})]
    with pytest.raises(VsynthError, match="modes"):
        write_study(tmp_path / "o2", bad, seed=0)
    with pytest.raises(VsynthError, match="twice"):
        write_study(tmp_path / "o3", sentence_clips(1) * 2, seed=0)
    with pytest.raises(VsynthError, match="even"):
        write_study(tmp_path / "o4", [SentenceClips("a", make_frames(1, h=71),
                                                    {"shape": make_frames(2, h=71)})], seed=0)
    assert not (tmp_path / "o1").exists() and not any(
        p.name.startswith(".o") for p in tmp_path.iterdir())  # nothing half-written left


def test_load_study_names_missing_clips(study):
    victim = study.order[3]
    (study.path / "clips" / f"{victim}.mp4").unlink()
    with pytest.raises(FormatError, match=f"1 of 8 clips are missing.*{victim}"):
        load_study(study.path)


def test_load_study_refuses_tampered_files(study):
    (study.path / "key.json").write_text("{not json")
    with pytest.raises(FormatError, match="not valid JSON"):
        load_study(study.path)
    (study.path / "key.json").unlink()
    with pytest.raises(FormatError, match="key.json: missing"):
        load_study(study.path)
    with pytest.raises(FormatError, match="no such study folder"):
        load_study(study.path / "nope")


def test_clips_from_folder(clip_folder):
    got = clips_from_folder(clip_folder, modes=["shape", "combined"], mask_above=12)
    assert [s.sentence for s in got] == ["s00", "s01", "s02"]
    assert list(got[0].synthetic) == ["shape", "combined"] and got[0].eye_y == 12
    got = clips_from_folder(clip_folder, sentences=2)
    assert len(got) == 2 and sorted(got[0].synthetic) == sorted(MODES)
    assert got[0].eye_y == pytest.approx(36.0)  # half the height by default
    with pytest.raises(VsynthError, match="only 3 sentence folders"):
        clips_from_folder(clip_folder, sentences=4)
    (clip_folder / "s01" / "shape.mp4").unlink()
    with pytest.raises(VsynthError, match=r"1 clips missing: .*s01/shape\.mp4"):
        clips_from_folder(clip_folder)


def test_make_clips_from_a_codebook(tmp_path):
    from tests.vsynth.synth_fixtures import small_codebook, small_model

    model = small_model()
    cb = small_codebook(model)
    model.save(tmp_path / "m.npz")
    cb.save(tmp_path / "cb.npz")
    corpus = tmp_path / "corpus" / "video"
    corpus.mkdir(parents=True)
    for name in cb.names[:4]:
        (corpus / f"{name}.mpg").write_bytes(b"")
    clips = make_clips(corpus.parent, 3, MODES, 0, tmp_path / "m.npz", tmp_path / "cb.npz")
    assert len(clips) == 3 and {c.sentence for c in clips} <= set(cb.names[:4])
    for c in clips:
        assert set(c.synthetic) == set(MODES)
        assert all(f.shape == c.real.shape for f in c.synthetic.values())
        assert 0 < c.eye_y < c.real.shape[1]
    with pytest.raises(VsynthError, match="too few for 5"):
        make_clips(corpus.parent, 5, MODES, 0, tmp_path / "m.npz", tmp_path / "cb.npz")
    with pytest.raises(VsynthError, match="learned mode was trained on the others"):
        make_clips(corpus.parent, 1, ["learned"], 0, tmp_path / "m.npz", tmp_path / "cb.npz")
    for f in corpus.iterdir():  # clips the codebook lacks are tracked: these are not videos
        f.rename(corpus / ("x" + f.name))
    with pytest.raises(VsynthError, match="0 usable clips the codebook lacks and 0 it holds"):
        make_clips(corpus.parent, 1, MODES, 0, tmp_path / "m.npz", tmp_path / "cb.npz")


def test_make_clips_tracks_and_aligns_new_recordings(grid_dir, tmp_path):
    """A GRID clip the codebook does not hold is tracked, aligned and synthesised held-out,
    the learned mode included."""
    from vsynth.codebook import build_codebook, load_codebook
    from vsynth.evaluate.learn import QUICK_GRID
    from vsynth.evaluate.protocol import EvalSentence
    from vsynth.model import load_model
    from vsynth.paths import default_codebook_path, default_model_path
    from vsynth.synth.learned import train_learned

    model = load_model(default_model_path())
    full = load_codebook(default_codebook_path(), model.model_id)
    name = "bbaf2n"
    keep = [s for s in range(full.n_sentences) if full.names[s] != name][:25]
    sents = [EvalSentence(full.names[s], full.params[full.offsets[s]:full.offsets[s + 1]],
                          full.sentence_phones(s)) for s in keep]
    cb = build_codebook(model, [(s.name, s.params, s.phones) for s in sents],
                        background=full.background, background_params=full.background_params)
    lm = train_learned([(s.params[:, 6:].astype(float), s.phones) for s in sents],
                       QUICK_GRID[0], 25.0, model.n_shape, cb.phone_map)
    header, arrays = lm.to_record()
    cb.learned = {"header": header, "arrays": arrays}
    cb.save(tmp_path / "cb.npz")
    corpus = tmp_path / "corpus"
    for sub, ext in (("video", "mpg"), ("align", "align")):
        (corpus / sub).mkdir(parents=True)
        (corpus / sub / f"{name}.{ext}").symlink_to(grid_dir / sub / f"{name}.{ext}")
    clips = make_clips(corpus, 1, ["learned", "separate"], 0, default_model_path(),
                       tmp_path / "cb.npz", tmp_path / "work")
    assert [c.sentence for c in clips] == [name]
    assert (tmp_path / "work" / "tracks" / f"{name}.npz").is_file()
    assert (tmp_path / "work" / "align" / f"{name}.TextGrid").is_file()
    c = clips[0]
    assert set(c.synthetic) == {"learned", "separate"}
    assert abs(len(c.real) - 75) <= 1
    assert all(f.shape == c.real.shape for f in c.synthetic.values())
    # The real clip moves its mouth, and so does each synthetic one.
    for frames in (c.real, *c.synthetic.values()):
        assert np.abs(np.diff(frames.astype(np.float32), axis=0)).mean() > 0.05


def test_cli_prepare_from_clips(clip_folder, tmp_path, caplog):
    out = tmp_path / "study"
    assert main(["turing", "prepare", "--from-clips", str(clip_folder), "--sentences", "2",
                 "--modes", "shape,combined", "--mask-above", "20", "--seed", "5",
                 "-o", str(out)]) == 0
    s = load_study(out)
    assert len(s.order) == 6 and s.modes == ["shape", "combined"] and s.seed == 5
    assert main(["turing", "prepare", "--from-clips", str(clip_folder), "-o", str(out)]) \
        == EXIT_DATA  # refuses to overwrite
    assert "not an empty folder" in caplog.text
    try:
        import vsynth.synth  # noqa: F401
    except ImportError:
        assert main(["turing", "prepare", "--corpus", str(tmp_path), "--sentences", "2",
                     "-o", str(tmp_path / "s2")]) == EXIT_DATA
        assert "synthesis is not available yet" in caplog.text
