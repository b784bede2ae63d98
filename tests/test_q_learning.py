"""Tabular Q-learning and value iteration on FrozenLake-v1: correctness, convergence, contract."""

from __future__ import annotations

import functools

import chex
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rljax
from rljax.algos import q_learning as ql
from rljax.core.config import stack

# One small config for the contract tests, so its programs compile once per test session.
SMALL = ql.Config(total_timesteps=2_000, num_envs=4, num_steps=10)

# alpha = 1 and uniform behaviour on the deterministic lake: every visit is an exact backup.
DETERMINISTIC = ql.Config(
    is_slippery=False,
    total_timesteps=10_000,
    gamma=0.9,
    learning_rate=1.0,
    final_learning_rate=1.0,
    start_epsilon=1.0,
    end_epsilon=1.0,
)


@functools.partial(jax.jit, static_argnums=1)
def jit_train(key, config):
    return ql.train(key, config)


@functools.partial(jax.jit, static_argnums=(1, 2))
def jit_run(state, config, num_iterations):
    return ql.run(state, config, num_iterations)


def gymnasium_mdp(map_name: str, is_slippery: bool):
    """Gymnasium's P as dense float64 arrays: transition P[s, a, s'], expected reward R[s, a],
    and the probability that (s, a) ends the episode, built straight from `env.unwrapped.P`."""
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery).unwrapped
    num_states = env.observation_space.n
    continue_probs = np.zeros((num_states, 4, num_states))
    expected_reward = np.zeros((num_states, 4))
    for s in range(num_states):
        for a in range(4):
            for p, s_next, r, done in env.P[s][a]:
                expected_reward[s, a] += p * r
                if not done:
                    continue_probs[s, a, s_next] += p
    return continue_probs, expected_reward


def test_value_iteration_matches_a_linear_solve_of_the_bellman_equation_on_slippery_4x4():
    gamma = 0.99
    _, params = rljax.make("FrozenLake-v1")
    q_star = np.asarray(ql.value_iteration(params, gamma), np.float64)
    policy = q_star.argmax(axis=1)

    # Independently: V^pi = (I - gamma P_pi)^-1 R_pi for the greedy policy, in numpy float64.
    continue_probs, expected_reward = gymnasium_mdp("4x4", True)
    states = np.arange(16)
    p_pi = continue_probs[states, policy]
    r_pi = expected_reward[states, policy]
    v_pi = np.linalg.solve(np.eye(16) - gamma * p_pi, r_pi)
    np.testing.assert_allclose(q_star.max(axis=1), v_pi, atol=2e-5)
    # The policy is optimal: no action improves on V^pi anywhere (Bellman optimality).
    q_pi = expected_reward + gamma * continue_probs @ v_pi
    assert np.all(q_pi.max(axis=1) <= v_pi + 1e-12)


def test_value_iteration_on_the_deterministic_lake_is_gamma_to_the_distance():
    _, params = rljax.make("FrozenLake-v1", is_slippery=False)
    v_star = np.asarray(ql.value_iteration(params, 0.9)).max(axis=1)
    # Start is 6 moves from the goal; the last move pays 1.
    np.testing.assert_allclose(v_star[0], 0.9**5, rtol=1e-6)
    np.testing.assert_allclose(v_star[14], 1.0, rtol=1e-6)
    np.testing.assert_array_equal(v_star[[5, 7, 11, 12, 15]], 0.0)  # holes and goal


def test_q_learning_converges_to_q_star_on_the_deterministic_lake():
    state, _ = jit_train(jax.random.key(0), DETERMINISTIC)
    _, params = ql.make_env(DETERMINISTIC)
    q_star = ql.value_iteration(params, DETERMINISTIC.gamma)
    # Tolerance: float32 rounding of q + (target - q) only.
    assert float(jnp.max(jnp.abs(state.q_table - q_star))) < 1e-6


def test_q_learning_greedy_policy_is_optimal_on_the_slippery_lake():
    config = ql.Config(total_timesteps=200_000)
    state, metrics = jit_train(jax.random.key(0), config)
    _, params = ql.make_env(config)
    q_star = np.asarray(ql.value_iteration(params, config.gamma))
    policy = np.asarray(ql.greedy_policy(state.q_table))
    # Every greedy action is a maximiser of Q* (state 6 has two).
    assert np.all(q_star[np.arange(16), policy] >= q_star.max(axis=1) - 1e-6)
    assert not bool(metrics["diverged"][-1])
    # And its exact chance of success within 100 steps is the optimal stationary policy's.
    success = ql.policy_success_probability(params, jnp.asarray(policy))[0]
    success_star = ql.policy_success_probability(params, ql.greedy_policy(q_star))[0]
    np.testing.assert_allclose(success, success_star, rtol=1e-6)
    assert 0.73 < float(success) <= float(ql.optimal_success_probability(params)[0]) < 0.75


