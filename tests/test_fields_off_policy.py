"""SAC's and TD3's Config fields that the other tests leave open, each against a number worked out
here (issue 34): how num_envs, train_frequency and buffer_size fill and wrap the buffer,
batch_size, the layer sizes, learning_rate (Adam's first step), tau (the Polyak step), the
exploration noise processes and their scale, noise_horizon, and the target entropy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import td3
from rljax.core import off_policy
from test_off_policy import MODULES, NAMES, tiny
from test_sac import jitted_update, two_transitions
from tiny import raw


@pytest.mark.parametrize("name", NAMES)
def test_num_envs_train_frequency_and_buffer_size_set_how_the_buffer_fills_and_wraps(name):
    """3 envs, rounds of 6 env steps (2 vector steps), 10 slots: after each iteration of SAC
    (1 round) the buffer holds 6, 10, 10 and writes next at 6, 2, 8; TD3's iterations are 2
    rounds (12 steps): 10, 10 and 2, 4. Pendulum's 3 observations per env."""
    module = MODULES[name]
    config = tiny(name, num_envs=3, train_frequency=6, buffer_size=10, batch_size=4,
                  total_timesteps=36, learning_starts=36)
    state = module.init(jax.random.key(0), config)
    assert state.runner.obs.shape == (3, 3) and state.buffer.storage.action.shape == (10, 1)
    step = jax.jit(module.run, static_argnums=2)
    fills = []
    for _ in range(3 if name == "sac" else 2):
        state, _ = step(state, config, 1)
        fills.append((int(state.buffer.size), int(state.buffer.position)))
    assert fills == ([(6, 6), (10, 2), (10, 8)] if name == "sac" else [(10, 2), (10, 4)])


@pytest.mark.parametrize("name", NAMES)
def test_batch_size_is_the_number_of_transitions_a_gradient_step_samples(name):
    module = MODULES[name]
    config = tiny(name, batch_size=5, gradient_steps=2)
    noise = module.draw_noise(module.init(jax.random.key(0), config), 1, config, module.make_parts(config))
    assert noise.sample_bits.shape == (1, config.rounds, 2, 5)
    assert noise.normals.shape[-2:] == (5, 1)


@pytest.mark.parametrize("name", NAMES)
def test_actor_hidden_and_critic_hidden_give_the_layer_sizes(name):
    """Pendulum: 3 observations, 1 action; SAC's actor outputs a mean and a log-std."""
    module = MODULES[name]
    params = module.init(jax.random.key(0), tiny(name, actor_hidden=(3, 5), critic_hidden=(7,))).params
    shapes = jax.tree.map(np.shape, params)
    out = 2 if name == "sac" else 1
    assert shapes["actor"]["params"]["MLP_0"] == {
        "Dense_0": {"kernel": (3, 3), "bias": (3,)}, "Dense_1": {"kernel": (3, 5), "bias": (5,)},
        "Dense_2": {"kernel": (5, out), "bias": (out,)}}
    assert shapes["critic"]["params"]["MLP_0"] == {
        "Dense_0": {"kernel": (2, 4, 7), "bias": (2, 7)}, "Dense_1": {"kernel": (2, 7, 1), "bias": (2, 1)}}


def first_update(name, **fields):
    """(learner before, learner after one gradient step with the actor) on the two transitions."""
    module = MODULES[name]
    config = tiny(name, batch_size=2, **fields)
    parts = module.make_parts(config)
    state = jax.jit(module.init, static_argnums=1)(jax.random.key(0), config)
    learner = off_policy.Learner(state.params, state.target_params, state.opt_state, jnp.array(False))
    normals = jnp.full((2 if name == "sac" else 1, 2, 1), 0.3)
    after, _ = jitted_update(config, parts, module)(learner, two_transitions(), normals)
    return learner, after


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("learning_rate", [1e-3, 4e-2])
def test_learning_rate_is_the_size_of_adams_first_step(name, learning_rate):
    """Adam's first step is -lr g / (|g| + 1e-8): every critic parameter with a gradient above
    1e-4 moves by lr to 1e-3 relative."""
    before, after = first_update(name, learning_rate=learning_rate)
    moved = np.concatenate([np.abs(np.ravel(a - b)) for a, b in zip(
        jax.tree.leaves(after.params["critic"]), jax.tree.leaves(before.params["critic"]))])
    np.testing.assert_allclose(moved[moved > 1e-6], learning_rate, rtol=1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_tau_is_the_polyak_step_of_the_target_critics(name):
    before, after = first_update(name, tau=0.25)
    expected = jax.tree.map(lambda new, old: 0.25 * new + 0.75 * old,
                            after.params["critic"], before.target_params["critic"])
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7),
                 raw(after.target_params["critic"]), raw(expected))


