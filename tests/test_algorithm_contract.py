"""The algorithm contract (rljax.algos.registry): every algorithm module has the same names in the
same order, the shared half (rljax.core.algorithm, the training helpers) does what each module
relied on, the presets table is one table, and a new algorithm is one file the registry finds."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rljax import algos
from rljax.algos import presets, registry
from rljax.core import algorithm, replay, returns, training

CONTRACT = ("Config", "TrainState", "Parts", "make_parts", "init", "iterate", "run", "train", "act",
            "evaluate", "tuned")
NAMES = algos.algorithm_names()


def test_the_registry_finds_the_algorithms_by_their_files():
    assert NAMES == ("dqn", "ppo", "pqn", "q_learning", "reinforce", "sac", "td3")
    assert [algos.name_of(algos.get(n)) for n in NAMES] == list(NAMES)
    with pytest.raises(ValueError, match="allowed are dqn, ppo, pqn, q_learning, reinforce, sac, td3"):
        algos.get("presets")


@pytest.mark.parametrize("name", NAMES)
def test_every_algorithm_defines_the_contract_in_order(name):
    module = algos.get(name)
    tree = ast.parse(inspect.getsource(module))
    lines = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            lines[node.name] = node.lineno
    missing = [n for n in CONTRACT if n not in lines]
    assert missing == []
    order = sorted(CONTRACT, key=lines.get)
    assert order == list(CONTRACT)


@pytest.mark.parametrize("name", NAMES)
def test_every_train_state_carries_the_shared_bookkeeping(name):
    module = algos.get(name)
    fields = {f.name for f in dataclasses.fields(module.TrainState)}
    assert {"rng", *algorithm.bookkeeping()} <= fields
    assert list(inspect.signature(module.iterate).parameters)[:3] == ["state", "config", "parts"]
    assert module.PRESETS == presets.for_algorithm(name)


def test_bookkeeping_starts_at_zero_with_the_run_dtypes():
    chex.assert_trees_all_equal(
        algorithm.bookkeeping(),
        {"iteration": np.int32(0), "diverged": np.bool_(False),
         "last_return": np.float32(0.0), "last_length": np.float32(0.0)},
        strict=True,
    )


def test_train_is_run_of_init():
    from rljax.algos import q_learning

    config = q_learning.Config(total_timesteps=16 * 25 * 4)
    key = jax.random.key(3)
    trained = jax.jit(q_learning.train)(key, config)
    resumed = jax.jit(q_learning.run, static_argnums=2)(q_learning.init(key, config), config, 4)
    chex.assert_trees_all_equal(trained, resumed)


def test_linear_decay_is_the_hand_computed_ramp():
    values = [float(training.linear_decay(0.5, jnp.int32(i), 4)) for i in range(4)]
    np.testing.assert_allclose(values, [0.5, 0.375, 0.25, 0.125])
    assert float(training.linear_decay(0.5, jnp.int32(3), 4, anneal=False)) == 0.5


def test_minibatch_epochs_visit_every_sample_once_per_epoch_in_shuffled_order():
    batch = {"id": jnp.arange(12)}
    seen = []

    def step(count, minibatch):
        return count + 1, minibatch["id"]

    count, ids = training.shuffled_minibatch_epochs(step, 0, batch, jax.random.key(0), 3, 4)
    assert int(count) == 12
    chex.assert_shape(ids, (3, 4, 3))
    for epoch in np.asarray(ids):
        assert sorted(epoch.ravel().tolist()) == list(range(12))
        seen.append(epoch.ravel().tolist())
    assert seen[0] != seen[1] != list(range(12))  # shuffled, anew each epoch


def test_target_update_copies_averages_or_keeps():
    online, target = {"w": jnp.array([1.0, 3.0])}, {"w": jnp.array([0.0, 1.0])}
    chex.assert_trees_all_close(training.target_update(jnp.array(True), online, target, 1.0), online)
    chex.assert_trees_all_close(training.target_update(jnp.array(True), online, target, 0.25),
                                {"w": jnp.array([0.25, 1.5])})
    chex.assert_trees_all_close(training.target_update(jnp.array(False), online, target, 0.25), target)


def test_adam_decays_its_step_size_linearly_over_the_given_updates():
    params = {"w": jnp.array(0.0)}
    grads = {"w": jnp.array(1.0)}
    decayed = training.adam(0.1, decay_steps=4)
    state = decayed.init(params)
    steps = []
    for _ in range(4):
        updates, state = decayed.update(grads, state, params)
        steps.append(float(updates["w"]))
    # a constant gradient makes Adam's normalised step -1, so each update is -lr_k
    np.testing.assert_allclose(steps, [-0.1, -0.075, -0.05, -0.025], rtol=1e-5)
    clipped = training.adam(1.0, max_grad_norm=0.5)
    assert isinstance(clipped, optax.GradientTransformation)
    assert len(clipped.init(params)) == 2  # the clip, then Adam


def test_guarded_gradient_step_keeps_the_old_parameters_once_the_loss_is_not_finite():
    optimizer = optax.sgd(0.5)
    params = {"w": jnp.array(2.0)}
    state = optimizer.init(params)

    def loss(p, scale):
        return scale * p["w"] ** 2, p["w"]

    new, _, diverged, value, aux = training.guarded_gradient_step(
        loss, optimizer, params, state, jnp.array(False), 1.0)
    assert (float(new["w"]), bool(diverged), float(value), float(aux)) == (0.0, False, 4.0, 2.0)
    kept, _, diverged, _, _ = training.guarded_gradient_step(
        loss, optimizer, params, state, jnp.array(False), jnp.nan)
    assert float(kept["w"]) == 2.0 and bool(diverged)


def test_a_batch_drawn_from_bits_is_the_buffer_items_those_bits_index():
    buffer = replay.add(replay.init({"x": jnp.zeros(())}, 8), {"x": jnp.arange(5.0)})
    bits = replay.batches_bits(jax.random.key(1), 6, 1)
    chex.assert_trees_all_equal(bits[0], replay.index_bits(jax.random.key(1), 6))
    chex.assert_shape(replay.batches_bits(jax.random.key(1), 6, 3), (3, 6))
    batch = replay.sample_from_bits(buffer, bits[0])
    indices = replay.indices_from_bits(bits[0], buffer.size)
    np.testing.assert_array_equal(np.asarray(batch["x"]), np.asarray(indices, np.float32))
    assert int(jnp.max(indices)) < 5


def test_standardize_gives_zero_mean_and_unit_deviation():
    x = jnp.array([1.0, 2.0, 3.0, 6.0])
    np.testing.assert_allclose(np.asarray(returns.standardize(x)),
                               (np.array([1, 2, 3, 6]) - 3.0) / (np.std([1, 2, 3, 6]) + 1e-8), rtol=1e-6)


def test_the_presets_table_is_one_table_with_one_line_sources():
    for env_id, by_algorithm in presets.PRESETS.items():
        for name, preset in by_algorithm.items():
            assert name in NAMES
            assert "\n" not in preset.source and len(preset.source) <= 160, (env_id, name)
            config = algos.get(name).tuned(env_id)
            assert config.env_id == env_id
    fresh = presets.for_algorithm("ppo")
    fresh.clear()
    assert presets.for_algorithm("ppo")


NEW_ALGORITHM = '''
"""A toy algorithm: one file that fills the contract, found by the registry."""
from rljax.algos.q_learning import Config, TrainState, Parts, make_parts, init, iterate, run, train
from rljax.algos.q_learning import act, evaluate


def tuned(env_id, **overrides):
    raise ValueError("no presets")
'''


def test_a_new_algorithm_is_one_file_the_registry_and_checkpoints_pick_up(tmp_path, monkeypatch):
    from rljax.runtime import checkpoint

    (tmp_path / "toy_algorithm.py").write_text(NEW_ALGORITHM)
    monkeypatch.setattr(algos, "__path__", [*algos.__path__, str(tmp_path)])
    registry.algorithm_names.cache_clear()
    try:
        assert "toy_algorithm" in algos.algorithm_names()
        module = algos.get("toy_algorithm")
        assert algos.name_of(module) == "toy_algorithm"
        config = module.Config(total_timesteps=400)
        state = module.init(jax.random.key(0), config)
        path = checkpoint.save(tmp_path / "toy.ckpt", "toy_algorithm", config, state)
        assert checkpoint.load(path).algo == "toy_algorithm"
    finally:
        sys.modules.pop("rljax.algos.toy_algorithm", None)
        monkeypatch.undo()
        registry.algorithm_names.cache_clear()
        importlib.invalidate_caches()
