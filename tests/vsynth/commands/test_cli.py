"""The ``vsynth`` command's contract: exit codes, one-line errors, fast help, quiet logs.

Every command family gets deliberately wrong invocations, each checked for its documented
exit code (README, vsynth/errors.py) and for one clear line on stderr, never a traceback.
"""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from pathlib import Path

import pytest

from vsynth.cli import COMMANDS, main
from vsynth.paths import default_codebook_path, default_model_path

REPO = Path(__file__).resolve().parents[3]
README = str(REPO / "README.md")
HEAVY = ("scipy", "matplotlib", "av", "dlib")


def run(argv, capsys):
    """``main(argv)`` in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# ---- help ----------------------------------------------------------------------------
_HELP_PROBE = """
import json, sys
from vsynth.cli import COMMANDS, build_parser, main
heavy = {heavy!r}
report = {{}}

def probe(argv):
    try:
        main(argv + ["--help"])
    except SystemExit:
        pass
    report[" ".join(argv) or "(top)"] = [m for m in heavy if m in sys.modules]

probe([])
for name in COMMANDS:
    probe([name])
    p = build_parser([name])
    sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
    for a in sub.choices[name]._actions:
        if a.__class__.__name__ == "_SubParsersAction":
            for action in a.choices:
                probe([name, action])
print(json.dumps(report))
"""


def test_help_imports_no_heavy_library():
    """`vsynth --help` and every `vsynth COMMAND [ACTION] --help` load no scipy,
    matplotlib, av or dlib (checked in one fresh interpreter, after each help)."""
    r = subprocess.run([sys.executable, "-c", _HELP_PROBE.format(heavy=HEAVY)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(report) > len(COMMANDS) + 10   # the actions were probed too
    assert {k: v for k, v in report.items() if v} == {}


def test_command_table_matches_the_modules(capsys):
    """The one-line summaries of `vsynth --help` are the modules' own help strings."""
    from vsynth.cli import build_parser

    for name, help_ in COMMANDS.items():
        p = build_parser([name])
        sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
        registered = {c.dest: c.help for c in sub._choices_actions}
        assert registered[name] == help_, name


def test_help_texts_are_plain(capsys):
    for argv in [[], *([n] for n in COMMANDS), ["speech", "phones"], ["codec", "fit"]]:
        assert main(argv + ["--help"]) == 0
        out = capsys.readouterr().out
        assert "usage: vsynth" in out
        for markup in ("``", ":class:", ":func:", ":mod:", ":data:"):
            assert markup not in out, (argv, markup)


def test_no_command_and_unknown_command(capsys):
    code, _, err = run([], capsys)
    assert code == 2 and "usage: vsynth" in err
    code, _, err = run(["nope"], capsys)
    assert code == 2 and "invalid choice: 'nope'" in err
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.startswith("vsynth ")


# ---- wrong invocations ---------------------------------------------------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A few real files and folders the wrong invocations point at."""
    d = tmp_path_factory.mktemp("cli")
    (d / "empty").mkdir()
    (d / "afile").write_text("not a folder\n")
    (d / "media").mkdir()
    (d / "media" / "x.wav").write_bytes(b"RIFF not really a wav file")
    (d / "media" / "x.txt").write_text("hello\n")
    return d


