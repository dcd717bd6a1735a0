"""Speaker folders as model arguments: found, or refused with a clear message."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from vsynth.errors import ModelError
from vsynth.paths import codebook_path, default_model_path, model_path, speaker_files

REPO = Path(__file__).resolve().parents[3]


def _folder(tmp_path, files=None, text=None):
    d = tmp_path / "spk"
    d.mkdir()
    (d / "speaker.json").write_text(text if text is not None else json.dumps(
        {"files": files or {}}))
    return d


def test_a_built_folder_resolves_to_its_files(tmp_path):
    d = _folder(tmp_path, {"model": "model.npz", "codebook": "codebook.npz"})
    (d / "model.npz").write_bytes(b"x")
    (d / "codebook.npz").write_bytes(b"y")
    assert speaker_files(d) == (d / "model.npz", d / "codebook.npz")
    assert model_path(d) == d / "model.npz" and codebook_path(str(d)) == d / "codebook.npz"
    assert model_path("some/model.npz") == Path("some/model.npz")
    assert model_path("") == model_path(None) == default_model_path()


@pytest.mark.parametrize("files, text, message", [
    ({}, None, "has no model yet"),
    ({"model": "model.npz", "codebook": "codebook.npz"}, None, "has no model yet"),
    (None, "{not json", "unreadable speaker manifest"),
])
def test_unfinished_or_broken_folders_are_refused(tmp_path, files, text, message):
    d = _folder(tmp_path, files, text)
    with pytest.raises(ModelError, match=message):
        speaker_files(d)


def test_missing_folders_and_plain_folders(tmp_path):
    with pytest.raises(FileNotFoundError):
        speaker_files(tmp_path / "nowhere")
    with pytest.raises(ModelError, match="not a speaker folder"):
        model_path(tmp_path)


def test_the_daemons_refuse_a_folder_without_a_model(tmp_path):
    from firmware_host.daemon.checks import check_model
    from firmware_host.daemon.config import ConfigError

    with pytest.raises(ConfigError, match="not a speaker folder"):
        check_model(str(tmp_path), "model.path")


def test_lower_layers_import_only_the_folder_helpers():
    """vsynth.speaker's submodules (the pipeline) sit at the command-line layer."""
    top = {"cli", "commands", "speaker"}
    bad = []
    for path in sorted((REPO / "vsynth").rglob("*.py")):
        rel = path.relative_to(REPO / "vsynth").parts
        if rel[0] in top or len(rel) == 1:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "vsynth.speaker."):
                bad.append(f"{path}: {node.module}")
    assert not bad