@pytest.mark.parametrize("target, direction", [(5.0, 1.0), (-50.0, -1.0)])
def test_target_entropy_per_action_sets_which_way_the_temperature_moves(target, direction):
    """Against a target entropy of +5 per action (above any entropy of this actor) alpha rises by
    Adam's first step lr; against -50 (below) it falls by lr."""
    before, after = first_update("sac", target_entropy_per_action=target)
    step = float(after.params["log_alpha"] - before.params["log_alpha"])
    np.testing.assert_allclose(step, direction * 3e-4, rtol=1e-3)


def recovered_noise(action_noise: str, **fields) -> tuple[np.ndarray, np.ndarray, object]:
    """TD3 on Pendulum, 1 env, 600 steps acting from the start with a frozen-looking actor (a
    learning rate of 1e-12): (the noise values (stored - mu(obs)) / 0.05 [600], episode starts,
    the final state)."""
    config = td3.Config(total_timesteps=600, buffer_size=600, batch_size=4, learning_starts=0,
                        learning_rate=1e-12, actor_hidden=(4,), critic_hidden=(4,),
                        exploration_noise=0.05, action_noise=action_noise, **fields)
    state, _ = jax.jit(td3.train)(jax.random.key(4), config)
    storage = state.buffer.storage
    mu = np.asarray(td3.make_parts(config).actor.apply(state.params["actor"], storage.obs))
    noise = (np.asarray(storage.action) - mu)[:, 0] / 0.05
    return noise, np.arange(600) % 200 == 0, state


def lag_one_correlation(x: np.ndarray) -> float:
    return float(np.corrcoef(x[:-1], x[1:])[0, 1])


def test_action_noise_and_exploration_noise_make_white_pink_or_ou_exploration():
    """Recovered from the stored actions: white noise is uncorrelated step to step with unit
    variance; OU is a(t+1) = (1 - 0.0015) a(t) + sqrt(0.003) eps and restarts from 0 at each
    episode (Pendulum: every 200 steps); pink lies between."""
    white, _, _ = recovered_noise("white")
    assert abs(lag_one_correlation(white)) < 0.15 and 0.8 < white.var() < 1.2
    ou, starts, _ = recovered_noise("ou")
    assert lag_one_correlation(ou) > 0.98
    assert np.all(np.abs(ou[starts]) < 4 * np.sqrt(0.003))  # one increment after a reset
    increments = ou[1:] - (1 - 0.0015) * ou[:-1]
    np.testing.assert_allclose(increments[~starts[1:]].std(), np.sqrt(0.003), rtol=0.15)
    pink, _, _ = recovered_noise("pink")
    assert 0.3 < lag_one_correlation(pink) < 0.98


def test_noise_horizon_is_the_length_of_each_pink_sequence():
    """Steps [0, 100) are sequence 0 and [100, 200) sequence 1 of `colored_noise` from
    fold_in(noise_key, k)."""
    pink, _, state = recovered_noise("pink", noise_horizon=100)
    for k in range(2):
        sequence = off_policy.colored_noise(jax.random.fold_in(state.noise_key, k), 1.0, (1, 1), 100)
        np.testing.assert_allclose(pink[100 * k:100 * (k + 1)], np.asarray(sequence)[0, 0], rtol=1e-3, atol=1e-3)
