"""Every table of README.md and docs/ is what `python -m benchmarks.docs_tables --write` makes
of results/ (benchmarks/docs_tables.py), and a changed result shows in its table."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from benchmarks import docs_tables

ROOT = Path(__file__).resolve().parent.parent
RESULTS = docs_tables.Results(ROOT / "results")
BLOCKS = [(page, match["name"], match["body"]) for page in docs_tables.pages(ROOT)
          for match in docs_tables.blocks(page.read_text())]


@pytest.mark.parametrize("page, name, body", BLOCKS,
                         ids=[f"{page.relative_to(ROOT)}:{name}" for page, name, _ in BLOCKS])
def test_block_equals_its_table_generated_from_results(page, name, body):
    assert body == docs_tables.render(name, RESULTS), (
        f"{page.relative_to(ROOT)}'s table {name} differs from results/: "
        "run `python -m benchmarks.docs_tables --write`")


def test_every_table_is_placed_and_every_block_names_a_table():
    placed = {name for _, name, _ in BLOCKS}
    assert placed == set(docs_tables.TABLES)


def test_no_page_calls_a_machine_quiet():
    # the results record the load average; the docs give it instead of calling a machine quiet
    for page in docs_tables.pages(ROOT):
        assert "quiet" not in page.read_text().lower(), page


@pytest.fixture
def shifted(tmp_path):
    """A copy of the repository's pages and results/ (no figures) under tmp_path."""
    shutil.copytree(ROOT / "results", tmp_path / "results", ignore=shutil.ignore_patterns("*.png"))
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns("*.png", "*.gif"))
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    return tmp_path


def change(root: Path, name: str, edit) -> None:
    path = docs_tables.Results(root / "results").path(name)
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_a_changed_result_fails_the_check_then_write_puts_it_in_its_table(shifted):
    assert docs_tables.problems(shifted) == []

    def faster(data):
        data["programs"]["rljax_8_seeds"]["env_steps_per_s"] = 987_654.0
    change(shifted, "ppo_speed_CartPole-v1.json", faster)

    found = docs_tables.problems(shifted)
    # the speed table and the README's glance table read that value, nothing else does
    assert found == ["README.md: table readme_at_a_glance differs from results/",
                     "docs/performance.md: table speed differs from results/"]
    assert docs_tables.main(["--check", "--root", str(shifted)]) == 1

    before = (shifted / "docs" / "performance.md").read_text()
    assert docs_tables.main(["--write", "--root", str(shifted)]) == 0
    after = (shifted / "docs" / "performance.md").read_text()
    row = next(line for line in after.splitlines() if line.startswith("| PPO | CartPole-v1 |"))
    assert "| 988k |" in row
    changed = [(a, b) for a, b in zip(before.splitlines(), after.splitlines()) if a != b]
    assert len(changed) == 1 and len(before.splitlines()) == len(after.splitlines())
    assert docs_tables.problems(shifted) == []


def test_a_changed_provenance_changes_the_caption(shifted):
    def later(data):
        data["provenance"]["date"] = "2027-01-02T03:04:05+00:00"
    change(shifted, "env_parity.json", later)
    text = docs_tables.render("env_parity", docs_tables.Results(shifted / "results"))
    assert "2027-01-02" in text.splitlines()[1]


def test_a_block_naming_no_table_and_a_missing_results_file_are_reported(shifted):
    page = shifted / "docs" / "index.md"
    page.write_text(page.read_text() + "\n<!-- table: no_such_table -->\n<!-- /table -->\n")
    (docs_tables.Results(shifted / "results").path("q_learning.json")).unlink()
    found = docs_tables.problems(shifted)
    assert any("no_such_table" in line and "no table named" in line for line in found)
    assert any("table q_learning" in line and "does not exist" in line for line in found)
