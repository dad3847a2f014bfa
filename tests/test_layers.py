"""The package's layers, read from its source (AST, imports inside functions included): imports
run one way, in the order of the data flow, with no cycle; the library never imports the
command line. docs/design.md draws the same table."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import humi

ROOT = Path(humi.__file__).parent

LAYERS: dict[str, int] = {
    # base: one-file modules beside errors.py, and the robot model beneath everything
    **dict.fromkeys(("humi", "errors", "parsers", "geometry", "geometry_torch", "io",
                     "stats", "spans", "bundled", "devices", "camera", "keypoints", "robot",
                     "schema"), 0),
    # the formats the stages hand over, beneath both the stage that writes and the one that
    # reads them
    "ik": 1, "datasets": 1,
    "capture": 2,
    "retarget": 3,
    "preview": 4, "process": 4,
    "interop": 5, "highlevel": 5, "lowlevel": 5, "synthetic": 5,
    "deploy": 6,
    "cli": 7,
}
"""Each unit's layer: a unit imports only from layers below its own (the base's modules also
from each other, without a cycle)."""


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "humi"


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    return ".".join(rel.parts).removesuffix(".__init__")


def _imports(path: Path) -> set[str]:
    """Every ``humi`` module ``path`` imports, at the top or inside a function."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in found if m == "humi" or m.startswith("humi.")}


def _unit_edges() -> dict[str, set[tuple[str, str]]]:
    """unit -> {(imported unit, importing file)}; a name imported from a package that is a
    module of it counts as that module (``from humi import errors``)."""
    edges: dict[str, set[tuple[str, str]]] = defaultdict(set)
    for path in ROOT.rglob("*.py"):
        unit = _unit(_module_name(path))
        for target in _imports(path):
            other = _unit(target)
            if other != unit and other in LAYERS:
                edges[unit].add((other, str(path.relative_to(ROOT))))
    return edges


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)) for p in ROOT.rglob("*.py")}
    assert units - set(LAYERS) == set(), "a new package or module needs a layer in LAYERS"


def test_imports_run_down_the_layers():
    upward = sorted(
        f"{path} ({unit}, layer {LAYERS[unit]}) imports {other} (layer {LAYERS[other]})"
        for unit, targets in _unit_edges().items() for other, path in targets
        if LAYERS[other] > LAYERS[unit] or (LAYERS[other] == LAYERS[unit] > 0))
    assert upward == []


def test_no_cycle_between_units():
    graph = {u: {v for v, _ in targets} for u, targets in _unit_edges().items()}
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*trail, node, nxt]
            if nxt not in state and (cycle := visit(nxt, [*trail, node])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            assert visit(start, []) is None


def test_the_library_never_imports_the_command_line():
    offenders = sorted(str(p.relative_to(ROOT)) for p in ROOT.rglob("*.py")
                       if _unit(_module_name(p)) != "cli"
                       and any(_unit(m) == "cli" for m in _imports(p)))
    assert offenders == []
    assert sorted(p.name for p in ROOT.rglob("commands.py")) == []


def _module_imports(path: Path, modules: set[str]) -> set[str]:
    """The ``humi`` modules ``path`` imports by name, at the top or inside a function: ``from
    a.b import c`` is the module ``a.b.c`` where that is one, else ``a.b`` (its ``__init__``);
    the parent packages Python runs on the way are not counted."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                name = f"{node.module}.{a.name}"
                found.add(name if name in modules else node.module)
    return {m for m in found if m in modules}


def test_no_cycle_between_modules():
    """No module imports one that imports it back, inside a package included (a package's
    ``__init__`` counts as a module: ``from humi.robot import x`` inside ``humi.robot`` runs
    back into it)."""
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {m: _module_imports(p, set(paths)) - {m} for m, p in paths.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                loop = trail[trail.index(nxt):] if nxt in trail else []
                cycles.append(" -> ".join([*loop, node, nxt]))
            elif nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for start in sorted(graph):
        if start not in state:
            visit(start, [])
    assert cycles == []
