"""Checkpoints: round trip, refusal to overwrite, damage and mismatch errors, bit-exact resume."""

import chex
import jax
import numpy as np
import pytest

from rljax import checkpoint
from rljax.algos import ppo
from tests.tiny import raw, tiny_config

NUM_SEEDS = 2


@pytest.fixture(scope="module")
def trained():
    config = tiny_config("ppo")
    keys = jax.random.split(jax.random.key(0), NUM_SEEDS)
    state, metrics = jax.jit(jax.vmap(ppo.train, in_axes=(0, None)))(keys, config)
    return config, state, jax.device_get(metrics)


def test_save_load_round_trip_is_exact(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    loaded = checkpoint.load(path)
    assert loaded.algo == "ppo" and loaded.config == config and loaded.num_seeds == NUM_SEEDS
    chex.assert_trees_all_equal(raw(loaded.state), raw(state))
    for name, values in metrics.items():
        np.testing.assert_array_equal(loaded.metrics[name], values)


def test_loaded_agent_evaluates_to_identical_returns(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    loaded = checkpoint.load(path)
    evaluate = jax.jit(jax.vmap(lambda k, s: ppo.evaluate(k, config, s, num_episodes=5)))
    keys = jax.random.split(jax.random.key(9), NUM_SEEDS)
    np.testing.assert_array_equal(evaluate(keys, state), evaluate(keys, loaded.state))


def test_save_refuses_to_overwrite(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="overwrite"):
        checkpoint.save(path, "ppo", config, state, {}, num_seeds=NUM_SEEDS)
    assert path.read_bytes() == before
    checkpoint.save(path, "ppo", config, state, {}, num_seeds=NUM_SEEDS, overwrite=True)


def test_corrupted_checkpoint_is_reported(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(checkpoint.CheckpointError, match="corrupted|not a readable"):
        checkpoint.load(path)


def test_truncated_checkpoint_is_reported(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(checkpoint.CheckpointError, match="truncated or corrupted"):
        checkpoint.load(path)


def test_missing_checkpoint_is_reported(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nothing.msgpack")


def test_state_that_does_not_fit_the_config_is_reported(tmp_path, trained):
    config, state, metrics = trained
    other = tiny_config("ppo", num_envs=4, total_timesteps=4 * 16 * 3)
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", other, state, metrics, num_seeds=NUM_SEEDS)
    with pytest.raises(checkpoint.CheckpointError, match="but the config gives"):
        checkpoint.load(path)


def test_expected_config_mismatch_names_the_fields(tmp_path, trained):
    config, state, metrics = trained
    path = checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)
    with pytest.raises(checkpoint.CheckpointError, match="learning_rate"):
        checkpoint.load(path, expected_config=tiny_config("ppo", learning_rate=1e-3))


def test_resumed_run_continues_bit_identically(tmp_path):
    config = tiny_config("ppo", total_timesteps=2 * 16 * 4)
    keys = jax.random.split(jax.random.key(1), NUM_SEEDS)
    init = jax.jit(jax.vmap(ppo.init, in_axes=(0, None)))
    run = lambda n: jax.jit(jax.vmap(lambda s: ppo.run(s, config, n)))  # noqa: E731
    whole_state, whole_metrics = run(4)(init(keys, config))

    half_state, first = run(2)(init(keys, config))
    path = checkpoint.save(tmp_path / "half.msgpack", "ppo", config, half_state, first, num_seeds=NUM_SEEDS)
    resumed = checkpoint.load(path, expected_config=config)
    final_state, second = run(2)(resumed.state)

    for name in whole_metrics:
        np.testing.assert_array_equal(
            np.concatenate([first[name], second[name]], axis=1), whole_metrics[name], err_msg=name
        )
    chex.assert_trees_all_equal(raw(final_state), raw(whole_state))