def test_q_update_does_not_bootstrap_at_termination_but_does_at_truncation():
    q = jnp.zeros((3, 2)).at[2].set(jnp.array([4.0, 10.0]))
    obs, action = jnp.array([0, 1]), jnp.array([1, 0])
    reward, next_obs = jnp.array([1.0, 1.0]), jnp.array([2, 2])
    # Env 0 terminated into state 2; env 1 was truncated there (not terminated): it bootstraps.
    terminated = jnp.array([True, False])
    new_q, td = ql.q_update(q, obs, action, reward, next_obs, terminated, 0.5, 0.25)
    np.testing.assert_allclose(td, [1.0, 1.0 + 0.5 * 10.0])
    np.testing.assert_allclose(new_q[0, 1], 0.25 * 1.0)
    np.testing.assert_allclose(new_q[1, 0], 0.25 * 6.0)
    np.testing.assert_array_equal(new_q[2], q[2])


def test_q_update_averages_envs_that_hit_the_same_pair():
    q = jnp.zeros((2, 2))
    obs, action = jnp.array([0, 0, 1]), jnp.array([1, 1, 0])
    reward = jnp.array([1.0, 3.0, 2.0])
    new_q, _ = ql.q_update(q, obs, action, reward, jnp.array([1, 1, 1]),
                           jnp.array([True, True, True]), 0.9, 0.5)
    np.testing.assert_allclose(new_q, [[0.0, 0.5 * 2.0], [0.5 * 2.0, 0.0]])


def test_schedules_are_linear_in_env_steps():
    _, metrics = jit_train(jax.random.key(0), SMALL)
    # Metrics report the values used at each iteration's last step, 4 * (10 i + 9) steps in.
    fraction = 4 * (10 * np.arange(SMALL.num_iterations) + 9) / SMALL.total_timesteps
    np.testing.assert_allclose(metrics["learning_rate"], 0.1 - 0.09 * fraction, rtol=1e-5)
    epsilon = 1.0 - 0.95 * np.minimum(fraction / 0.5, 1.0)
    np.testing.assert_allclose(metrics["epsilon"], epsilon, rtol=1e-5)


def test_train_metrics_have_one_row_per_iteration_and_count_env_steps():
    state, metrics = jit_train(jax.random.key(0), SMALL)
    for name in ("env_steps", "episode_return", "episode_length", "diverged", "td_error",
                 "epsilon", "learning_rate"):
        chex.assert_shape(metrics[name], (SMALL.num_iterations,))
    np.testing.assert_array_equal(metrics["env_steps"], 40 * np.arange(1, 51))
    assert int(state.iteration) == SMALL.num_iterations == 50
    chex.assert_shape(state.q_table, (16, 4))
    assert state.params is state.q_table
    assert np.all((np.asarray(metrics["episode_return"]) >= 0) & (metrics["episode_return"] <= 1))


def test_train_is_deterministic_and_seeds_matter():
    first, metrics_first = jit_train(jax.random.key(3), SMALL)
    second, metrics_second = jit_train(jax.random.key(3), SMALL)
    chex.assert_trees_all_equal((first, metrics_first), (second, metrics_second))
    other, _ = jit_train(jax.random.key(4), SMALL)
    assert not np.array_equal(first.q_table, other.q_table)


def test_train_runs_unjitted():
    config = ql.Config(total_timesteps=80, num_envs=4, num_steps=10)
    state, metrics = ql.train(jax.random.key(0), config)
    chex.assert_shape(metrics["env_steps"], (2,))
    assert int(state.iteration) == 2


@pytest.mark.bitwise_across_programs
def test_chunked_run_is_bitwise_one_run():
    state = ql.init(jax.random.key(5), SMALL)
    whole, metrics_whole = jit_run(state, SMALL, 4)
    half, metrics_a = jit_run(state, SMALL, 2)
    half, metrics_b = jit_run(half, SMALL, 2)
    metrics_chunks = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), metrics_a, metrics_b)
    chex.assert_trees_all_equal((whole, metrics_whole), (half, metrics_chunks))


@pytest.mark.bitwise_across_programs
def test_progress_callback_sees_every_iteration_and_changes_nothing():
    seen = []
    with_progress = jax.jit(lambda k: ql.train(k, SMALL, progress=seen.append))(jax.random.key(0))
    jax.block_until_ready(with_progress)
    chex.assert_trees_all_equal(with_progress, jit_train(jax.random.key(0), SMALL))
    assert [int(m["env_steps"]) for m in seen] == [40 * i for i in range(1, 51)]


