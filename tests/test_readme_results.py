"""README's figures against the results files they are quoted from (benchmarks/readme_figures.py,
which also rewrites them: `python benchmarks/readme_figures.py --write`), and the provenance block
(rljax.tools.machine.provenance) that every results file carries.

To re-point a figure after regenerating results, edit its entry in benchmarks/readme_figures.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import rljax
from rljax.tools import machine

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))

import readme_figures  # noqa: E402
from readme_figures import Cell, Figure, Phrase  # noqa: E402

FIGURES = readme_figures.figures(RESULTS)


# ---------------------------------------------------------------------------------------------
# README against the results files
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("figure", FIGURES, ids=[f.label() for f in FIGURES])
def test_readme_figure_equals_its_results_file(figure):
    text = README.read_text()
    try:
        expected = figure.text(RESULTS)
    except readme_figures.MissingResult as error:
        pytest.skip(str(error))
    if isinstance(figure.where, Phrase):  # compared with line breaks as spaces
        assert readme_figures.shows(text, figure, RESULTS), f"README does not say {expected!r}"
    else:
        assert readme_figures.read_cell(text, figure.where) == expected


def test_readme_never_calls_a_machine_quiet():
    # results record load averages; README describes the load from them instead
    assert "quiet" not in README.read_text().lower()


def test_a_changed_result_no_longer_matches_the_readme(tmp_path):
    # the comparison above must be able to fail: shift one recorded figure and look again
    shifted = tmp_path / "results"
    shifted.mkdir()
    data = json.loads((RESULTS / "ppo_CartPole-v1.json").read_text())
    data["timing"]["rljax_8_seeds"]["compile_s"] += 1.0
    (shifted / "ppo_CartPole-v1.json").write_text(json.dumps(data))
    figure = Figure(Cell(readme_figures.PPO, ("CartPole-v1",), "compile (1 / 8 seeds)"),
                    ("ppo_CartPole-v1.json:timing.rljax_1_seed.compile_s",
                     "ppo_CartPole-v1.json:timing.rljax_8_seeds.compile_s"), "{:.1f} s / {:.1f} s")
    assert readme_figures.read_cell(README.read_text(), figure.where) != figure.text(shifted)


# ---------------------------------------------------------------------------------------------
# The writer
# ---------------------------------------------------------------------------------------------


@pytest.fixture
def readme_copy(tmp_path):
    """README.md and results/ copied into tmp_path: (readme path, results folder)."""
    readme = tmp_path / "README.md"
    shutil.copy(README, readme)
    results = shutil.copytree(RESULTS, tmp_path / "results",
                              ignore=shutil.ignore_patterns("*.png"))
    return readme, Path(results)


def run_figures(*args: str) -> subprocess.CompletedProcess:
    """`python benchmarks/readme_figures.py ARGS`, run in this process (its main(), as the script's
    last line calls it): exit status and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = readme_figures.main(list(args))
    return subprocess.CompletedProcess(["readme_figures.py", *args], status, out.getvalue(), err.getvalue())


def perturb(results: Path, name: str, change) -> None:
    data = json.loads((results / name).read_text())
    change(data)
    (results / name).write_text(json.dumps(data))


