"""The architecture: dependencies point one way, and the data ships with the package."""

import ast
import sys
from importlib import resources
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
STDLIB = set(sys.stdlib_module_names)
ALLOWED = {
    "comms": {"comms", "zenoh"},
    "agents": {"agents", "comms", "numpy", "scipy"},
}


def imported_roots(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


@pytest.mark.parametrize("package", list(ALLOWED))
def test_package_imports_only_what_the_design_allows(package):
    for path in (ROOT / package).rglob("*.py"):
        bad = set(imported_roots(path)) - STDLIB - ALLOWED[package] - {"__future__"}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_pattern_data_is_found_through_the_package():
    text = resources.files("scenarios").joinpath("patterns/love.csv").read_text()
    assert "x,y" in text
