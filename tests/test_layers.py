"""The import rule of docs/ARCHITECTURE.md ("Packages and the layer rule"), checked on the
module graph that ``tools/imports.py`` reads from the source; and the architecture picture
drawn from the same imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tools.imports import cycles, graph, project_modules

REPO = Path(__file__).resolve().parents[1]

#: vsynth's base modules (``vsynth/*.py`` but the CLI): every layer may import them; they
#: import only each other.
BASE = {"errors", "npzfile", "parallel", "progress", "video", "logs", "httpserve", "paths",
        "__init__"}

#: For each vsynth layer, the layers it may import besides the base, bottom-up.
VSYNTH = {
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
    "evaluate": {"geometry", "model", "fit", "render", "speech", "codebook", "synth",
                 "corpus", "codec"},
}
VSYNTH["pipelines"] = set(VSYNTH) | {"calibrate"}
VSYNTH["speaker"] = VSYNTH["pipelines"] | {"pipelines"}
VSYNTH["cli"] = VSYNTH["speaker"] | {"speaker"}

#: For each firmware_host layer, the layers it may import, bottom-up (``urls`` is the
#: URL parsing the device packages share).
FIRMWARE = {
    "__init__": set(),
    "urls": set(),
    "camera": {"urls"},
    "audio": {"urls", "camera"},
    "link": {"urls"},
    "recording": set(),
    "daemon": {"urls", "camera", "link"},
    "enrol": {"urls", "camera", "audio"},
    "capture": {"urls", "camera", "link", "recording", "daemon"},
    "receive": {"urls", "camera", "link", "recording", "daemon"},
}
DEVICE_LIBS = {"serial", "usb", "v4l2", "linuxpy", "firmware_host"}


def layer_of(module: str) -> str:
    """``vsynth.synth.select`` -> ``synth``; ``vsynth.errors`` -> ``errors`` (a base
    module); ``vsynth.cli`` and ``vsynth.commands.*`` -> ``cli``; ``firmware_host.x.y``
    -> ``x``."""
    parts = module.split(".")
    if len(parts) == 1:
        return "__init__"
    if parts[0] == "vsynth" and parts[1] in ("cli", "commands"):
        return "cli"
    return parts[1]


def _violations() -> list[str]:
    bad = []
    for module, imports in graph().items():
        top, layer = module.split(".")[0], layer_of(module)
        for imp in imports:
            other_top, other = imp.module.split(".")[0], layer_of(imp.module)
            where = f"{module}:{imp.line} imports {imp.module}"
            if top == "vsynth":
                if other_top != "vsynth":
                    bad.append(f"{where}: vsynth never imports firmware_host")
                elif other == layer or other in BASE and layer not in BASE:
                    continue
                elif layer in BASE:
                    if other not in BASE:
                        bad.append(f"{where}: a base module imports only base modules")
                elif layer not in VSYNTH:
                    bad.append(f"{where}: {layer!r} is in no row of the layer table")
                elif other not in VSYNTH[layer]:
                    bad.append(f"{where}: layer {layer!r} may not import {other!r}")
            elif other_top == "firmware_host" and other != layer:
                if layer not in FIRMWARE:
                    bad.append(f"{where}: {layer!r} is in no row of the layer table")
                elif other not in FIRMWARE[layer]:
                    bad.append(f"{where}: firmware_host.{layer} may not import {other!r}")
    return bad


def test_layers():
    """Every project import goes down the table (or stays within its layer)."""
    assert _violations() == []


def test_no_module_cycles():
    """No two modules import each other, directly or around a circle, at module level or
    inside a function."""
    assert cycles(graph()) == []


def test_imports_inside_functions_say_why():
    """A project import inside a function is the exception (at most a tenth of them), and
    each says why on its line or the line above (the CLI keeps --help free of numpy; a
    daemon sets its thread count before numpy loads)."""
    g = graph()
    modules = project_modules()
    nested = [(m, i) for m, imps in g.items() for i in imps if i.nested]
    total = sum(len(imps) for imps in g.values())
    assert len(nested) <= 0.10 * total, f"{len(nested)} of {total} imports inside functions"
    silent = []
    for m, i in nested:
        lines = modules[m].read_text().splitlines()
        near = lines[i.line - 1] + (lines[i.line - 2] if i.line > 1 else "")
        if "#" not in near:
            silent.append(f"{m}:{i.line} -> {i.module}")
    assert silent == [], "imports inside functions without a comment saying why"


def test_device_libraries_only_in_firmware_host():
    import ast

    bad = []
    for path in sorted((REPO / "vsynth").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module
                     and node.level == 0 else [])
            bad += [f"{path}: {n}" for n in names if n.split(".")[0] in DEVICE_LIBS]
    assert bad == []


def test_packages_use_each_others_public_names_only():
    """No module takes a ``_private`` name or module from another package (firmware_host
    uses vsynth's public API; the device packages share nothing private)."""
    import ast

    bad = []
    for module, path in project_modules().items():
        package = module.split(".")[:2]
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or not node.module or node.level:
                continue
            if node.module.split(".")[:2] == package:
                continue
            names = node.module.split(".") + [a.name for a in node.names]
            if any(n.startswith("_") and not n.startswith("__") for n in names):
                bad.append(f"{module}:{node.lineno} from {node.module} import "
                           f"{', '.join(a.name for a in node.names)}")
    assert bad == []


def test_architecture_picture_is_current():
    """docs/architecture.svg is what tools/draw_architecture.py draws from the code now."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "draw_architecture.py"),
                        "--check"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