def test_write_puts_a_changed_result_into_its_cell_and_phrase_and_check_then_passes(readme_copy):
    readme, results = readme_copy
    paths = ("--readme", str(readme), "--results", str(results))
    original = readme.read_text()
    assert run_figures("--write", *paths).returncode == 0
    assert readme.read_text() == original  # README matches its results: nothing to rewrite

    def change(data):
        data["timing"]["rljax_8_seeds"]["compile_s"] = 123.44  # a cell
    perturb(results, "ppo_CartPole-v1.json", change)

    def change_memory(data):
        data["programs"]["ppo"]["temp_bytes"] = int(12.34 * 2**20)  # inside a sentence
    perturb(results, "memory.json", change_memory)
    before = readme.read_text()
    failed = run_figures("--check", *paths)
    assert failed.returncode == 1 and "compile (1 / 8 seeds)" in failed.stdout
    assert "MiB of XLA scratch" in failed.stdout

    written = run_figures("--write", *paths)
    assert written.returncode == 0, written.stderr
    text = readme.read_text()
    # the PPO table's CartPole row: its eighth column is "compile (1 / 8 seeds)"
    row = next(line for line in text.splitlines()
               if line.startswith("| CartPole-v1 |") and " s / " in line)
    assert row.split("|")[8].strip().endswith("s / 123.4 s")
    assert "PPO 12.3 MiB of XLA scratch" in text
    # nothing else moved: exactly the two figures' lines differ
    changed = [(a, b) for a, b in zip(before.splitlines(), text.splitlines()) if a != b]
    assert len(changed) == 2 and len(before.splitlines()) == len(text.splitlines())
    assert run_figures("--check", *paths).returncode == 0

    again = run_figures("--write", *paths)  # idempotent
    assert again.returncode == 0 and readme.read_text() == text


def test_write_keeps_a_phrase_s_line_breaks_and_moves_only_its_numbers(readme_copy):
    readme, results = readme_copy
    def change(data):  # the 1-minute load average before the Acrobot run
        if "provenance" in data:
            data["provenance"]["load_average_before"][0] = 9.87
        else:  # a file written before provenance
            data["machine"]["load_average_1_5_15min"][0] = 9.87
    perturb(results, "ppo_Acrobot-v1.json", change)
    text, _ = readme_figures.rewrite(readme.read_text(), readme_figures.figures(results), results)
    before = readme.read_text()
    assert text.count("\n") == before.count("\n")
    assert "CartPole, 9.9 and " in " ".join(text.split())


def test_write_refuses_and_writes_nothing_when_a_figure_s_place_is_gone(readme_copy):
    readme, results = readme_copy
    paths = ("--readme", str(readme), "--results", str(results))
    perturb(results, "q_learning.json",
            lambda data: data["results"]["4x4"].update(optimal_policy_success_exact=0.5))
    for old, new in (("| 8x8 | ", "| 8x8 (deleted) | "),  # a row no longer found
                     ("The 1M slots held a mean of", "The slots held")):  # a phrase's words
        damaged = README.read_text().replace(old, new, 1)
        readme.write_text(damaged)
        refused = run_figures("--write", *paths)
        assert refused.returncode == 1
        assert "not written; these figures cannot be placed" in refused.stderr
        assert ("8x8" if "8x8" in old else "slots held a mean") in refused.stderr
        assert readme.read_text() == damaged  # the 4x4 change was not written either


def test_write_refuses_when_the_results_no_longer_bear_out_a_sentence(readme_copy):
    # README: "On 8x8 the learned policies reach the goal slightly more often than Q*'s own"
    readme, results = readme_copy
    perturb(results, "q_learning.json",
            lambda data: data["results"]["8x8"].update(optimal_policy_success_exact=0.99))
    with pytest.raises(readme_figures.LocationError, match="rewrite the sentence"):
        readme_figures.rewrite(readme.read_text(), readme_figures.figures(results), results)


def test_a_phrase_found_twice_is_refused():
    text = "load 1.0 at the start; and again load 2.0 at the start."
    figure = Figure(Phrase("load {:.1f} at the start"), ("x.json:a",))
    with pytest.raises(readme_figures.LocationError, match="2 places"):
        readme_figures.locate_phrase(text, figure.where)


def test_a_template_whose_field_ends_it_is_rejected():
    with pytest.raises(ValueError, match="ends with a field"):
        readme_figures.locate_phrase("load 1.0", Phrase("load {:.1f}"))


# ---------------------------------------------------------------------------------------------
# The provenance block
# ---------------------------------------------------------------------------------------------


def git(folder: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=folder, check=True, capture_output=True,
                          text=True).stdout.strip()


