"""The package's layers (docs/architecture.md): envs -> core -> algos -> runtime -> tools -> cli,
each importing only those below it, and nothing inside the package importing its face."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rljax"
LAYERS = ("envs", "core", "algos", "runtime", "tools", "cli")


def lint_imports() -> str:
    """The `lint-imports` executable beside this interpreter, or on PATH."""
    beside = Path(sys.executable).with_name("lint-imports")
    found = str(beside) if beside.exists() else shutil.which("lint-imports")
    if found is None:
        pytest.fail("lint-imports is not installed: pip install -e '.[test]'")
    return found


def test_the_import_linter_layers_contract_is_kept():
    result = subprocess.run([lint_imports(), "--no-cache"], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 kept, 0 broken" in result.stdout, result.stdout


def test_the_contract_lists_the_layers_top_down():
    import tomllib

    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")["layers"]
    assert layers == [f"rljax.{name}" for name in reversed(LAYERS)]


def test_every_module_lives_in_a_layer():
    """A module beside the layers would escape the contract (the face, the entry point and the
    version excepted)."""
    loose = sorted(
        p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py", "_version.py")
    )
    assert loose == []
    assert sorted(p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__") == sorted(LAYERS)


def face_imports(path: Path) -> list[str]:
    """`import rljax` and `from rljax import NAME` where NAME is not a subpackage, in `path`."""
    subpackages = {p.name for p in PACKAGE.iterdir() if p.is_dir()} | {"_version"}
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [f"line {node.lineno}: import rljax" for a in node.names if a.name == "rljax"]
        elif isinstance(node, ast.ImportFrom) and node.module == "rljax" and node.level == 0:
            found += [f"line {node.lineno}: from rljax import {a.name}"
                      for a in node.names if a.name not in subpackages]
    return found


def test_nothing_inside_the_package_imports_its_face():
    offenders = {
        str(path.relative_to(ROOT)): found
        for path in PACKAGE.rglob("*.py")
        if path != PACKAGE / "__init__.py" and (found := face_imports(path))
    }
    assert offenders == {}


def test_the_face_check_finds_an_import_of_the_face(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import rljax\nfrom rljax import make, envs\nfrom rljax.core import config\n")
    assert face_imports(module) == ["line 1: import rljax", "line 2: from rljax import make"]
