"""Model headers record portable provenance, never the build machine's paths."""

from __future__ import annotations

from vsynth.cli import main
from vsynth.model import load_model


def _strings(obj):
    if isinstance(obj, str):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)


def test_model_build_records_names_not_paths(grid_calibration, tmp_path, capsys):
    import shutil

    folder = tmp_path / "labels"        # 20 of the calibrated frames: quicker to build
    folder.mkdir()
    for pts in sorted(grid_calibration[0].glob("*.pts"))[::5]:
        shutil.copy(pts, folder)
        shutil.copy(pts.with_suffix(".png"), folder)
    out = tmp_path / "m.npz"
    assert main(["model", "build", str(folder), "-o", str(out)]) == 0
    settings = load_model(out).settings
    assert settings["source"] == "labels" and len(settings["frames"]) == 20
    assert not [s for s in _strings(settings) if s.startswith("/") or str(tmp_path) in s]
    assert main(["model", "info", str(out)]) == 0
    assert str(tmp_path) not in capsys.readouterr().out

