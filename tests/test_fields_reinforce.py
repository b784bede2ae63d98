"""REINFORCE's Config fields that no other test pins down, each against a number worked out here:
the policy optimizer and its step size, the baseline's step size, the two networks' layer sizes
and their activation (issue 34)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from rljax.algos import reinforce
from rljax.core import returns
from tiny import numpy_mlp

NUMPY_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


def small(**fields) -> reinforce.Config:
    """Probe-TimeLimit: obs t / 3, reward 1, cut at 3 steps, so an update is a 3-step scan."""
    base = dict(env_id="Probe-TimeLimit-v0", num_envs=2, total_timesteps=6, policy_hidden=(4,),
                value_hidden=(4,))
    return reinforce.Config(**{**base, **fields})


def first_update(config):
    """(params before, params after one update, the update's gradients on the same episodes)."""
    parts = reinforce.make_parts(config)

    def update():  # one program: run op by op, it would compile a program per operation
        state = reinforce.init(jax.random.key(0), config)
        new_state, _ = reinforce.iterate(state, config, parts)
        _, episodes_key = jax.random.split(state.rng)
        batch = reinforce.collect_episodes(episodes_key, config, state.params["policy"], parts.env,
                                           parts.env_params)
        grads = reinforce.loss_gradients(state.params, batch, config, parts.env, parts.env_params)
        return state.params, new_state.params, grads

    return jax.jit(update)()


# float32 parameters of order 1 round a step to within about one ulp (1.2e-7 to 2.4e-7)
def adam_first_step(g, lr, eps=1e-8):
    """Adam's first bias-corrected step (m_hat = g, v_hat = g^2): -lr g / (|g| + eps)."""
    return -lr * g / (np.abs(g) + eps)


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_the_policy_takes_one_step_of_its_optimizer_at_learning_rate(optimizer):
    """sgd moves the policy by -learning_rate x gradient; adam by its first step; the baseline
    always by Adam's first step at value_learning_rate (a different rate here)."""
    lr, value_lr = 0.05, 0.003
    config = small(optimizer=optimizer, learning_rate=lr, value_learning_rate=value_lr)
    before, after, grads = first_update(config)
    for old, new, g in zip(jax.tree.leaves(before["policy"]), jax.tree.leaves(after["policy"]),
                           jax.tree.leaves(grads.policy_grads)):
        g = np.asarray(g, np.float64)
        expected = -lr * g if optimizer == "sgd" else adam_first_step(g, lr)
        np.testing.assert_allclose(np.asarray(new) - np.asarray(old), expected, rtol=2e-3, atol=3e-7)
    for old, new, g in zip(jax.tree.leaves(before["value"]), jax.tree.leaves(after["value"]),
                           jax.tree.leaves(grads.value_grads)):
        np.testing.assert_allclose(np.asarray(new) - np.asarray(old),
                                   adam_first_step(np.asarray(g, np.float64), value_lr), rtol=2e-3, atol=3e-7)
    policy_grads = np.concatenate([np.ravel(g) for g in jax.tree.leaves(grads.policy_grads)])
    assert np.abs(policy_grads).max() > 1e-3  # a gradient that the step can be seen to follow


def test_policy_hidden_and_value_hidden_give_the_networks_layer_sizes():
    """CartPole: 4 observations, 2 actions."""
    config = reinforce.Config(num_envs=2, total_timesteps=1000, policy_hidden=(3, 5), value_hidden=(7,))
    params = reinforce.init(jax.random.key(0), config).params
    assert jax.tree.map(np.shape, params["policy"]["params"]["MLP_0"]) == {
        "Dense_0": {"kernel": (4, 3), "bias": (3,)}, "Dense_1": {"kernel": (3, 5), "bias": (5,)},
        "Dense_2": {"kernel": (5, 2), "bias": (2,)}}
    assert jax.tree.map(np.shape, params["value"]["params"]["MLP_0"]) == {
        "Dense_0": {"kernel": (4, 7), "bias": (7,)}, "Dense_1": {"kernel": (7, 1), "bias": (1,)}}


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_activation_is_the_nonlinearity_of_both_networks(activation):
    config = reinforce.Config(num_envs=2, total_timesteps=1000, policy_hidden=(6, 5),
                              value_hidden=(6,), activation=activation)
    params = reinforce.init(jax.random.key(1), config).params
    parts = reinforce.make_parts(config)
    obs = np.array([[0.5, -1.0, 2.0, -0.3], [-2.0, 1.5, 0.1, 0.7]], np.float32)
    act = NUMPY_ACTIVATIONS[activation]
    logits = parts.policy.apply(params["policy"], jnp.asarray(obs))
    value = parts.value.apply(params["value"], jnp.asarray(obs))
    np.testing.assert_allclose(logits, numpy_mlp(params["policy"]["params"]["MLP_0"], obs, act),
                               rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(value, numpy_mlp(params["value"]["params"]["MLP_0"], obs, act)[:, 0],
                               rtol=1e-4, atol=1e-6)
    other = NUMPY_ACTIVATIONS["relu" if activation == "tanh" else "tanh"]
    assert not np.allclose(value, numpy_mlp(params["value"]["params"]["MLP_0"], obs, other)[:, 0], rtol=1e-3)


def test_each_update_advances_the_iteration_by_one_and_env_steps_by_its_real_steps():
    """Probe-TimeLimit cuts every episode at 3 steps of reward 1: each update of 2 envs plays
    6 real steps, its episodes return 3 and last 3 steps (at init the state's last return and
    length are 0)."""
    config = small(total_timesteps=12)
    parts = reinforce.make_parts(config)
    state = reinforce.init(jax.random.key(0), config)
    step = jax.jit(lambda s: reinforce.iterate(s, config, parts))
    np.testing.assert_allclose([state.last_return, state.last_length], [0.0, 0.0])
    for k in (1, 2):
        state, metrics = step(state)
        assert int(state.iteration) == k
        assert int(state.env_steps) == int(metrics["env_steps"]) == 6 * k
        np.testing.assert_allclose([metrics["episode_return"], metrics["episode_length"]], [3.0, 3.0])
        # the contract's episode statistics in the state are this update's
        np.testing.assert_allclose([state.last_return, state.last_length], [3.0, 3.0])


def test_episodes_keep_the_observation_after_the_cut_and_the_action_sampled_before_the_clip():
    """Probe-TimeLimit (obs t / 3, cut at t = 3): every episode reaches the limit and its final
    observation is the one after the third step, 3 / 3 = 1 (not 2 / 3, the one before it).
    Probe-ContinuousTarget (reward -(a - 0.7)^2 of the action it receives, no clip of its own):
    the env receives the sampled action clipped to [-1, 1], the batch keeps it unclipped."""
    config = small(num_envs=4, total_timesteps=12)
    parts = reinforce.make_parts(config)
    state = reinforce.init(jax.random.key(0), config)
    batch = reinforce.collect_episodes(jax.random.key(1), config, state.params["policy"],
                                       parts.env, parts.env_params)
    assert bool(jnp.all(batch.reached_limit))
    np.testing.assert_allclose(batch.final_obs, np.ones((4, 1)))

    config = small(env_id="Probe-ContinuousTarget-v0", num_envs=64, total_timesteps=192)
    parts = reinforce.make_parts(config)
    state = reinforce.init(jax.random.key(0), config)
    batch = reinforce.collect_episodes(jax.random.key(1), config, state.params["policy"],
                                       parts.env, parts.env_params)
    action, reward = np.asarray(batch.action[0, :, 0]), np.asarray(batch.reward[0])
    assert np.any(np.abs(action) > 1)  # the initial std (1) samples outside the bounds
    np.testing.assert_allclose(reward, -(np.clip(action, -1, 1) - 0.7) ** 2, rtol=1e-6)


def test_masked_standardise_uses_the_real_entries_alone_even_when_there_is_one():
    """Mean and std over the masked entries, by hand: x = (1, 2, 4, 100) with the last masked out
    has mean 7/3 and variance 14/9; a single real entry has mean itself and std 0."""
    x, mask = jnp.array([1.0, 2.0, 4.0, 100.0]), jnp.array([True, True, True, False])
    mean, std = 7 / 3, np.sqrt(14 / 9)
    np.testing.assert_allclose(returns.masked_standardise(x, mask), (np.array(x) - mean) / (std + 1e-8),
                               rtol=1e-6)
    one = returns.masked_standardise(jnp.array([3.0, 5.0]), jnp.array([True, False]))
    np.testing.assert_allclose(one, [0.0, 2.0 / 1e-8], rtol=1e-6)


def test_a_batch_of_one_real_step_averages_the_value_loss_and_entropy_over_that_one_step():
    """Probe-ConstantReward (one step, reward 1) with one env: the update holds one real step, so
    the value loss is (V(0) - 1)^2 and the entropy that of pi(.|0), each over a count of 1."""
    config = small(env_id="Probe-ConstantReward-v0", num_envs=1, total_timesteps=3,
                   baseline="value")
    parts = reinforce.make_parts(config)

    @jax.jit
    def one_update():
        params = reinforce.init(jax.random.key(0), config).params
        batch = reinforce.collect_episodes(jax.random.key(1), config, params["policy"], parts.env,
                                           parts.env_params)
        return params, batch, reinforce.loss_gradients(params, batch, config, parts.env, parts.env_params)

    params, batch, grads = one_update()
    assert int(batch.mask.sum()) == 1
    value = float(parts.value.apply(params["value"], jnp.zeros((1,)))[()])
    logits = np.asarray(parts.policy.apply(params["policy"], jnp.zeros((1,))), np.float64)
    probs = np.exp(logits - logits.max()) / np.exp(logits - logits.max()).sum()
    np.testing.assert_allclose(grads.value_loss, (value - 1.0) ** 2, rtol=1e-5)
    np.testing.assert_allclose(grads.entropy, -np.sum(probs * np.log(probs)), rtol=1e-5)
