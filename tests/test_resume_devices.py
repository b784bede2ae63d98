"""`rljax resume` lays a run's seeds over the devices they were trained on (recorded in the run's
config.json), so a resumed run continues in the same layout: vmapped members give the same bytes
only within one layout (issue 34: a 2-seed PPO run trained on 2 CPU devices was resumed on 1
and its metrics.csv differed from the uninterrupted run's)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import chex
import pytest

from rljax import cli
from rljax.runtime import checkpoint

ROOT = Path(__file__).resolve().parents[1]
FLAG = "--xla_force_host_platform_device_count"


def xla_flags_for(argv: list[str], env_flags: str = "") -> str:
    """XLA_FLAGS after `rljax ARGV`'s device rule, in a fresh process (jax not yet started)."""
    code = ("import os, sys; from rljax import cli; cli._apply_cpu_devices(sys.argv[1:]); "
            "print(os.environ.get('XLA_FLAGS', ''))")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": env_flags}
    done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          env=env, timeout=60, check=True)
    return done.stdout.strip()


def run_folder(tmp_path: Path, **info) -> Path:
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"algo": "ppo", "seeds": 2, **info}))
    return folder


@pytest.mark.parametrize("devices", [1, 2, 3])
def test_resume_asks_for_the_recorded_device_count(tmp_path, devices):
    folder = run_folder(tmp_path, seeds=6, devices=devices)
    assert xla_flags_for(["resume", str(folder), "--no-progress"]) == f"{FLAG}={devices}"


def test_a_folder_from_before_the_record_resumes_under_trains_rule(tmp_path):
    several = run_folder(tmp_path, seeds=2)
    assert xla_flags_for(["resume", str(several)]) == f"{FLAG}={os.cpu_count()}"
    one = tmp_path / "one"
    one.mkdir()
    (one / "config.json").write_text(json.dumps({"algo": "ppo", "seeds": 1}))
    assert xla_flags_for(["resume", str(one)]) == ""


def test_the_users_own_device_count_and_cpu_devices_win(tmp_path):
    folder = run_folder(tmp_path, devices=2)
    assert xla_flags_for(["resume", str(folder)], env_flags=f"{FLAG}=4") == f"{FLAG}=4"
    assert xla_flags_for(["--cpu-devices", "1", "resume", str(folder)]) == f"{FLAG}=1"


def test_train_records_the_seeds_layout(tmp_path):
    from tiny import tiny_flags

    out = tmp_path / "trained"
    assert cli.main(["train", "q_learning", "--seeds", "2", "--eval-episodes", "2", "--no-progress",
                     "--out", str(out), *tiny_flags("q_learning")]) == 0
    info = json.loads((out / "config.json").read_text())
    from rljax.runtime import engine

    assert info["devices"] == len(engine.seed_devices(2))


def _rljax(module: str, argv: list[str], cache: Path) -> subprocess.CompletedProcess:
    """`python -m MODULE ARGV` in a fresh process under the default device rule: no device
    count in XLA_FLAGS, so the CLI picks the layout itself."""
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith(FLAG))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": flags, "RLJAX_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=300)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("seeds", [2, 8])
def test_a_run_cut_after_its_first_checkpoint_resumes_to_the_uninterrupted_bytes(tmp_path, seeds):
    """Train, cut by SIGINT after the first checkpoint, `rljax resume`, each in a fresh process
    under the default device rule: the cut run exits 130 saying how to resume, its folder says
    it is incomplete, and the resumed run's metrics.csv and final state are the bytes of the run
    that was never cut; with 2 seeds (one a device on a 2-core host) and 8 (several a device).
    (`--cpu-devices K` at train time is recorded and restored the same way: the tests above.)"""
    from tiny import raw, tiny_flags

    train = ["train", "ppo", "--seeds", str(seeds), "--eval-episodes", "2", "--no-progress",
             *tiny_flags("ppo")]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    # the uninterrupted run first, in the same process and layout as the cut one
    stopped = _rljax("tests.interrupt_worker", ["--whole", str(whole), *train, "--out", str(cut)],
                     tmp_path / "cache")
    assert stopped.returncode == 128 + 2, stopped.stderr[-2000:]
    assert "interrupted (SIGINT) after 1 of 3 iterations" in stopped.stderr, stopped.stderr[-2000:]
    assert f"rljax resume {cut}" in stopped.stderr, stopped.stderr[-2000:]
    assert not (cut / "metrics.csv").exists() and not (cut / "summary.json").exists()
    status = json.loads((cut / "status.json").read_text())
    assert status["complete"] is False and status["iterations_done"] == 1
    assert status["iterations_total"] == 3
    assert int(checkpoint.load(cut / "checkpoint.msgpack").extra["iterations"]) == 1
    resumed = _rljax("rljax", ["resume", str(cut), "--no-progress"], tmp_path / "cache")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((cut / "status.json").read_text())["complete"] is True

    # one device per core, then the most of them that divides the seeds
    available = os.cpu_count() or 1
    expected = max(d for d in range(1, available + 1) if seeds % d == 0)
    for folder in (whole, cut):
        assert json.loads((folder / "config.json").read_text())["devices"] == expected
    assert (cut / "metrics.csv").read_bytes() == (whole / "metrics.csv").read_bytes()
    ends = [checkpoint.load(folder / "checkpoint.msgpack") for folder in (whole, cut)]
    chex.assert_trees_all_equal(raw(ends[1].state), raw(ends[0].state))
