"""The architecture: dependencies point one way, no import circles, and the data ships with the package."""

import ast
import functools
import sys
from importlib import resources
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("comms", "agents", "swarm", "scenarios")
STDLIB = set(sys.stdlib_module_names)
ALLOWED = {
    "comms": {"comms", "zenoh"},
    # numba: the brains' per-robot filters are compiled loops (agents.fusion_kernels); it runs on a
    # robot's own CPU (x86-64 and aarch64), as numpy does.
    "agents": {"agents", "comms", "numpy", "numba", "scipy"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


@functools.cache
def imports(path: Path) -> tuple[str, ...]:
    """Every module ``path`` imports at run time (anywhere, functions included; not under TYPE_CHECKING).

    ``from a.b import c`` names ``a.b.c`` when that is a module of ours, else ``a.b``. Parsed once
    per file and process (the tests below read every file, each parse of all of them some 0.4 s).
    """
    found: list[str] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                inner = f"{node.module}.{alias.name}"
                found.append(inner if inner in MODULES else node.module)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    return tuple(found)


def graph() -> dict[str, set[str]]:
    """Our modules and the modules of ours each imports (a package's ``__init__`` stands for it)."""
    return {name: {m for m in imports(path) if m in MODULES and m != name} for name, path in MODULES.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm).

    >>> cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}})
    [['a', 'b']]
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            strong(v)
    return out


def test_the_cycle_finder_finds_a_planted_circle():
    edges = graph()
    planted = {**edges, "swarm.sim.world": edges["swarm.sim.world"] | {"swarm.run.runner"}}
    assert any("swarm.sim.world" in c and "swarm.run.runner" in c for c in cycles(planted))


def test_no_import_circles_among_our_modules():
    assert cycles(graph()) == []


@pytest.mark.parametrize("package", list(ALLOWED))
def test_package_imports_only_what_the_design_allows(package):
    for name, path in MODULES.items():
        if name.split(".")[0] != package:
            continue
        bad = {m.split(".")[0] for m in imports(path)} - STDLIB - ALLOWED[package] - {"__future__"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


LAYERS = [
    ("swarm.sim", ("swarm.run", "swarm.env", "swarm.procs", "swarm.experiments", "swarm.log")),
    ("swarm.scenario", ("swarm.run", "swarm.env", "swarm.procs", "swarm.experiments")),
    ("swarm.log", ("swarm.run", "swarm.env", "swarm.procs")),
    ("swarm.plots", ("swarm.run", "swarm.env", "swarm.procs")),
]
"""(package, what it must not import): the simulator's lower rooms know nothing of the rooms above."""


@pytest.mark.parametrize(("package", "forbidden"), LAYERS)
def test_lower_rooms_do_not_import_the_rooms_above(package, forbidden):
    for name, path in MODULES.items():
        if name == package or name.startswith(package + "."):
            bad = [m for m in imports(path) if m.startswith(forbidden)]
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_only_the_command_line_imports_the_cli():
    for name, path in MODULES.items():
        if not name.startswith("swarm.cli"):
            bad = [m for m in imports(path) if m == "swarm.cli" or m.startswith("swarm.cli.")]
            assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_swarm_has_no_flat_pile_of_modules():
    """Every module of the simulator lives in a sub-package whose name says what is inside."""
    flat = sorted(p.name for p in (ROOT / "swarm").glob("*.py") if p.name != "__init__.py")
    assert flat == []


def test_pattern_data_is_found_through_the_package():
    text = resources.files("scenarios").joinpath("patterns/love.csv").read_text()
    assert "x,y" in text
