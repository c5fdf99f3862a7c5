"""The import graph of the product code, checked against its declared floors.

The units are the subpackages and top-level modules of `autolabel` (`autolabel.io`,
`autolabel.bev`, ...) and the packages `schemas`, `workers` and `server`. Every import in
their files counts, also those inside functions and under `if TYPE_CHECKING:` (a deferred
import is still an arrow). The script prints, per unit, the units it imports, and exits 1
when

- the modules import each other in a cycle (inside a unit or across units), or the units do,
- a unit imports one on a higher floor than its own (`FLOORS`, bottom first),
- or a unit has no floor.

    python tools/import_graph.py [--root DIR]
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable
from pathlib import Path

PACKAGES = ("autolabel", "schemas", "workers", "server")

# The floors, bottom first: a unit may import units on its own floor or below, never above.
# A unit not listed is an error, so a new module gets a floor when it is added.
FLOORS: tuple[tuple[str, ...], ...] = (
    (
        "autolabel",
        "schemas",
        "autolabel.device_spec",
        "autolabel.child_process",
        "autolabel.console",
    ),
    ("autolabel.grid",),
    ("autolabel.elements",),
    ("autolabel.geodesy", "autolabel.scene", "autolabel.world"),
    ("autolabel.raster", "autolabel.maptr_format"),
    ("autolabel.io",),
    ("autolabel.maps",),
    ("autolabel.tracing", "autolabel.metrics_reference", "autolabel.metrics"),
    ("autolabel.geojson_export",),
    ("autolabel.sim",),
    ("autolabel.logs",),
    ("autolabel.bev", "autolabel.camera_bev", "autolabel.keyframe_lidar"),
    ("autolabel.model_input",),
    ("autolabel.model",),
    ("autolabel.dataset", "autolabel.datagen"),
    ("autolabel.predict", "autolabel.rerun_log", "autolabel.rerun_hub"),
    ("autolabel.fusion", "autolabel.label_observers"),
    ("autolabel.confidence",),
    ("autolabel.pipeline", "autolabel.train", "autolabel.review_samples"),
    ("autolabel.service_process", "autolabel.worker_pool"),
    ("server",),
    ("workers",),
    # The CLI loads its commands by name (importlib) and they import its UserError.
    ("autolabel.commands", "autolabel.cli"),
)


def unit_of(module: str) -> str | None:
    """The unit a dotted module name belongs to, None for a module outside the product."""
    parts = module.split(".")
    if parts[0] not in PACKAGES:
        return None
    if parts[0] != "autolabel" or len(parts) == 1:
        return parts[0]
    return ".".join(parts[:2])


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, module: str, known: set[str]) -> set[str]:
    """The product modules (of `known`) that `path`, the module `module`, imports.

    `from pkg import name` imports the module `pkg.name` when there is one, else `pkg` (a
    name defined in its `__init__`)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            for alias in node.names:
                sub = f"{stem}.{alias.name}"
                out.add(sub if sub in known else stem)
    return {m for m in out if m in known and m != module}


def module_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the product modules it imports."""
    files = {
        module_name(p, root): p for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))
    }
    known = set(files)
    return {mod: imported_modules(path, mod, known) for mod, path in files.items()}


def unit_graph(modules: dict[str, set[str]]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for mod, deps in modules.items():
        src = unit_of(mod)
        assert src is not None
        graph.setdefault(src, set())
        graph[src].update(u for u in (unit_of(d) for d in deps) if u and u != src)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def floor_of() -> dict[str, int]:
    out: dict[str, int] = {}
    for k, floor in enumerate(FLOORS):
        for unit in floor:
            assert unit not in out, f"{unit} is on two floors"
            out[unit] = k
    return out


def problems(modules: dict[str, set[str]]) -> list[str]:
    """What breaks the floors: units without a floor, imports up the floors, cycles."""
    floors = floor_of()
    units = unit_graph(modules)
    out = [f"unit {u} has no floor in FLOORS" for u in sorted(units) if u not in floors]
    upward: dict[tuple[str, str], list[str]] = {}
    for src, deps in sorted(modules.items()):
        su = unit_of(src) or ""
        for dst in sorted(deps):
            du = unit_of(dst) or ""
            if su in floors and du in floors and floors[du] > floors[su]:
                upward.setdefault((su, du), []).append(f"{src} -> {dst}")
    for (su, du), via in sorted(upward.items()):
        out.append(f"upward import {su} -> {du}: {', '.join(via)}")
    out += [f"unit cycle: {' <-> '.join(c)}" for c in cycles(units)]
    out += [f"module cycle: {' <-> '.join(c)}" for c in cycles(modules)]
    return out


def render(units: dict[str, set[str]]) -> Iterable[str]:
    floors = floor_of()
    for unit in sorted(units, key=lambda u: (floors.get(u, -1), u)):
        deps = sorted(units[unit], key=lambda u: (floors.get(u, -1), u))
        yield f"[{floors.get(unit, '?')}] {unit} -> {', '.join(deps) or '-'}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent)
    args = parser.parse_args(argv)
    modules = module_graph(args.root)
    for line in render(unit_graph(modules)):
        print(line)
    found = problems(modules)
    for p in found:
        print(f"ERROR: {p}", file=sys.stderr)
    if not found:
        print(f"{len(modules)} modules: no cycle, no import up the floors")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
