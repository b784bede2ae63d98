"""Sweeps: named axes, static-field handling, sharding over 2 CPU devices, padding, isolation,
and a 2-process jax.distributed run on localhost."""

import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

from rljax.runtime import sweep
from rljax.algos import ppo, q_learning
from tests.tiny import tiny_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "tests", "sweep_worker.py")


def test_result_has_named_axes_and_a_summary_per_grid_point():
    config = tiny_config("q_learning")  # the cheapest programs; the layout is every algorithm's
    result = sweep.sweep(q_learning, jax.random.key(0), config, num_seeds=2,
                         grid={"learning_rate": [0.1, 0.5], "final_learning_rate": [0.01, 0.05]},
                         num_eval_episodes=3)
    assert result["axes"] == ("grid_point", "seed")
    assert result["grid"]["learning_rate"] == [0.1, 0.1, 0.5, 0.5]
    assert result["grid"]["final_learning_rate"] == [0.01, 0.05, 0.01, 0.05]
    assert result["metrics"]["episode_return"].shape == (4, 2, config.num_iterations)
    assert result["eval_returns"].shape == (4, 2, 3)
    assert len(result["summary"]) == 4 and {"iqm", "iqm_ci95", "diverged"} <= set(result["summary"][0])
    # the same seed keys at every grid point, different runs for different seeds
    assert not np.array_equal(result["metrics"]["episode_length"][0, 0], result["metrics"]["episode_length"][0, 1])
    assert "| learning_rate | final_learning_rate |" in sweep.format_summary(result)


def test_static_field_cannot_be_vmapped_in_one_program():
    with pytest.raises(ValueError, match="num_envs.*cannot be vmapped in a single program"):
        sweep.stack_single_program(tiny_config("ppo"), {"num_envs": [2, 4]})


def test_static_grid_runs_one_program_per_value():
    # tabular Q-learning: the machinery is the same for every algorithm, its programs the cheapest
    config = tiny_config("q_learning", total_timesteps=4 * 10 * 2)
    result = sweep.sweep(q_learning, jax.random.key(0), config, num_seeds=1,
                         grid={"num_envs": [2, 4]}, num_eval_episodes=2)
    assert result["grid"]["num_envs"] == [2, 4]
    assert len(result["timing"]) == 2
    steps = result["metrics"]["env_steps"]
    assert steps.shape == (2, 1, 4)  # 2-env program runs 4 iterations, the 4-env one 2
    assert np.isnan(steps[1, 0, 2:]).all() and steps[1, 0, 1] == 4 * 10 * 2