def test_vmap_over_seeds_gives_each_member_its_own_run_independent_of_position():
    keys = jax.random.split(jax.random.key(0), 4)
    sweep = jax.jit(jax.vmap(ql.train, in_axes=(0, None)), static_argnums=1)
    states, metrics = sweep(keys, SMALL)
    chex.assert_shape(states.q_table, (4, 16, 4))
    chex.assert_shape(metrics["episode_return"], (4, SMALL.num_iterations))
    assert not np.array_equal(states.q_table[0], states.q_table[1])
    order = jnp.array([2, 0, 3, 1])
    shuffled, _ = sweep(keys[order], SMALL)
    for position, member in enumerate(np.asarray(order)):
        np.testing.assert_array_equal(shuffled.q_table[position], states.q_table[member])


def test_vmap_over_a_stacked_config_sweeps_the_learning_rate():
    configs = [ql.Config(total_timesteps=2_000, num_envs=4, num_steps=10, learning_rate=lr)
               for lr in (0.05, 0.5)]
    sweep = jax.jit(jax.vmap(ql.train, in_axes=(None, 0)))
    states, metrics = sweep(jax.random.key(0), stack(configs))
    chex.assert_shape(states.q_table, (2, 16, 4))
    np.testing.assert_allclose(metrics["learning_rate"][:, 0], [0.05 - 0.04 * 36 / 2000,
                                                                0.5 - 0.49 * 36 / 2000], rtol=1e-5)
    assert not np.array_equal(states.q_table[0], states.q_table[1])


def test_a_non_finite_table_stops_updating_without_touching_its_neighbours():
    run = jax.jit(jax.vmap(lambda s: ql.run(s, SMALL, 2)))
    states = jax.vmap(ql.init, in_axes=(0, None))(jax.random.split(jax.random.key(0), 2), SMALL)
    poisoned = states.replace(q_table=states.q_table.at[0, 5, 0].set(jnp.inf))
    clean_after, _ = run(states)
    poisoned_after, metrics = run(poisoned)
    assert bool(metrics["diverged"][0, 0]) and not bool(np.any(metrics["diverged"][1]))
    np.testing.assert_array_equal(poisoned_after.q_table[0], poisoned.q_table[0])
    np.testing.assert_array_equal(poisoned_after.q_table[1], clean_after.q_table[1])


@jax.jit
def evaluate_both_ways(states):
    """2000 greedy and 8 epsilon-greedy evaluation episodes of each of a batch of states."""
    greedy = jax.vmap(lambda s: ql.evaluate(jax.random.key(1), SMALL, s, 2000))(states)
    explore = jax.vmap(lambda s: ql.evaluate(jax.random.key(2), SMALL, s, 8, greedy=False))(states)
    return greedy, explore


def test_evaluate_is_jittable_vmappable_and_agrees_with_the_exact_success_probability():
    _, params = ql.make_env(SMALL)
    q_star = ql.value_iteration(params, SMALL.gamma)
    learned, _ = jit_train(jax.random.key(0), SMALL)
    states = jax.tree.map(lambda a, b: jnp.stack([a, b]), learned.replace(q_table=q_star), learned)
    greedy, explore = evaluate_both_ways(states)
    chex.assert_shape(greedy, (2, 2000))
    chex.assert_shape(explore, (2, 8))
    assert set(np.unique(np.asarray(greedy))) <= {0.0, 1.0}
    exact = float(ql.policy_success_probability(params, ql.greedy_policy(q_star))[0])
    assert abs(float(greedy[0].mean()) - exact) < 4 * np.sqrt(exact * (1 - exact) / 2000)


def test_config_maps_to_the_environment_it_names():
    env, params = ql.make_env(ql.Config(map_name="8x8", is_slippery=False))
    assert env.num_states == 64 and not bool(params.is_slippery)
    assert params.max_steps_in_episode == 200
    assert ql.Config().num_iterations == 400_000 // (16 * 25)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(env_id="CartPole-v1"), "env_id"),
        (dict(map_name="5x5"), "map_name"),
        (dict(is_slippery="no"), "is_slippery"),
        (dict(num_envs=0), "num_envs"),
        (dict(num_steps=2.5), "num_steps"),
        (dict(total_timesteps=10), "total_timesteps"),
        (dict(gamma=1.5), "gamma"),
        (dict(learning_rate=0.0), "learning_rate"),
        (dict(learning_rate=1.5), "learning_rate"),
        (dict(final_learning_rate=-0.1), "final_learning_rate"),
        (dict(start_epsilon=1.1), "start_epsilon"),
        (dict(end_epsilon=-0.1), "end_epsilon"),
        (dict(exploration_fraction=0.0), "exploration_fraction"),
        (dict(initial_q=float("nan")), "initial_q"),
    ],
)
def test_bad_config_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"Config\.{field}"):
        ql.Config(**kwargs)