@pytest.fixture
def peer_checkout(tmp_path):
    """A git checkout of a stand-in peer whose origin is a local folder (as a mirror clone is)."""
    origin = tmp_path / "mirror-origin"
    origin.mkdir()
    git(origin, "init", "-q", "-b", "main")
    (origin / "ppo.py").write_text("# a peer\n")
    git(origin, "add", "ppo.py")
    git(origin, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "peer")
    checkout = tmp_path / "peers" / "purejaxrl"
    subprocess.run(["git", "clone", "-q", str(origin), str(checkout)], check=True)
    return checkout


def test_provenance_block_has_every_field_and_no_peer_path(peer_checkout):
    argv = ["benchmarks/ppo.py", "--env", "CartPole-v1", "--purejaxrl", str(peer_checkout)]
    block = machine.finish(machine.provenance(
        peers={"purejaxrl": (str(peer_checkout), "github.com/luchris429/purejaxrl")}, argv=argv))

    assert set(block) == set(machine.PROVENANCE_FIELDS)
    assert block["command"] == ("python benchmarks/ppo.py --env CartPole-v1 --purejaxrl "
                                "'<purejaxrl checkout>'")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", block["date"])
    assert block["python"] == ".".join(map(str, sys.version_info[:3]))
    versions = block["versions"]
    assert set(versions) == {"rljax", "jax", "jaxlib", "flax", "optax", "chex", "gymnax",
                             "gymnasium", "numpy"}
    import importlib.metadata

    import jax
    import numpy

    assert versions["rljax"] == rljax.__version__
    assert versions["jax"] == jax.__version__ and versions["numpy"] == numpy.__version__
    assert versions["gymnasium"] == importlib.metadata.version("gymnasium")
    assert block["cpu"] and block["cores"] >= 1
    for key in ("load_average_before", "load_average_after"):
        assert len(block[key]) == 3 and all(v >= 0 for v in block[key])

    source = block["rljax"]
    if (ROOT / ".git").exists():
        assert source["commit"] == git(ROOT, "rev-parse", "HEAD")
        assert source["dirty"] == bool(git(ROOT, "status", "--porcelain"))
        assert source["reason"] is None
    else:
        assert source["commit"] is None and source["reason"]

    assert block["peers"] == {"purejaxrl": {
        "repository": "github.com/luchris429/purejaxrl",
        "commit": git(peer_checkout, "rev-parse", "HEAD"), "dirty": False, "reason": None}}
    text = json.dumps(block)
    assert str(peer_checkout) not in text and str(peer_checkout.parent.parent) not in text


@pytest.mark.parametrize("argv, command", [
    ([str(ROOT / "benchmarks" / "dqn.py"), "--env", "Acrobot-v1"],
     "python benchmarks/dqn.py --env Acrobot-v1"),
    (["/opt/venv/bin/rljax", "reproduce", "--quick"], "rljax reproduce --quick"),
    (["/opt/venv/lib/site-packages/somepkg/__main__.py", "--x"], "python -m somepkg --x"),
    (["/somewhere/else/run.py", "--purejaxrl=/p/purejaxrl", "a b"],
     "python run.py '--purejaxrl=<purejaxrl checkout>' 'a b'"),
])
def test_command_line_is_recorded_as_run_without_local_paths(argv, command):
    block = machine.provenance(peers={"purejaxrl": ("/p/purejaxrl", "github.com/o/p")}, argv=argv)
    assert block["command"] == command