@pytest.mark.timeout(120)
def test_static_grid_pads_per_env_metrics_to_the_widest_point():
    """REINFORCE's episode_returns is [iterations, num_envs]: a num_envs grid [2, 3] gives
    [2, seeds, iterations, 3] with the 2-env point's third column NaN."""
    from rljax.algos import reinforce

    config = tiny_config("reinforce")
    result = sweep.sweep(reinforce, jax.random.key(0), config, num_seeds=1,
                         grid={"num_envs": [2, 3]}, num_eval_episodes=1)
    returns = result["metrics"]["episode_returns"]
    assert returns.shape[0] == 2 and returns.shape[-1] == 3
    assert np.isnan(returns[0, :, :, 2]).all() and np.isfinite(returns[0, :, :config.num_iterations // 2, :2]).all()
    assert np.isfinite(returns[1, 0, : returns.shape[2] // 2]).all()
    # the shorter point's NaN-padded iterations are not counted as diverged
    assert [row["diverged"] for row in result["summary"]] == [0, 0]


def test_unknown_grid_field_and_bad_values_are_rejected():
    with pytest.raises(ValueError, match="'learning_rat' is not a Config field"):
        sweep.sweep(ppo, jax.random.key(0), tiny_config("ppo"), grid={"learning_rat": [1.0]})
    with pytest.raises(ValueError, match="non-empty list"):
        sweep.sweep(ppo, jax.random.key(0), tiny_config("ppo"), grid={"learning_rate": []})
    with pytest.raises(ValueError, match="clip_eps"):
        sweep.sweep(ppo, jax.random.key(0), tiny_config("ppo"), grid={"clip_eps": [-1.0]})


def test_a_sweep_that_does_not_fit_fails_before_compiling(monkeypatch):
    monkeypatch.setattr(sweep, "available_bytes", lambda devices: 10 * 2**20)
    with pytest.raises(MemoryError, match="at most \\d+ members would fit"):
        sweep.sweep(ppo, jax.random.key(0), tiny_config("ppo"), num_seeds=4096)


@pytest.mark.timeout(300)
@pytest.mark.bitwise_across_programs
def test_sharded_over_two_devices_equals_one_device_and_isolates_divergence():
    done = subprocess.run([sys.executable, WORKER, "devices"], capture_output=True, text=True,
                          timeout=280, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    one, two = result["one"], result["two"]
    assert one["devices"] == [1] and two["devices"] == [2]
    assert one["padded"] == [3] and two["padded"] == [4]  # 3 members padded to 4 on 2 devices
    for name in ("episode_return", "q_loss", "diverged", "eval_returns"):
        assert one[name] == two[name], name  # sharded == unsharded, bit for bit
    diverged = np.asarray(two["diverged"])[:, 0, -1]
    assert diverged.tolist() == [0, 1, 0]
    # the healthy members are unaffected by the diverged one between them
    assert two["q_loss"][0] == two["q_loss"][2]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(300)
def test_two_process_distributed_sweep_on_localhost():
    port = str(_free_port())
    procs = [
        subprocess.Popen([sys.executable, WORKER, "distributed", str(i), port], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    outputs = []
    try:
        for proc in procs:
            out, err = proc.communicate(timeout=280)
            assert proc.returncode == 0, err[-3000:]
            outputs.append(json.loads(out.split("RESULT ", 1)[1].splitlines()[0]))
    finally:
        for proc in procs:
            proc.kill()
    assert outputs[0] == outputs[1]  # every process holds the gathered result
    assert outputs[0]["devices"] == [2] and outputs[0]["padded"] == [4]
    assert np.asarray(outputs[0]["diverged"])[:, 0, -1].tolist() == [0, 1, 0]


def test_two_sweeps_of_the_same_kind_trace_and_compile_once():
    import types

    import chex

    traced = {"train": 0}

    def train(rng, config):
        traced["train"] += 1
        return q_learning.train(rng, config)

    # a stand-in algorithm module: tabular Q-learning's functions (the cheapest programs; the
    # sweep's caching is the same for every algorithm), its train counted per trace
    counted = types.SimpleNamespace(__name__="tests.counted_q_learning", train=train,
                                    evaluate=q_learning.evaluate)
    config = tiny_config("q_learning")
    first = sweep.sweep(counted, jax.random.key(0), config, num_seeds=2, num_eval_episodes=2)
    after_first = traced["train"]
    second = sweep.sweep(counted, jax.random.key(0), config, num_seeds=2, num_eval_episodes=2,
                         grid={"learning_rate": [config.learning_rate]})
    # the first call traces train twice (memory estimate, program); the second not at all
    assert after_first == 2 and traced["train"] == 2
    chex.assert_trees_all_equal(first["metrics"], second["metrics"])
    # another member count or episode count is another program
    sweep.sweep(counted, jax.random.key(0), config, num_seeds=3, num_eval_episodes=2)
    assert traced["train"] == 3


def test_a_sweep_compiles_with_rljax_compiler_options(monkeypatch):
    """sweep's program goes to XLA with `cache.compiler_options()`: one XLA does not know
    reaches XLA and is refused."""
    from rljax.runtime import cache

    monkeypatch.setattr(cache, "compiler_options", lambda: {"xla_rljax_test_no_such_option": True})
    with pytest.raises(Exception, match="xla_rljax_test_no_such_option"):
        sweep.sweep(q_learning, jax.random.key(0), tiny_config("q_learning"), num_seeds=2,
                    num_eval_episodes=2)
