#!/usr/bin/env python3
"""Draw the package import graph of vsynth and firmware_host as an SVG.

    python tools/draw_architecture.py [-o docs/architecture.svg] [--check]

Reads every module's imports (``ast``, nothing is imported), groups modules into packages
(``vsynth/<package>/``; ``vsynth/*.py`` as *base*; ``vsynth/cli.py`` with
``vsynth/commands/`` as *cli*; ``firmware_host/<package>/`` as ``firmware_host.<package>``),
places each package on the row of its longest import chain above *base*, and draws an
arrow from importer to imported package for every import between packages: bold where no
longer path implies it (the transitive reduction: the layers), faint where one does.
``--check`` exits 1 if the file on disk differs from what the code gives now
(tests/test_layers.py runs it).
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path
from xml.sax.saxutils import escape

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "architecture.svg"

#: Box fill by family: the model/fit/render core, the stand-alone layers, the top, the box.
COLOURS = {"core": "#dbe9f6", "alone": "#dff0d8", "top": "#fbe5c8", "box": "#e8e8e8",
           "base": "#f4f4f4"}
FAMILY = {"speech": "alone", "codec": "alone", "evaluate": "top", "pipelines": "top",
          "speaker": "top", "cli": "top",
          "base": "base"}


#: Top-level firmware_host modules that its subpackages import get a box of their own
#: (filled in by package_graph), so the picture has no cycles.
SHARED: set[str] = set()


def group_of(path: Path) -> str:
    """The package a module belongs to (see the module docstring)."""
    rel = path.relative_to(REPO).with_suffix("").parts
    if ".".join(rel) in SHARED:
        return ".".join(rel)
    if rel[0] == "vsynth":
        if len(rel) == 2:
            return "cli" if rel[1] == "cli" else "base"
        return "cli" if rel[1] == "commands" else rel[1]
    if len(rel) > 2 and (REPO / rel[0] / rel[1]).is_dir():
        return f"{rel[0]}.{rel[1]}"
    return rel[0]


def group_of_name(name: str) -> str | None:
    """The package an imported dotted name belongs to, or None outside the project."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        base = REPO.joinpath(*parts[:n])
        for cand in (base.with_suffix(".py"), base / "__init__.py"):
            if cand.is_file():
                return group_of(cand)
    return None


def _module_name(path: Path) -> list[str]:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def imports_of(path: Path) -> set[str]:
    """Dotted names a module imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = _module_name(path)[:-1] if path.name != "__init__.py" else _module_name(path)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def package_graph() -> dict[str, set[str]]:
    """The packages each package imports (the picture shows only these, so it changes
    when the structure does, not with every edit)."""
    edges: dict[str, set[str]] = defaultdict(set)
    paths = sorted(p for top in ("vsynth", "firmware_host") for p in (REPO / top).rglob("*.py"))
    SHARED.clear()
    for path in paths:
        if path.relative_to(REPO).parts[0] == "firmware_host" and "." in group_of(path):
            for name in imports_of(path):
                parts = name.split(".")
                if parts[0] == "firmware_host" and len(parts) > 1 and \
                        (REPO / "firmware_host" / f"{parts[1]}.py").is_file():
                    SHARED.add(f"firmware_host.{parts[1]}")
    for path in paths:
        g = group_of(path)
        edges[g]
        for name in imports_of(path):
            h = group_of_name(name)
            if h and h != g:
                edges[g].add(h)
    return dict(edges)


def _reach(edges, a, skip_direct=None) -> set[str]:
    seen, todo = {a}, [b for b in edges[a] if b != skip_direct]
    while todo:
        b = todo.pop()
        if b not in seen:
            seen.add(b)
            todo.extend(edges.get(b, ()))
    return seen


def reduce(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """Drop each edge a -> b that another path from a already implies."""
    return {a: {b for b in bs if b not in _reach(edges, a, skip_direct=b)}
            for a, bs in edges.items()}


def depths(edges: dict[str, set[str]]) -> dict[str, int]:
    """Length of each package's longest import chain (0: it imports nothing)."""
    depth: dict[str, int] = {}

    def d(a, stack=()):
        if a not in depth:
            below = [d(b, stack + (a,)) for b in edges[a] if b not in stack]
            depth[a] = 1 + max(below) if below else 0
        return depth[a]

    for a in sorted(edges):
        d(a)
    return depth


def layout(edges: dict[str, set[str]], drawn: dict[str, set[str]]):
    """Rows of packages (bottom-up) with a waypoint in every row an arrow passes.

    Returns ``(rows, routes)``: ``rows[r]`` lists packages and waypoints (tuples) in
    left-to-right order; ``routes[(a, b)]`` the waypoints of the arrow a -> b, top down.
    """
    depth = depths(edges)
    rows: list[list] = [[] for _ in range(max(depth.values()) + 1)]
    for a in sorted(depth):
        rows[depth[a]].append(a)
    routes, up = {}, defaultdict(set)   # up[x]: what x hangs from in the row above
    for a in sorted(drawn):
        for b in sorted(drawn[a]):
            prev, route = a, []
            for r in range(depth[a] - 1, depth[b], -1):
                w = (a, b, r)
                rows[r].append(w)
                route.append(w)
                up[w].add(prev)
                prev = w
            up[b].add(prev)
            routes[(a, b)] = route
    down = defaultdict(set)
    for x, ps in up.items():
        for p in ps:
            down[p].add(x)
    # Order each row by the mean position of its neighbours in the next row (barycentres,
    # sweeping up and down); the appliance's packages and arrows stay on the right.
    def side(x):
        return (x[0] if isinstance(x, tuple) else x).startswith("firmware_host")

    for sweep in range(12):
        order = range(1, len(rows)) if sweep % 2 == 0 else range(len(rows) - 2, -1, -1)
        for r in order:
            ref = rows[r - 1] if sweep % 2 == 0 else rows[r + 1]
            pos = {x: i / max(1, len(ref) - 1) for i, x in enumerate(ref)}
            nb = down if sweep % 2 == 0 else up
            cur = {x: i / max(1, len(rows[r]) - 1) for i, x in enumerate(rows[r])}
            # summed in sorted order: a set's order (the hash seed) must not change a tie
            rows[r].sort(key=lambda x: (side(x), sum(sorted(pos.get(n, cur[x]) for n in nb[x]))
                                        / len(nb[x]) if nb[x] else cur[x]))
    return rows, routes