def _cases(f: Path):
    model, cb = str(default_model_path()), str(default_codebook_path())
    e, m = str(f / "empty"), str(f / "missing")
    return [
        # say
        (["say", "", "-o", f / "a.mp4"], 2, "nothing to say"),
        (["say", "hello"], 2, "give -o"),
        (["say", "hello", "--rate", "0", "-o", f / "a.mp4"], 2, "--rate: must be >= 0.25"),
        (["say", "hello", "--rate", "-1", "-o", f / "a.mp4"], 2, "--rate"),
        (["say", "hello", "--size", "0", "0", "-o", f / "a.mp4"], 2, "--size: must be >= 64"),
        (["say", "hello", "--size", "10", "10", "-o", f / "a.mp4"], 2, "--size"),
        (["say", "hello", "--size", "101", "200", "-o", f / "a.mp4"], 2, "must be even"),
        (["say", "hello", "--smoothing", "-5", "-o", f / "a.mp4"], 2, "--smoothing"),
        (["say", "hello", "--n", "0", "-o", f / "a.mp4"], 2, "--n: must be >= 1"),
        (["say", "hello", "--mode", "nope", "-o", f / "a.mp4"], 2, "invalid choice"),
        (["say", "hello", "-o", f / "sub" / "a.mp4"], 2, "does not exist (create it, or "
                                                        "add --mkdir)"),
        (["say", "hello", "-o", f / "afile" / "a.mp4"], 2, "is not a folder"),
        (["say", "hello", "-o", f / "d.avi"], 2, "'.avi' is not a format"),
        (["say", "hello", "-o", f / "noext"], 2, "no file extension"),
        (["say", "hello", "-o", f / "empty"], 2, "no file extension"),
        (["say", "hello", "-m", m, "-o", f / "a.mp4"], 66, "no such file (--model)"),
        (["say", "hello", "-m", README, "-o", f / "a.mp4"], 65,
         "not a vsynth face model file"),
        (["say", "hello", "--codebook", model, "-o", f / "a.mp4"], 65, "expected 'vsynth."
                                                                        "codebook'"),
        (["say", "--phones", m, "-o", f / "a.mp4"], 66, "no such file (--phones)"),
        (["say", "--phones", README, "--params", f / "t.npz"], 65, "README.md"),
        # render
        (["render", "--sweep", "-o", f / "x.avi"], 2, "'.avi' is not a format"),
        (["render", "--fps", "0", "-o", f / "x.png"], 2, "--fps: must be > 0"),
        (["render", "--modes", "0", "-o", f / "x.png"], 2, "--modes"),
        (["render", "--params", m, "-o", f / "x.png"], 66, "no such file"),
        (["render", "--params", README, "-o", f / "x.png"], 65, "not an .npz file"),
        # model
        (["model", "info", m], 66, "no such file"),
        (["model", "info", README], 65, "not a vsynth face model file"),
        (["model", "info", cb], 65, "expected 'vsynth.face_model'"),
        (["model", "build", e, "-o", f / "m.npz", "--shape-variance", "1.5"], 2,
         "must be <= 1"),
        (["model", "build", m, "-o", f / "m.npz"], 66, "no such folder"),
        (["model", "build", e, "-o", f / "m.npz"], 65, "no .pts files"),
        (["model"], 2, "required: ACTION"),
        # codebook
        (["codebook", "info", m], 66, "no such file"),
        (["codebook", "info", model], 65, "expected 'vsynth.codebook'"),
        (["codebook", "build", "--tracks", m, "--alignments", e, "-m", model, "-o",
          f / "c.npz"], 66, "no such folder (--tracks)"),
        (["codebook", "build", "--tracks", e, "--alignments", e, "-m", model, "-o",
          f / "c.npz", "--max-lost", "2"], 2, "--max-lost: must be <= 1"),
        (["codebook", "build", "--tracks", e, "--alignments", e, "-m", model, "-o",
          f / "c.npz"], 65, "no track files"),
        (["codebook", "similarity", "--png", f / "s.jpg"], 2, "'.jpg' is not a format"),
        # track
        (["track", m, "-m", model], 66, "no such file"),
        (["track", README, "-m", model, "-j", "0"], 2, "--jobs: must be >= 1"),
        (["track", README, "-m", README, "-o", f / "tr"], 65, "not a vsynth face model"),
        # align
        (["align", m, "-o", f / "al"], 66, "no such folder"),
        (["align", e, "-o", f / "al"], 66, "no media files"),
        (["align", e, "-o", f / "al", "--limit", "0"], 2, "--limit"),
        # speech
        (["speech"], 2, "required: ACTION"),
        (["speech", "phones", "  "], 2, "nothing to say"),
        (["speech", "phones", "hi", "--rate", "9"], 2, "--rate: must be <= 4"),
        (["speech", "phones", "hi", "--durations", m], 66, "no such file"),
        (["speech", "phones", "hi", "--durations", README], 65, "README.md"),
        (["speech", "inventory", m], 66, "no such folder"),
        (["speech", "inventory", e], 65, "no .TextGrid files"),
        (["speech", "pronounce", "--no-g2p", "blue", "qqzzx"], 65, "qqzzx"),
        (["speech", "durations", e, "--holdout", "-1"], 2, "--holdout"),
        # evaluate
        (["evaluate", "-m", model, "--tracks", e, "--alignments", e, "-o", f / "ev"], 2,
         "give --test-tracks"),
        (["evaluate", "-m", model, "--tracks", e, "--alignments", e, "-o", f / "ev", "--n",
          "0"], 2, "--n"),
        (["evaluate", "-m", model, "--tracks", e, "--alignments", e, "-o", f / "ev",
          "--modes", "shape,wobbly", "--loo", "2"], 2, "unknown mode(s) wobbly"),
        (["evaluate", "-m", m, "--tracks", e, "--alignments", e, "-o", f / "ev", "--loo",
          "2"], 66, "no such file"),
        # codec
        (["codec"], 2, "required: ACTION"),
        (["codec", "rate", README, "--bundle", "0"], 2, "--bundle: must be >= 1"),
        (["codec", "rate", m], 66, "no such file"),
        (["codec", "rate", README], 65, "not a .npy or .npz file"),
        (["codec", "info", "-m", README], 65, "not a vsynth face model file"),
        # turing
        (["turing", "serve", m], 66, "no such folder"),
        (["turing", "serve", e, "--port", "70000"], 2, "--port: must be <= 65535"),
        (["turing", "report", e], 65, "study"),
        (["turing", "simulate", e, "--accuracy", "shape=2"], 2, "P from 0 to 1"),
        (["turing", "prepare", "--from-clips", m, "-o", f / "st"], 66, "no such folder"),
        (["turing", "prepare", "--from-clips", e, "-o", f / "st", "-k", "0"], 2,
         "--sentences/-k: must be >= 1"),
        # calibrate
        (["calibrate", m, "-o", f / "cal"], 66, "no such folder"),
        (["calibrate", e, "-o", f / "cal", "--frames", "1"], 2, "--frames: must be >= 3"),
        (["calibrate", e, "-o", f / "cal"], 65, "no video files"),
    ]


