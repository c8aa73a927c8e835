"""pyproject.toml declares what the package imports, and the version is written once."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest
from conftest import ROOT

import limbtrack

tomllib = pytest.importorskip("tomllib") if sys.version_info >= (3, 11) else None
if tomllib is None:
    pytest.skip("tomllib needs Python 3.11", allow_module_level=True)

# import name -> distribution name, where they differ
DISTRIBUTION = {"pinocchio": "pin", "PIL": "pillow"}
# used without an import statement
BY_METADATA = {"example-robot-data"}  # catalog.py finds its URDFs through importlib.metadata


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0].lower() for r in requirements}


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """Third-party top-level packages a module imports: (at module level, inside functions)."""
    tree = ast.parse(path.read_text())
    top, lazy = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module.split(".")[0]]
        else:
            continue
        at_top = node in tree.body or any(
            node in getattr(b, "body", []) for b in tree.body if isinstance(b, ast.If)
        )
        for n in names:
            if n in sys.stdlib_module_names or n in ("limbtrack", "__future__"):
                continue
            (top if at_top else lazy).add(DISTRIBUTION.get(n, n).lower())
    return top, lazy


def test_core_dependencies_are_exactly_what_the_package_imports():
    project = _project()
    core = _names(project["dependencies"])
    extras = {k: _names(v) for k, v in project["optional-dependencies"].items()}
    imported: set[str] = set()
    for path in sorted((ROOT / "limbtrack").glob("*.py")):
        top, lazy = _imports(path)
        optional = extras.get(path.stem, set())  # view.py -> [view], batch.py -> [batch]
        assert top - core - optional == set(), f"{path.name} imports undeclared {top - core}"
        imported |= top | lazy
    # Every core dependency is used; the lazy imports of optional features are in an extra.
    assert core - imported - BY_METADATA == set()
    undeclared = imported - core - set().union(*extras.values())
    assert undeclared == set(), f"imported but declared nowhere: {undeclared}"


def test_extras_for_the_replay_and_opensim():
    extras = {k: _names(v) for k, v in _project()["optional-dependencies"].items()}
    assert {"viser", "yourdfpy", "trimesh"} <= extras["view"]
    assert extras["opensim"] == {"opensim"}
    assert {"opensim", "pillow", "pytest", "limbtrack"} <= extras["test"]
    assert not {"yourdfpy", "packaging"} & _names(_project()["dependencies"])


def test_the_version_is_written_once():
    project = _project()
    assert "version" not in project and project["dynamic"] == ["version"]
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    attr = pyproject["tool"]["setuptools"]["dynamic"]["version"]["attr"]
    assert attr == "limbtrack.__version__"
    assert re.fullmatch(r"\d+\.\d+\.\d+", limbtrack.__version__)
