"""Everything under `jax_enable_x64` (README: "everything runs in float64"), in a subprocess.

x64 is process-global, so one fresh process runs a short training of every algorithm, a tiny
sweep, the CLI's train and eval, and loads a checkpoint this (float32) process wrote.
"""

import json
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from rljax.runtime import checkpoint
from rljax.algos import ppo
from rljax.core.config import to_dict
from tests.tiny import tiny_config

WORKER = Path(__file__).with_name("x64_worker.py")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    assert not jax.config.jax_enable_x64, "the float32 side of this test needs x64 off here"
    folder = tmp_path_factory.mktemp("x64")
    float32_run = folder / "float32-run"
    float32_run.mkdir()
    config = tiny_config("ppo")
    # a float32 run folder without training: a fresh state is enough to check the dtypes
    state = jax.vmap(ppo.init, in_axes=(0, None))(jax.random.split(jax.random.key(0), 1), config)
    checkpoint.save(float32_run / "checkpoint.msgpack", "ppo", config, state, {}, num_seeds=1,
                    extra={"iterations": config.num_iterations})
    (float32_run / "config.json").write_text(json.dumps(
        {"algo": "ppo", "config": to_dict(config), "seeds": 1, "seed": 0, "eval_episodes": 2, "chunks": 1}))
    done = subprocess.run([sys.executable, str(WORKER), str(float32_run), str(folder)],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


pytestmark = [pytest.mark.timeout(960), pytest.mark.xdist_group("x64")]  # one worker runs its module fixtures


@pytest.mark.parametrize("algo_name", ["ppo", "reinforce", "dqn", "q_learning", "pqn", "sac", "td3"])
def test_every_algorithm_trains_in_float64(report, algo_name):
    assert report["x64"] is True
    result = report["algorithms"][algo_name]
    assert result["episode_return"] == "float64"
    assert set(result["metric_dtypes"].values()) == {"float64"}, result["metric_dtypes"]
    assert result["param_dtypes"] == ["float64"]


def test_sweep_runs_in_float64(report):
    assert report["sweep"]["shape"][:2] == [2, 2]
    assert set(report["sweep"]["metric_dtypes"].values()) == {"float64"}
    assert report["sweep"]["eval_returns"] == "float64"


def test_cli_trains_and_evaluates_in_float64(report):
    cli = report["cli"]
    assert cli["train_status"] == 0 and cli["eval_status"] == 0
    assert "float32" not in cli["state_dtypes"] and "float64" in cli["state_dtypes"]
    assert set(cli["metric_dtypes"].values()) == {"float64"}


def test_float32_checkpoint_is_refused_under_x64_with_a_clear_message(report):
    message = report["float32_load"]
    assert "written with jax_enable_x64 off" in message and "float32" in message
    assert "expects float64" in message
    assert report["float32_eval_status"] == 2
    lines = report["float32_eval_stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rljax: error: ") and "jax_enable_x64 off" in lines[0]