def _case_id(case):
    argv, code, _ = case
    return f"{code}-" + "-".join(str(a) for a in argv[:2] if not str(a).startswith("/"))


@pytest.mark.parametrize("index", range(len(_cases(Path("/x")))),
                         ids=[_case_id(c) for c in _cases(Path("/x"))])
def test_wrong_invocation(index, files, capsys):
    argv, want, fragment = _cases(files)[index]
    code, _, err = run(argv, capsys)
    assert code == want, err
    assert fragment in err, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if want == 2:   # the usage line, then argparse-style "vsynth CMD: error: ..."
        assert lines[0].startswith("usage: vsynth"), err
        assert any(": error: " in ln for ln in lines), err
    else:           # exactly one line (warnings aside)
        errors = [ln for ln in lines if ": error: " in ln]
        assert len(errors) == 1 and len(lines) == 1 + sum(": warning: " in ln
                                                          for ln in lines), err
    assert not (files / "sub").exists()   # nothing created on the way


def test_partial_failure_is_1(files, tmp_path, capsys):
    """A run that finishes with some items failed lists them and exits 1."""
    code, _, err = run(["track", README, "-m", default_model_path(), "-o", tmp_path / "t",
                        "-j", "1"], capsys)
    assert code == 1 and "README: VideoError" in err and "Traceback" not in err
    code, out, err = run(["align", files / "media", "-o", tmp_path / "al", "-j", "1"], capsys)
    assert code == 1 and "x: " in err and "Traceback" not in err
    assert json.loads(out.splitlines()[-1])["failed"] == 1


def test_internal_error_is_one_line_and_70(monkeypatch, capsys):
    import vsynth.commands.model as model_cmd

    def boom(args):
        raise ValueError("rate must be positive\nsecond line")

    monkeypatch.setattr(model_cmd, "run_info", boom)
    code, _, err = run(["model", "info"], capsys)
    assert code == 70
    assert err.strip().splitlines() == [
        "vsynth.model: error: internal error: ValueError: rate must be positive (a bug; "
        "run with --debug for the traceback)"]
    code, _, err = run(["--debug", "model", "info"], capsys)
    assert code == 70 and "Traceback" in err and "ValueError: rate must be positive" in err
    code, _, err = run(["model", "info", "--debug"], capsys)   # after the command too
    assert code == 70 and "Traceback" in err


def test_io_error_is_74_and_cannot_create_is_73(monkeypatch, files, capsys):
    import vsynth.commands.model as model_cmd

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", "out.npz")

    monkeypatch.setattr(model_cmd, "run_info", full)
    code, _, err = run(["model", "info"], capsys)
    assert code == 74 and err.strip() == "vsynth.model: error: out.npz: no space left on device"
    code, _, err = run(["say", "hello", "-o", files / "afile" / "deeper" / "a.mp4", "--mkdir"],
                       capsys)
    assert code == 73 and "cannot create folder" in err and "Traceback" not in err


