"""The import rule of docs/ARCHITECTURE.md ("Packages and the layer rule"), checked by walking
every module's imports; and the architecture picture drawn from the same imports."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# For each vsynth subpackage, the vsynth subpackages it may import (besides the base modules).
BASE = {"errors", "npzfile", "parallel", "progress", "video", "speaker", "logs", "httpserve",
        "__init__"}
ALLOWED = {
    "geometry": set(),
    "model": {"geometry"},
    "fit": {"geometry", "model"},
    "render": {"geometry", "model"},
    "speech": set(),
    "codec": set(),
    "corpus": {"speech"},
    "calibrate": {"geometry", "model", "corpus"},
    "codebook": {"geometry", "model", "speech", "render"},
    "synth": {"geometry", "model", "render", "speech", "codebook"},
    "evaluate": {"geometry", "model", "fit", "render", "speech", "codebook", "synth", "corpus",
                 "codec"},
}
DEVICE_LIBS = {"serial", "usb", "v4l2", "linuxpy", "firmware_host"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_vsynth_layers():
    bad = []
    for path in sorted((REPO / "vsynth").rglob("*.py")):
        rel = path.relative_to(REPO / "vsynth").parts
        layer = rel[0] if len(rel) > 1 else None
        for name in _imports(path):
            top = name.split(".")[0]
            if top in DEVICE_LIBS:
                bad.append(f"{path}: imports device library {name}")
            if top != "vsynth" or layer not in ALLOWED:
                continue
            parts = name.split(".")
            target = parts[1] if len(parts) > 1 else "__init__"
            if target in BASE or target == layer:
                continue
            if target not in ALLOWED[layer]:
                bad.append(f"{path}: layer {layer!r} imports vsynth.{target}")
    assert not bad, "\n".join(bad)


def test_firmware_host_uses_public_api_only():
    bad = []
    for path in sorted((REPO / "firmware_host").rglob("*.py")):
        for name in _imports(path):
            if name.startswith("vsynth.") and any(p.startswith("_") for p in name.split(".")):
                bad.append(f"{path}: imports private {name}")
    assert not bad, "\n".join(bad)


def test_architecture_picture_is_current():
    """docs/architecture.svg is what tools/draw_architecture.py draws from the code now."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(REPO / "tools" / "draw_architecture.py"),
                        "--check"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
