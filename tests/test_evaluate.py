"""`rljax.core.evaluate.episode_returns` against Gymnasium played from the same first states:
each of N episodes is counted once, from its reset to its own end, and nothing after it."""

from __future__ import annotations

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rljax
from rljax.core.evaluate import episode_returns


def _first_states(key, env, params, num_episodes):
    """The reset states episode_returns starts from: its key's first half, one reset each."""
    reset_key, _ = jax.random.split(key)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(reset_key, num_episodes), params)
    return states


def _gymnasium_return(env_id, state, policy):
    """Play one Gymnasium episode from `state` (set on the unwrapped env) under `policy(obs)`;
    the undiscounted return, with the time limit's truncation."""
    reference = gymnasium.make(env_id)
    reference.reset(seed=0)
    reference.unwrapped.state = np.asarray(state, np.float64)
    obs = reference.unwrapped._get_obs() if hasattr(reference.unwrapped, "_get_obs") else (
        np.asarray(state, np.float32))
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = reference.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    return total


@pytest.mark.parametrize("num_episodes", [1, 6])
def test_cartpole_returns_are_each_episodes_own_length_as_gymnasium_plays_it(num_episodes):
    """Always push left: every episode falls within a dozen steps, each at its own step (so a
    count past an episode's end, or one episode's steps given to another, shows)."""
    env, params = rljax.make("CartPole-v1")
    key = jax.random.key(5)
    left = lambda p, obs, k: jnp.zeros(obs.shape[0], jnp.int32)  # noqa: E731
    returns = jax.jit(lambda k: episode_returns(k, left, None, env, params, num_episodes))(key)
    states = _first_states(key, env, params, num_episodes)
    expected = [
        _gymnasium_return("CartPole-v1", [states.x[i], states.x_dot[i], states.theta[i],
                                          states.theta_dot[i]], lambda obs: 0)
        for i in range(num_episodes)]
    chex.assert_shape(returns, (num_episodes,))
    chex.assert_trees_all_equal(np.asarray(returns), np.asarray(expected, np.float32))
    if num_episodes > 1:
        assert len(set(expected)) > 1, expected  # the episodes end at different steps


def test_pendulum_returns_sum_all_200_rewards_of_each_episode_to_its_time_limit():
    """Pendulum never terminates: each return is its 200 rewards (the time limit), no more."""
    env, params = rljax.make("Pendulum-v1")
    key = jax.random.key(2)
    still = lambda p, obs, k: jnp.zeros((obs.shape[0], 1), obs.dtype)  # noqa: E731
    returns = jax.jit(lambda k: episode_returns(k, still, None, env, params, 3))(key)
    states = _first_states(key, env, params, 3)
    expected = [_gymnasium_return("Pendulum-v1", [states.theta[i], states.theta_dot[i]],
                                  lambda obs: np.zeros(1, np.float32)) for i in range(3)]
    chex.assert_trees_all_close(np.asarray(returns, np.float64), np.asarray(expected), rtol=1e-4)


def test_max_steps_cuts_every_episode_after_that_many_steps():
    env, params = rljax.make("Pendulum-v1")
    still = lambda p, obs, k: jnp.zeros((obs.shape[0], 1), obs.dtype)  # noqa: E731
    full = episode_returns(jax.random.key(2), still, None, env, params, 3)
    cut = episode_returns(jax.random.key(2), still, None, env, params, 3, max_steps=10)
    # rewards are -cost <= 0 and the swinging pendulum costs something at every step
    assert np.all(np.asarray(cut) < 0) and np.all(np.asarray(cut) > np.asarray(full))


def test_a_sampling_evaluation_acts_with_the_keys_it_is_given():
    """`evaluate(greedy=False)` samples its actions from the key it is given: the same key
    gives the same returns, another key other returns, and the returns are those of
    episode_returns under the algorithm's own sampling `act` on that key."""
    from rljax.algos import ppo
    from tests.tiny import tiny_config

    config = tiny_config("ppo")
    state = ppo.init(jax.random.key(0), config)
    env, params = rljax.make(config.env_id)
    sample = lambda trained, obs, k: ppo.act(config, trained, obs, k, greedy=False)  # noqa: E731
    evaluate = jax.jit(lambda k: ppo.evaluate(k, config, state, 8, greedy=False))
    first, again, other = evaluate(jax.random.key(1)), evaluate(jax.random.key(1)), evaluate(
        jax.random.key(2))
    chex.assert_trees_all_equal(first, again)
    assert not np.array_equal(np.asarray(first), np.asarray(other))
    direct = jax.jit(lambda k: episode_returns(k, sample, state, env, params, 8))(jax.random.key(1))
    chex.assert_trees_all_equal(first, direct)


def test_episodes_start_from_the_given_env_params():
    """A map other than the default, deterministic, whose start is one step from the goal:
    every episode moving right gets reward 1 in one step (the default 4x4 map would not)."""
    from rljax.envs import frozen_lake

    env, _ = rljax.make("FrozenLake-v1")
    params = frozen_lake.make_params(desc=["FFF", "FSG", "FFF"], is_slippery=False)
    right = lambda p, obs, k: jnp.full(obs.shape[0], 2, jnp.int32)  # noqa: E731  (2: right)
    returns = episode_returns(jax.random.key(0), right, None, env, params, 4)
    chex.assert_trees_all_equal(np.asarray(returns), np.ones(4, np.asarray(returns).dtype))
