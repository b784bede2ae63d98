"""The provenance block every results file carries (`rljax.tools.machine.provenance` and
`finish`): its fields, the command line recorded without local paths, the peers by repository and
commit, and that every benchmark that writes results/ records one."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import rljax
from rljax.tools import machine

try:  # the peers' part (a peer by repository and commit, its checkout kept out of the command)
    from benchmarks import _provenance as peer_provenance
except ImportError:  # before benchmarks/_provenance.py existed, rljax.tools.machine held it
    peer_provenance = machine

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"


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
    block = peer_provenance.finish(peer_provenance.provenance(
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
    block = peer_provenance.provenance(peers={"purejaxrl": ("/p/purejaxrl", "github.com/o/p")}, argv=argv)
    assert block["command"] == command


def test_peer_source_reads_a_bare_mirror_a_fork_and_a_dirty_tree(peer_checkout, tmp_path):
    commit = git(peer_checkout, "rev-parse", "HEAD")
    bare = tmp_path / "bare"
    subprocess.run(["git", "clone", "-q", "--bare", str(peer_checkout), str(bare)], check=True)
    assert peer_provenance.peer_source(bare, "github.com/o/p") == {
        "repository": "github.com/o/p", "commit": commit, "dirty": None, "reason": None}

    git(peer_checkout, "remote", "set-url", "origin", "git@github.com:someone/purejaxrl.git")
    (peer_checkout / "ppo.py").write_text("# changed\n")
    source = peer_provenance.peer_source(peer_checkout / ".", "github.com/luchris429/purejaxrl")
    assert source["repository"] == "github.com/someone/purejaxrl"
    assert source["dirty"] is True

    plain = tmp_path / "plain"
    plain.mkdir()
    source = peer_provenance.peer_source(plain, "github.com/o/p")
    assert source["commit"] is None and "not a git checkout" in source["reason"]
    broken = tmp_path / "broken"  # git's error names the folder: the record must not
    broken.mkdir()
    (broken / ".git").write_text("not a gitfile\n")
    source = peer_provenance.peer_source(broken, "github.com/o/p")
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
    for script in sorted((ROOT / "benchmarks").rglob("*.py")):
        source = script.read_text()
        if script.name.startswith("_") or "results" not in source:
            continue
        # json.dumps alone prints (a worker reporting to its caller); these write a file
        if re.search(r"json\.dump\(|write_json|write_text\(json", source):
            assert "provenance" in source, f"{script.name} writes results without provenance"


def results_files() -> list[str]:
    """Every results file a benchmark wrote, probes' included; not the sweeps' folders, which
    `rljax sweep` wrote with its own machine block."""
    return sorted(str(p.relative_to(RESULTS)) for p in RESULTS.rglob("*.json")
                  if "sweeps" not in p.relative_to(RESULTS).parts)


@pytest.mark.parametrize("name", results_files())
def test_results_file_carries_provenance(name):
    data = json.loads((RESULTS / name).read_text())
    # every results file carries one now (the files from before the block were all regenerated)
    assert "provenance" in data, f"{name} has no provenance block"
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
