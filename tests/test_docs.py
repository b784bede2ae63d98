"""The docs site builds with `mkdocs build --strict` (no broken link or anchor, no page missing
from the nav, no docstring mkdocstrings cannot read), and README.md stays a page for users: at
most 300 lines, with exactly the two commands of its Quick start (CI runs the second)."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
QUICK_START = (
    "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/rljax reproduce --quick "
    "--out reproduce-quick --overwrite",
    'python3 -m venv .venv && .venv/bin/pip install -e ".[test]" && .venv/bin/python -m pytest -n auto',
)


def quick_start_commands(text: str) -> list[str]:
    """The non-blank, non-comment lines of the first fenced block under the Quick start heading
    (as .ci/run reads it)."""
    section = re.split(r"^#+ .*[Qq]uick start.*$", text, maxsplit=1, flags=re.M)[1]
    block = re.search(r"^```[^\n]*\n(.*?)^```", section, flags=re.S | re.M).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_readme_is_at_most_300_lines():
    assert len(README.read_text().splitlines()) <= 300


def test_quick_start_holds_exactly_the_two_commands():
    assert quick_start_commands(README.read_text()) == list(QUICK_START)


def test_ci_runs_the_quick_starts_second_command():
    # .ci/run's own extraction, run on this README (without running the command it finds)
    script = (ROOT / ".ci" / "run").read_text()
    awk = re.search(r"command=\$\((awk .*?)\n", script, flags=re.S).group(1)
    found = subprocess.run(["bash", "-c", f"{awk} | grep -v '^\\s*#' | grep -v '^\\s*$' | sed -n 2p"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    assert found == QUICK_START[1]


def test_the_site_builds_strictly(tmp_path):
    if importlib.util.find_spec("mkdocs") is None:
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]'); the site was not built")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    built = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, env=env, timeout=240)
    assert built.returncode == 0, built.stdout[-4000:] + built.stderr[-4000:]
    site = tmp_path / "site"
    assert (site / "index.html").is_file() and (site / "architecture" / "index.html").is_file()
    api = (site / "api" / "algos" / "index.html").read_text()
    assert "rljax.algos.ppo.train" in api  # the API reference came from the docstrings
    # the figures under results/ travel with the site (docs/hooks.py)
    assert (site / "results" / "presets_CartPole-v1.png").is_file()
