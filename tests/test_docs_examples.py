"""The docs' Python examples stand as written: the Environments page's first block runs, and every
`module.attribute` that any example in README.md or docs/ takes from rljax exists (the examples that
train are not run here: their names are checked, their runs are the algorithms' own tests)."""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)


EXAMPLES = [(page, index, block) for page in PAGES for index, block in enumerate(python_blocks(page))]


def test_the_environments_example_runs_as_written():
    block = python_blocks(ROOT / "docs" / "environments.md")[0]
    namespace: dict = {}
    exec(compile(block, "docs/environments.md (first example)", "exec"), namespace)
    assert namespace["obs"].shape == (1000, 4) and namespace["rewards"].shape == (1000,)
    assert namespace["info"]["final_observation"].shape == (1000, 4)


def rljax_names(tree: ast.Module) -> dict[str, str]:
    """Names the example binds to rljax modules: `from rljax import ppo`, `import rljax.x.y`,
    `from rljax.core.config import stack`, `from rljax import q_learning as ql`."""
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "rljax":
                    bound[alias.asname or "rljax"] = alias.name if alias.asname else "rljax"
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "rljax":
            for alias in node.names:
                bound[alias.asname or alias.name] = f"{node.module}:{alias.name}"
    return bound


def resolve(spec: str):
    if ":" in spec:
        module, name = spec.split(":")
        parent = importlib.import_module(module)
        if not hasattr(parent, name) and hasattr(parent, "__path__"):
            # `from rljax.tools import tracking` imports the submodule, as Python's import does
            importlib.import_module(f"{module}.{name}")
        return getattr(parent, name)
    return importlib.import_module(spec)


def chains(tree: ast.Module, names: set[str]) -> set[tuple[str, ...]]:
    """Every dotted chain `name.a.b` in the example that starts at one of `names`."""
    found = set()
    for node in ast.walk(tree):
        parts = []
        while isinstance(node, ast.Attribute):
            parts.append(node.attr)
            node = node.value
        if parts and isinstance(node, ast.Name) and node.id in names:
            found.add((node.id, *reversed(parts)))
    return found


@pytest.mark.parametrize("page, index, block", EXAMPLES,
                         ids=[f"{page.relative_to(ROOT)}:{index}" for page, index, _ in EXAMPLES])
def test_every_rljax_name_an_example_uses_exists(page, index, block):
    tree = ast.parse(block)
    bound = rljax_names(tree)
    for chain in sorted(chains(tree, set(bound))):
        value = resolve(bound[chain[0]])
        for depth, attribute in enumerate(chain[1:], start=1):
            # import rljax.runtime.devices binds `rljax`; its submodules load on first use
            if not hasattr(value, attribute) and hasattr(value, "__path__"):
                importlib.import_module(f"{value.__name__}.{attribute}")
            assert hasattr(value, attribute), f"{'.'.join(chain[:depth + 1])} does not exist"
            value = getattr(value, attribute)
