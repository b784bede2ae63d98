"""DQN's Config fields that no other test pins down, each against a number worked out here: the
number of environments and the replay capacity (the buffer's fill and write position after each
iteration), the batch size, the Q-network's layer sizes and the epsilon schedule at values other
than the defaults (issue 34)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import dqn
from rljax.core import replay


def small(**fields) -> dqn.Config:
    base = dict(num_envs=3, train_frequency=3, buffer_size=7, batch_size=2, total_timesteps=12,
                learning_starts=6, target_update_interval=6, hidden_sizes=(4,))
    return dqn.Config(**{**base, **fields})


def test_num_envs_and_buffer_size_set_how_the_replay_buffer_fills_and_wraps():
    """3 envs, 3 env steps an iteration: 3 transitions go in per iteration, into 7 slots, so
    after iterations 1..4 the buffer holds 3, 6, 7, 7 and writes next at 3, 6, 9 % 7, 12 % 7."""
    config = small()
    state = dqn.init(jax.random.key(0), config)
    assert state.runner.obs.shape == (3, 4)  # CartPole's 4 observations per env
    assert state.buffer.storage.reward.shape == (7,)
    step = jax.jit(dqn.run, static_argnums=2)
    sizes, positions = [], []
    for _ in range(4):
        state, _ = step(state, config, 1)
        sizes.append(int(state.buffer.size))
        positions.append(int(state.buffer.position))
    assert sizes == [3, 6, 7, 7]
    assert positions == [3, 6, 2, 5]


def test_batch_size_is_the_number_of_transitions_a_gradient_step_samples():
    config = small(batch_size=5, gradient_steps=2)
    parts = dqn.make_parts(config)
    state = dqn.init(jax.random.key(0), config)
    state, _ = jax.jit(dqn.run, static_argnums=2)(state, config, 2)
    noise = dqn.draw_noise(state, 1, config, parts)
    assert noise.sample_bits.shape == (1, 2, 5)
    batch = replay.sample_from_bits(state.buffer, noise.sample_bits[0, 0])
    assert batch.reward.shape == (5,) and batch.obs.shape == (5, 4)


def test_hidden_sizes_give_the_q_networks_layer_sizes():
    """CartPole: 4 observations, 2 actions."""
    config = small(hidden_sizes=(3, 5))
    params = dqn.init(jax.random.key(0), config).params["params"]["MLP_0"]
    assert jax.tree.map(np.shape, params) == {
        "Dense_0": {"kernel": (4, 3), "bias": (3,)}, "Dense_1": {"kernel": (3, 5), "bias": (5,)},
        "Dense_2": {"kernel": (5, 2), "bias": (2,)}}


def test_epsilon_goes_from_epsilon_start_to_epsilon_end_over_epsilon_decay_steps():
    """Iteration i (0-based) of 2 env steps acts with epsilon at the 2i steps before it:
    0.8 - 0.6 min(2i / 12, 1) = 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, then 0.2."""
    config = small(num_envs=2, train_frequency=2, buffer_size=8, total_timesteps=20,
                   learning_starts=20, target_update_interval=2, epsilon_start=0.8,
                   epsilon_end=0.2, epsilon_decay_steps=12)
    _, metrics = jax.jit(dqn.train, static_argnums=1)(jax.random.key(0), config)
    np.testing.assert_allclose(metrics["epsilon"], [0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.2, 0.2, 0.2],
                               rtol=1e-5)


def test_epsilon_zero_acts_greedily_and_epsilon_one_uniformly():
    """With epsilon 0 every stored action is the argmax of the (untrained, never updated)
    Q-network at its observation; with epsilon 1 about half of them are not (2 actions)."""
    def stored(epsilon):
        config = small(num_envs=4, train_frequency=4, buffer_size=64, total_timesteps=64,
                       learning_starts=64, target_update_interval=4, epsilon_start=epsilon,
                       epsilon_end=epsilon)
        state, _ = jax.jit(dqn.train, static_argnums=1)(jax.random.key(0), config)
        q = dqn.make_parts(config).network.apply(state.params, state.buffer.storage.obs)
        return np.asarray(state.buffer.storage.action), np.asarray(jnp.argmax(q, axis=-1))

    actions, greedy = stored(0.0)
    np.testing.assert_array_equal(actions, greedy)
    actions, greedy = stored(1.0)
    assert 16 <= np.sum(actions != greedy) <= 48  # Binomial(64, 1/2): 32 +- 4 sd


def test_iterate_without_noise_draws_the_iterations_numbers_from_the_run_key_as_run_does():
    """`iterate(state, config, parts)` with no noise draws its own from `state.rng`: the same
    iteration as `run(state, config, 1)`, which draws them ahead (same next key, same actions and
    stored transitions, the same gradient step)."""
    config = small(learning_starts=0)
    parts = dqn.make_parts(config)
    state, _ = jax.jit(dqn.run, static_argnums=2)(dqn.init(jax.random.key(0), config), config, 2)
    alone, alone_metrics = jax.jit(lambda s: dqn.iterate(s, config, parts))(state)
    ran, ran_metrics = jax.jit(dqn.run, static_argnums=2)(state, config, 1)
    chex.assert_trees_all_equal(jax.random.key_data(alone.rng), jax.random.key_data(ran.rng))
    chex.assert_trees_all_equal(alone.buffer, ran.buffer)
    chex.assert_trees_all_equal(alone.runner.obs, ran.runner.obs)
    chex.assert_trees_all_close(alone.params, ran.params, rtol=1e-6, atol=1e-7)
    assert int(alone.gradient_steps) == int(state.gradient_steps) + 1
    moved = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), alone.params, state.params)
    assert any(jax.tree.leaves(moved)), "the iteration took no gradient step"
    np.testing.assert_allclose(alone_metrics["q_loss"], ran_metrics["q_loss"][0], rtol=1e-6)


def test_each_vector_step_of_an_iteration_acts_with_epsilon_at_its_own_env_step():
    """2 envs, 4 vector steps an iteration, epsilon 1 -> 0 over 8 env steps: vector step k of the
    first iteration acts with epsilon 1 - 2k / 8 = 1, 0.75, 0.5, 0.25. With explore draws 0.8,
    0.8, 0.4, 0.4 it explores at steps 0 and 2 only. The Q-network is set to prefer action 0
    everywhere and the random action is 1, so the stored actions show which steps explored."""
    config = small(num_envs=2, train_frequency=8, buffer_size=8, total_timesteps=16,
                   learning_starts=16, target_update_interval=8, epsilon_start=1.0,
                   epsilon_end=0.0, epsilon_decay_steps=8)
    parts = dqn.make_parts(config)
    state = dqn.init(jax.random.key(0), config)
    params = jax.tree.map(jnp.zeros_like, state.params)
    params["params"]["MLP_0"]["Dense_1"]["bias"] = jnp.array([1.0, 0.0])
    state = state.replace(params=params, target_params=params)
    noise = jax.tree.map(lambda x: x[0], dqn.draw_noise(state, 1, config, parts))
    noise = noise._replace(explore=jnp.repeat(jnp.array([[0.8], [0.8], [0.4], [0.4]]), 2, axis=1),
                           random_action=jnp.ones((4, 2), jnp.int32))
    state, _ = jax.jit(lambda s, n: dqn.iterate(s, config, parts, n))(state, noise)
    np.testing.assert_array_equal(state.buffer.storage.action, [1, 1, 0, 0, 1, 1, 0, 0])


@pytest.mark.parametrize("name", ["dqn", "pqn"])
def test_act_is_argmax_q_when_greedy_and_epsilon_greedy_at_epsilon_end_otherwise(name):
    """act on 4000 observations, 2 actions: greedy, numpy's argmax of the network's Q values;
    not greedy, a uniform action with probability epsilon, so a fraction epsilon / 2 of the actions
    differ from the argmax (binomial: 4000 x 0.5 +- 32, x 0.25 +- 27, 0): epsilon defaults to
    epsilon_end (1 here), then 0.5 and 0 given."""
    from rljax.algos import pqn

    module = {"dqn": dqn, "pqn": pqn}[name]
    config = (small(epsilon_end=1.0) if name == "dqn" else
              pqn.Config(num_envs=2, num_steps=4, total_timesteps=8, num_minibatches=1,
                         hidden_sizes=(16,), epsilon_end=1.0))
    state = jax.jit(module.init)(jax.random.key(0), config)
    obs = jax.random.normal(jax.random.key(1), (4000, 4))
    q_values = np.asarray(jax.jit(module.make_parts(config).network.apply)(state.params, obs))
    act = jax.jit(module.act, static_argnames="greedy")
    key = jax.random.key(2)
    np.testing.assert_array_equal(act(config, state, obs, key), q_values.argmax(-1))
    assert len(np.unique(q_values.argmax(-1))) == 2  # both actions are someone's argmax

    def differing(**epsilon):
        return int(np.sum(np.asarray(act(config, state, obs, key, greedy=False, **epsilon)) != q_values.argmax(-1)))

    assert 1800 <= differing() <= 2200
    assert 850 <= differing(epsilon=0.5) <= 1150
    assert differing(epsilon=0.0) == 0