def test_peer_source_reads_a_bare_mirror_a_fork_and_a_dirty_tree(peer_checkout, tmp_path):
    commit = git(peer_checkout, "rev-parse", "HEAD")
    bare = tmp_path / "bare"
    subprocess.run(["git", "clone", "-q", "--bare", str(peer_checkout), str(bare)], check=True)
    assert machine.peer_source(bare, "github.com/o/p") == {
        "repository": "github.com/o/p", "commit": commit, "dirty": None, "reason": None}

    git(peer_checkout, "remote", "set-url", "origin", "git@github.com:someone/purejaxrl.git")
    (peer_checkout / "ppo.py").write_text("# changed\n")
    source = machine.peer_source(peer_checkout / ".", "github.com/luchris429/purejaxrl")
    assert source["repository"] == "github.com/someone/purejaxrl"
    assert source["dirty"] is True

    plain = tmp_path / "plain"
    plain.mkdir()
    source = machine.peer_source(plain, "github.com/o/p")
    assert source["commit"] is None and "not a git checkout" in source["reason"]
    broken = tmp_path / "broken"  # git's error names the folder: the record must not
    broken.mkdir()
    (broken / ".git").write_text("not a gitfile\n")
    source = machine.peer_source(broken, "github.com/o/p")
    assert source["commit"] is None and source["reason"]
    assert str(tmp_path) not in json.dumps(source)


def test_rljax_source_names_no_commit_outside_its_own_checkout(monkeypatch, tmp_path,
                                                               peer_checkout):
    # not a git folder at all, and a folder deep inside some other repository (an installed copy)
    for folder in (tmp_path / "site-packages" / "rljax", peer_checkout / "lib" / "rljax"):
        folder.mkdir(parents=True)
        monkeypatch.setattr(machine, "_PACKAGE_DIR", folder)
        source = machine.rljax_source()
        assert source["version"] == rljax.__version__
        assert source["commit"] is None and source["dirty"] is None and source["reason"]


def test_every_benchmark_that_writes_results_records_provenance():
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        source = script.read_text()
        if script.name.startswith("_") or "results" not in source:
            continue
        if re.search(r"json\.dump|write_json|write_text\(json", source):
            assert "provenance" in source, f"{script.name} writes results without provenance"


# Results written before the provenance block existed. Drop a name once its file is regenerated
# (each benchmark now writes provenance); the set is empty when results/ is all regenerated.
PREDATES_PROVENANCE: set[str] = set()


@pytest.mark.parametrize("name", sorted(p.name for p in RESULTS.glob("*.json")))
def test_results_file_carries_provenance(name):
    data = json.loads((RESULTS / name).read_text())
    if name in PREDATES_PROVENANCE:  # looked up now, so a regenerated file cannot hide in it
        assert "provenance" not in data, f"{name} carries provenance: drop it from the set"
        pytest.xfail("written before the provenance block; regenerate, then drop it from the set")
    block = data["provenance"]
    assert set(block) == set(machine.PROVENANCE_FIELDS)
    assert block["rljax"]["commit"] or block["rljax"]["reason"]
    assert block["load_average_after"] is not None
    for peer in block["peers"].values():
        assert re.fullmatch(r"[a-z0-9.-]+\.[a-z]+/[\w.-]+/[\w.-]+", peer["repository"])
        assert peer["commit"] or peer["reason"]
    peers = set(block["peers"]) | {"purejaxrl", "stable-baselines3", "cleanrl"}

    def strings(value):
        if isinstance(value, dict):
            for item in value.values():
                yield from strings(item)
        elif isinstance(value, list):
            for item in value:
                yield from strings(item)
        elif isinstance(value, str):
            yield value

    local = [s for s in strings(data) if re.search(r"(^|[\s'=])/\S*(" + "|".join(peers) + ")", s)]
    assert not local, f"local peer paths recorded: {local}"


def test_the_environments_example_runs_as_written():
    """README's "Environments" code block, executed as it stands (its names are public API)."""
    section = README.read_text().split("## Environments", 1)[1]
    block = section.split("```python\n", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(block, "README.md (Environments)", "exec"), namespace)
    assert namespace["obs"].shape == (1000, 4) and namespace["rewards"].shape == (1000,)
    assert namespace["info"]["final_observation"].shape == (1000, 4)
