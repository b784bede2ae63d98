"""Q-learning's Config fields that no other test pins down, each against a number worked out here:
both schedules at values other than the defaults, the first table update from `initial_q` at the
config's gamma and step size, and the table's size from `map_name` (issue 34)."""

from __future__ import annotations

import jax
import numpy as np

from rljax.algos import q_learning as ql


def test_both_schedules_run_from_their_start_to_their_final_values_at_the_configs_rates():
    """2 envs x 5 steps, 40 steps in all: iteration i reports the values of its last step, taken
    2 (5i + 4) = 8, 18, 28, 38 env steps in, so f = 0.2, 0.45, 0.7, 0.95 of the run:
    alpha = 0.5 - 0.4 f and epsilon = 0.9 - 0.6 min(f / 0.25, 1)."""
    config = ql.Config(num_envs=2, num_steps=5, total_timesteps=40, learning_rate=0.5,
                       final_learning_rate=0.1, start_epsilon=0.9, end_epsilon=0.3,
                       exploration_fraction=0.25)
    state, metrics = jax.jit(ql.train, static_argnums=1)(jax.random.key(0), config)
    np.testing.assert_allclose(metrics["learning_rate"], [0.42, 0.32, 0.22, 0.12], rtol=1e-5)
    np.testing.assert_allclose(metrics["epsilon"], [0.42, 0.3, 0.3, 0.3], rtol=1e-5)
    assert state.runner.obs.shape == (2,)
    np.testing.assert_array_equal(metrics["env_steps"], [10, 20, 30, 40])


def test_the_first_update_moves_one_entry_of_the_initial_table_by_alpha_times_the_td_error():
    """The deterministic 4x4 lake, one env, one step from state 0: every move from 0 reaches 0,
    1 or 4, none a hole or the goal, so reward 0 and no termination. With Q = 2 everywhere,
    gamma 0.5 and alpha 0.4, Q(0, a) becomes 2 + 0.4 (0 + 0.5 x 2 - 2) = 1.6 for the action
    taken, and the other 63 entries stay 2."""
    config = ql.Config(is_slippery=False, num_envs=1, num_steps=1, total_timesteps=1,
                       initial_q=2.0, gamma=0.5, learning_rate=0.4)
    np.testing.assert_array_equal(ql.init(jax.random.key(0), config).q_table, np.full((16, 4), 2.0))
    state, _ = jax.jit(ql.train, static_argnums=1)(jax.random.key(0), config)
    table = np.asarray(state.q_table)
    changed = np.argwhere(table != 2.0)
    assert changed.shape == (1, 2) and changed[0, 0] == 0
    np.testing.assert_allclose(table[0, changed[0, 1]], 1.6, rtol=1e-6)


def test_map_name_sets_the_number_of_states_in_the_table():
    for map_name, states in (("4x4", 16), ("8x8", 64)):
        config = ql.Config(map_name=map_name, num_envs=1, num_steps=1, total_timesteps=1)
        assert ql.init(jax.random.key(0), config).q_table.shape == (states, 4)