def test_missing_extra_is_bad_configuration_78(grid_dir, tmp_path, monkeypatch, capsys):
    """Without dlib (the calibrate extra) calibration stops with 78 and says what to
    install."""
    monkeypatch.setitem(sys.modules, "dlib", None)   # `import dlib` raises ImportError
    code, _, err = run(["calibrate", grid_dir, "-o", tmp_path / "cal", "--frames", "3",
                        "--every", "100"], capsys)
    assert code == 78 and "pip install 'vsynth[calibrate]'" in err and "Traceback" not in err


def test_console_script_exit_status(tmp_path):
    """The real process: exit status, usage line, no traceback."""
    r = subprocess.run([sys.executable, "-m", "vsynth.cli", "say", "hello", "--rate", "0",
                        "-o", str(tmp_path / "a.mp4")], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.startswith("usage: vsynth say")
    assert r.stderr.strip().splitlines()[-1] == ("vsynth say: error: argument --rate: must "
                                                 "be >= 0.25, got 0")
    r = subprocess.run([sys.executable, "-m", "vsynth.cli", "model", "info",
                        str(tmp_path / "nope.npz")], cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 66 and r.stderr.count("\n") == 1 and "nope.npz" in r.stderr


# ---- outputs -------------------------------------------------------------------------
def test_mkdir_creates_the_folder_and_says_so(tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "p.TextGrid"
    code, _, err = run(["speech", "phones", "hello", "--textgrid", out], capsys)
    assert code == 2 and "add --mkdir" in err and not out.parent.parent.exists()
    code, _, err = run(["speech", "phones", "hello", "--textgrid", out, "--mkdir", "-v"],
                       capsys)
    assert code == 0 and out.is_file()
    assert f"vsynth: info: created folder {out.parent}" in err


@pytest.mark.parametrize("suffix, fmt, codec", [(".mkv", "matroska", "h264"),
                                                (".webm", "matroska", "vp9"),
                                                (".gif", "gif", "gif")])
def test_container_follows_the_extension(suffix, fmt, codec, tmp_path, capsys):
    import av

    out = tmp_path / f"hi{suffix}"
    code, _, err = run(["say", "hi", "-o", out], capsys)
    assert code == 0, err
    with av.open(str(out)) as c:
        assert fmt in c.format.name and c.streams.video[0].codec_context.name == codec
        assert sum(1 for _ in c.decode(video=0)) > 10


def test_video_formats_agree_and_are_refused_when_unknown(tmp_path):
    import numpy as np

    from vsynth.commands.options import VIDEO
    from vsynth.errors import UsageError, VideoError
    from vsynth.video import CONTAINERS, VideoWriter

    assert set(VIDEO) <= set(CONTAINERS)
    with pytest.raises(VideoError, match=r"cannot write \.avi"):
        VideoWriter(tmp_path / "x.avi")
    with pytest.raises(UsageError, match="holds no audio"):
        VideoWriter(tmp_path / "x.gif", audio=np.zeros(1600, np.float32))
    assert list(tmp_path.iterdir()) == []   # nothing left behind


def test_receiver_refuses_an_unknown_video_format(tmp_path):
    r = subprocess.run([sys.executable, "-m", "firmware_host.receive", "--check-config",
                        "-c", str(REPO / "systemd" / "receive.toml"), "--output",
                        f"file:{tmp_path}/x.avi"], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 78 and "cannot write .avi" in r.stderr


def test_quiet_by_default(tmp_path, capsys):
    """A successful command prints nothing on stderr unless -v; -q hides warnings."""
    code, _, err = run(["say", "hello", "--params", tmp_path / "t.npz"], capsys)
    assert code == 0 and err == ""
    code, _, err = run(["-v", "say", "hello", "--params", tmp_path / "t.npz"], capsys)
    assert code == 0 and "vsynth.pipelines.say: info: " in err
    code, _, err = run(["say", "hello 🙂", "--no-audio", "--params", tmp_path / "t.npz"],
                       capsys)
    assert err.strip() == ("vsynth.speech.text: warning: dropped 1 word that has no English "
                           "letters or numbers: 🙂")
    code, _, err = run(["say", "hello 🙂", "--params", tmp_path / "t.npz"], capsys)  # voiced
    assert code == 0 and len(err.splitlines()) == 1 and ": warning: " in err and "🙂" in err
    code, _, err = run(["-q", "say", "hello 🙂", "--params", tmp_path / "t.npz"], capsys)
    assert code == 0 and err == ""


def test_model_info_shows_no_build_path(capsys):
    """The bundled model's header records an absolute build path; `model info` shows
    only its last part."""
    code, out, _ = run(["model", "info"], capsys)
    info = json.loads(out)
    assert code == 0 and "/" not in info["settings"]["source"]
    assert "/tmp/" not in out and "/home/" not in out
