"""Every command shown in README.md and docs/*.md runs and gives its exit code.

A documented command is a line ``$ command`` inside a fenced code block (a trailing ``\\``
continues it; lines without ``$`` are illustrations, e.g. a long full run whose small
variant is shown with ``$``). It must exit 0, or N where the line ends in ``# exit N``.
Each document's commands run in order in one bash process, from a scratch folder laid out
like a checkout (``tools/`` and ``systemd/`` of this repository, ``../shared`` the real
data), with ``vsynth``, ``vsynth-capture`` and ``vsynth-receive`` running this checkout's
code. The guides build on each other (``NEEDS``) and share the scratch folder's ``work/``.

README's two set-up commands install the package and run this suite: the test runs the
part of the first after ``pip install . &&`` and skips the second (the fresh-venv check of
both is done by hand and by CI's ``.ci/run``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
DOCS = ["README.md"] + sorted(f"docs/{p.name}" for p in (REPO / "docs").glob("*.md"))
#: What each guide's commands use from another's (run first, once).
NEEDS = {"docs/speaker.md": ["docs/calibrate.md"], "docs/evaluate.md": ["docs/speaker.md"]}
_EXIT = re.compile(r"\s+#\s*exit\s+(\d+)\s*$")


def documented_commands(doc: str) -> list[tuple[str, int]]:
    """``[(command, expected exit code), ...]`` of one document, in order."""
    out, in_block, cont = [], False, None
    for line in (REPO / doc).read_text().splitlines():
        if line.lstrip().startswith("```"):
            in_block, cont = not in_block, None
            continue
        if not in_block:
            continue
        text = line.strip()
        if cont is not None:
            cont += " " + text.rstrip("\\").strip()
            if not text.endswith("\\"):
                out.append(cont)
                cont = None
        elif text.startswith("$ "):
            cmd = text[2:].strip()
            if cmd.endswith("\\"):
                cont = cmd.rstrip("\\").strip()
            else:
                out.append(cmd)
    result = []
    for cmd in out:
        m = _EXIT.search(cmd)
        code = int(m.group(1)) if m else 0
        cmd = _EXIT.sub("", cmd)
        if doc == "README.md":
            if "pytest" in cmd:
                continue
            cmd = re.sub(r"^pip install \S+ && ", "", cmd)
        result.append((cmd, code))
    return result


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder laid out like a checkout beside the data, and an environment whose
    console scripts run this repository's code."""
    if not DATA.is_dir():
        pytest.skip(f"real data not available: {DATA} is missing (the documented "
                    "commands use ../shared/data)")
    root = tmp_path_factory.mktemp("docs")
    (root / "shared").symlink_to(DATA.parent)
    repo = root / "repo"
    repo.mkdir()
    for name in ("tools", "systemd", "docs"):
        (repo / name).symlink_to(REPO / name)
    bin_dir = root / "bin"
    bin_dir.mkdir()
    for script, module in (("vsynth", "vsynth.cli"), ("vsynth-capture", "firmware_host.capture"),
                           ("vsynth-receive", "firmware_host.receive"),
                           ("vsynth-keygen", "firmware_host.daemon.keyfile")):
        p = bin_dir / script
        p.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m {module} "$@"\n')
        p.chmod(0o755)
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
               PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    env.pop("JOURNAL_STREAM", None)
    return repo, env, {}


def _run(doc: str, scratch) -> None:
    repo, env, done = scratch
    for need in NEEDS.get(doc, []):
        if need not in done:
            _run(need, scratch)
    if doc in done:
        assert done[doc] == "ok", f"{doc} failed earlier"
        return
    done[doc] = "failed"
    cmds = documented_commands(doc)
    assert cmds, f"{doc} documents no command"
    rc_file = repo / f".rc-{Path(doc).stem}"
    script = [f": > {rc_file}"]
    for i, (cmd, _) in enumerate(cmds):
        script += [f"echo '+ {cmd}' >&2", cmd, f"echo {i} $? >> {rc_file}"]
    r = subprocess.run(["bash", "-c", "\n".join(script)], cwd=repo, env=env, timeout=1500,
                       capture_output=True, text=True)
    rcs = dict(line.split() for line in rc_file.read_text().splitlines())
    bad = [(cmd, want, rcs.get(str(i))) for i, (cmd, want) in enumerate(cmds)
           if rcs.get(str(i)) != str(want)]
    assert not bad, "\n".join(f"{doc}: `{c}` exited {got}, documented {want}"
                              for c, want, got in bad) + "\n" + r.stderr[-6000:]
    assert "Traceback" not in r.stderr, r.stderr[-6000:]
    done[doc] = "ok"


def test_every_guide_is_covered():
    assert set(DOCS) >= {"README.md", "docs/ARCHITECTURE.md", "docs/calibrate.md",
                         "docs/box.md", "docs/speaker.md", "docs/evaluate.md",
                         "docs/turing.md"}
    # README's first two "$" lines are the set-up commands CI runs (.ci/run takes line 2)
    setup = [ln.strip()[2:] for ln in (REPO / "README.md").read_text().splitlines()
             if ln.strip().startswith("$ ")][:2]
    assert setup[0].startswith("pip install . && vsynth say ")
    assert setup[1] == "pip install -e '.[test]' && python -m pytest -q"


@pytest.mark.parametrize("doc", [d for d in DOCS if d != "docs/ARCHITECTURE.md"])
def test_documented_commands_run(doc, scratch):
    _run(doc, scratch)


def test_documented_outputs(scratch):
    """The guides' results are real: videos decode, the study and the reports exist."""
    import av

    for doc in ("docs/speaker.md", "docs/box.md", "docs/turing.md", "docs/evaluate.md"):
        _run(doc, scratch)
    from firmware_host.recording import recordings

    work = scratch[0] / "work"
    received = recordings(work / "received.mp4")     # stamped: received.STAMP.mp4
    assert received, "no received video"
    for video in ("mine.mp4", "mine.webm", received[-1].name, "bbaf2n-overlay.mp4"):
        with av.open(str(work / video)) as c:
            assert sum(1 for _ in c.decode(video=0)) > 20, video
    assert (work / "study" / "report" / "report.png").is_file()
    assert (work / "eval" / "report.md").is_file() and (work / "bench").is_dir()
