"""Checkpoints: round trip, refusal to overwrite, damage and mismatch errors, bit-exact resume."""

import hashlib
import json

import chex
import jax
import numpy as np
import pytest
from flax import serialization

from rljax.runtime import checkpoint
from rljax.algos import dqn, ppo
from tests.tiny import raw, tiny_config

pytestmark = pytest.mark.xdist_group("checkpoint")  # one worker runs its module fixtures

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
    chex.assert_trees_all_equal(dict(loaded.metrics), dict(metrics))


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
    # Two calls of the 2-iteration program without a checkpoint between them are the
    # uninterrupted run: tests/test_ppo.py checks that chunks give bitwise the one-call run.
    run_half = jax.jit(jax.vmap(lambda s: ppo.run(s, config, 2)))
    whole_state, whole_metrics = run_half(init(keys, config))
    whole_state, whole_second = run_half(whole_state)
    whole_metrics = {name: np.concatenate([whole_metrics[name], whole_second[name]], axis=1)
                     for name in whole_metrics}

    half_state, first = run_half(init(keys, config))
    path = checkpoint.save(tmp_path / "half.msgpack", "ppo", config, half_state, first, num_seeds=NUM_SEEDS)
    resumed = checkpoint.load(path, expected_config=config)
    final_state, second = run_half(resumed.state)

    chex.assert_trees_all_equal(
        jax.tree.map(lambda a, b: np.concatenate([a, b], axis=1), first, second), whole_metrics)
    chex.assert_trees_all_equal(raw(final_state), raw(whole_state))


def rewrite(path, change):
    """Apply `change(header, body)` to a checkpoint and write it back with a valid checksum,
    so that only the check under test (not the checksum) can catch the change."""
    wrapper = serialization.msgpack_restore(path.read_bytes())
    body = serialization.msgpack_restore(wrapper["payload"])
    header = json.loads(body["header"])
    change(header, body)
    body["header"] = json.dumps(header, sort_keys=True)
    payload = serialization.msgpack_serialize(body)
    digest = hashlib.sha256(payload).hexdigest()
    path.write_bytes(serialization.msgpack_serialize({"sha256": digest, "payload": payload}))


@pytest.fixture
def saved(tmp_path, trained):
    config, state, metrics = trained
    return checkpoint.save(tmp_path / "run.msgpack", "ppo", config, state, metrics, num_seeds=NUM_SEEDS)


def test_rewrite_alone_keeps_the_checkpoint_loadable(saved, trained):
    rewrite(saved, lambda header, body: None)
    chex.assert_trees_all_equal(raw(checkpoint.load(saved).state), raw(trained[1]))


@pytest.mark.parametrize("field, value", [("format", "orbax"), ("version", 2), ("version", None)])
def test_other_format_or_version_is_refused(saved, field, value):
    rewrite(saved, lambda header, body: header.__setitem__(field, value))
    with pytest.raises(checkpoint.CheckpointError, match="not an rljax checkpoint of version 1"):
        checkpoint.load(saved)


def test_checksum_mismatch_is_reported(saved):
    wrapper = serialization.msgpack_restore(saved.read_bytes())
    payload = bytearray(wrapper["payload"])
    payload[-1] ^= 0x01  # the last byte of the metrics: still valid msgpack, wrong digest
    wrapper["payload"] = bytes(payload)
    saved.write_bytes(serialization.msgpack_serialize(wrapper))
    with pytest.raises(checkpoint.CheckpointError, match="checksum does not match"):
        checkpoint.load(saved)


@pytest.mark.parametrize("contents", [b"", b"not msgpack at all", serialization.msgpack_serialize({"a": 1})])
def test_file_that_is_not_a_checkpoint_is_reported(tmp_path, contents):
    path = tmp_path / "other.msgpack"
    path.write_bytes(contents)
    with pytest.raises(checkpoint.CheckpointError, match="not a readable rljax checkpoint"):
        checkpoint.load(path)