def svg(edges) -> str:
    """The picture: one box a package, rows bottom-up, arrows importer -> imported."""
    drawn = {a: bs - {"base"} for a, bs in edges.items()}   # every package may use base
    direct = reduce(edges)
    rows, routes = layout(edges, drawn)
    box_w, box_h, gap, way_w, row_gap, margin = 170, 32, 22, 10, 56, 20
    widths = [sum(box_w + gap if isinstance(x, str) else way_w for x in row) for row in rows]
    width = max(widths) + 2 * margin
    height = len(rows) * (box_h + row_gap) - row_gap + 2 * margin + 60
    xy = {}
    for r, row in enumerate(rows):
        y = margin + (len(rows) - 1 - r) * (box_h + row_gap)
        x = (width - widths[r]) / 2 + gap / 2
        for item in row:
            w = box_w if isinstance(item, str) else way_w
            xy[item] = (x + w / 2, y)          # centre x, top y
            x += w + (gap if isinstance(item, str) else 0)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" '
           f'height="{height:.0f}" viewBox="0 0 {width:.0f} {height:.0f}" '
           'font-family="Helvetica, Arial, sans-serif">',
           '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" '
           'markerWidth="7" markerHeight="7" orient="auto-start-reverse">'
           '<path d="M 0 0 L 10 5 L 0 10 z" fill="#555"/></marker></defs>',
           f'<rect width="{width:.0f}" height="{height:.0f}" fill="white"/>']
    for (a, b), route in sorted(routes.items()):
        pts = [(xy[a][0], xy[a][1] + box_h)]
        for w in route:
            pts += [(xy[w][0], xy[w][1]), (xy[w][0], xy[w][1] + box_h)]
        pts.append((xy[b][0], xy[b][1]))
        d = f"M {pts[0][0]:.0f} {pts[0][1]:.0f}"
        for (x1, y1), (x2, y2) in zip(pts, pts[1:], strict=False):
            if x1 == x2:
                d += f" L {x2:.0f} {y2:.0f}"
            else:
                m = (y1 + y2) / 2
                d += f" C {x1:.0f} {m:.0f}, {x2:.0f} {m:.0f}, {x2:.0f} {y2:.0f}"
        # An import that a longer path implies too is faint: every real edge shows, and the
        # bold ones read as the layers.
        style = ('stroke="#777" stroke-width="1.2"' if b in direct[a] else
                 'stroke="#c4c4c4" stroke-width="0.8"')
        out.append(f'<path d="{d}" fill="none" {style} marker-end="url(#arrow)"/>')
    for a, (cx, y) in sorted((k, v) for k, v in xy.items() if isinstance(k, str)):
        x = cx - box_w / 2
        fam = "box" if a.startswith("firmware_host") else FAMILY.get(a, "core")
        out.append(f'<rect x="{x:.0f}" y="{y:.0f}" width="{box_w}" height="{box_h}" rx="6" '
                   f'fill="{COLOURS[fam]}" stroke="#666"/>')
        out.append(f'<text x="{cx:.0f}" y="{y + box_h / 2 + 5:.0f}" font-size="13" '
                   f'font-weight="bold" text-anchor="middle">{escape(a)}</text>')
    legend = [("core", "model layers"), ("alone", "numpy/scipy only"),
              ("top", "evaluation and CLI"), ("box", "appliance (firmware_host)"),
              ("base", "errors, files, video, logs")]
    lx, ly = margin, height - 40
    for fam, text in legend:
        out.append(f'<rect x="{lx}" y="{ly}" width="14" height="14" fill="{COLOURS[fam]}" '
                   'stroke="#666"/>')
        out.append(f'<text x="{lx + 20}" y="{ly + 12}" font-size="12">{escape(text)}</text>')
        lx += 30 + 7 * len(text)
    out.append(f'<text x="{margin}" y="{height - 8}" font-size="11" fill="#444">An arrow: '
               'the upper package imports the lower (faint: an import a longer path implies as '
               'well; not drawn: those of base). Generated by tools/draw_architecture.py.</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--out", type=Path, default=OUT)
    p.add_argument("--check", action="store_true",
                   help="exit 1 if the file differs from the code's current graph")
    args = p.parse_args(argv)
    text = svg(package_graph())
    if args.check:
        if not args.out.is_file() or args.out.read_text() != text:
            print(f"{args.out} is out of date: run python tools/draw_architecture.py",
                  file=sys.stderr)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