def test_payload_without_a_header_is_reported(tmp_path):
    payload = serialization.msgpack_serialize({"leaves": {}})
    path = tmp_path / "headless.msgpack"
    path.write_bytes(serialization.msgpack_serialize(
        {"sha256": hashlib.sha256(payload).hexdigest(), "payload": payload}))
    with pytest.raises(checkpoint.CheckpointError, match="not a readable rljax checkpoint"):
        checkpoint.load(path)


def test_unknown_algorithm_is_a_checkpoint_error(saved):
    rewrite(saved, lambda header, body: header.__setitem__("algo", "sac"))
    with pytest.raises(checkpoint.CheckpointError, match="sac"):
        checkpoint.load(saved)


def test_config_that_does_not_fit_the_algorithm_is_reported(saved):
    rewrite(saved, lambda header, body: header["config"].__setitem__("buffer_size", 64))
    with pytest.raises(checkpoint.CheckpointError, match="does not fit ppo.Config.*buffer_size"):
        checkpoint.load(saved)


def test_missing_array_is_reported(saved, trained):
    count = len(jax.tree.leaves(trained[1]))
    rewrite(saved, lambda header, body: body["leaves"].pop(str(count - 1)))
    with pytest.raises(checkpoint.CheckpointError, match=f"holds {count - 1} arrays but ppo state has {count}"):
        checkpoint.load(saved)


def test_rng_of_the_wrong_shape_is_reported(saved):
    def widen_rng(header, body):
        index = header["leaf_paths"].index(".rng")
        body["leaves"][str(index)] = np.zeros((NUM_SEEDS, 4), np.uint32)

    rewrite(saved, widen_rng)
    with pytest.raises(checkpoint.CheckpointError, match=r"rng \.rng has shape \(2, 4\), expected \(2, 2\)"):
        checkpoint.load(saved)


def test_array_of_another_dtype_is_reported(saved):
    def halve(header, body):
        key = next(k for k, v in body["leaves"].items() if np.asarray(v).dtype == np.float32)
        body["leaves"][key] = np.asarray(body["leaves"][key]).astype(np.float16)

    rewrite(saved, halve)
    with pytest.raises(checkpoint.CheckpointError, match=r"is float16\[.*but the config gives float32"):
        checkpoint.load(saved)


def test_float64_checkpoint_is_refused_without_x64(saved):
    # what a process with jax_enable_x64 on writes: every float array float64
    def widen(header, body):
        header["x64"] = True
        for key, value in body["leaves"].items():
            if np.asarray(value).dtype == np.float32:
                body["leaves"][key] = np.asarray(value).astype(np.float64)

    rewrite(saved, widen)
    with pytest.raises(checkpoint.CheckpointError,
                       match="written with jax_enable_x64 on .* has it off .*expects float32"):
        checkpoint.load(saved)


def test_header_records_the_float_width(saved):
    body = serialization.msgpack_restore(serialization.msgpack_restore(saved.read_bytes())["payload"])
    assert json.loads(body["header"])["x64"] is False


@pytest.mark.timeout(300)
@pytest.mark.bitwise_across_programs
def test_resumed_dqn_run_equals_the_unchunked_run_bit_for_bit(tmp_path):
    # 24 iterations of 2 steps; learning starts at step 8 and the buffer (64 slots) is not yet
    # full at the cut, so a resumed run that lost or reordered its replay buffer would differ.
    config = tiny_config("dqn")
    key = jax.random.key(3)
    whole_state, whole_metrics = jax.jit(dqn.train)(key, config)

    half = config.num_iterations // 2
    run_half = jax.jit(lambda state: dqn.run(state, config, half))
    first_state, first = run_half(jax.jit(dqn.init)(key, config))
    path = checkpoint.save(tmp_path / "dqn.msgpack", "dqn", config, first_state, first)
    resumed = checkpoint.load(path, expected_config=config)
    assert int(resumed.state.buffer.size) == 2 * half  # 2 envs x `half` steps stored so far
    final_state, second = run_half(resumed.state)

    chex.assert_trees_all_equal(
        jax.tree.map(lambda a, b: np.concatenate([a, b]), first, second), whole_metrics)
    chex.assert_trees_all_equal(raw(final_state), raw(whole_state))
