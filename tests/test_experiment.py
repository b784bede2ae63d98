"""The seed experiment's bookkeeping: episode order, the previous-20 mean, threshold crossing."""

from __future__ import annotations

import numpy as np

from rljax import experiment


def test_running_mean_averages_the_previous_window_of_episodes():
    returns = np.arange(1.0, 31.0)
    curve = experiment.running_mean(returns, window=20)
    np.testing.assert_allclose(curve[:3], [1.0, 1.5, 2.0])
    np.testing.assert_allclose(curve[19], np.mean(returns[:20]))
    np.testing.assert_allclose(curve[29], np.mean(returns[10:30]))


def test_first_crossing_needs_a_full_window():
    curve = np.array([500.0] * 5 + [480.0] * 30)
    assert experiment.first_crossing(curve, 475.0, window=20) == 20
    assert experiment.first_crossing(np.full(30, 100.0), 475.0) is None


def test_reinforce_episode_sequence_is_updates_times_envs_in_order():
    metrics = {
        "env_steps": np.array([[[10, 25]]]),  # [lrs, seeds, iterations]
        "episode_returns": np.array([[[[1.0, 2.0], [3.0, 4.0]]]]),  # [..., iterations, envs]
    }
    (((returns, at),),) = experiment.episode_sequences("reinforce", metrics, None)
    np.testing.assert_array_equal(returns, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(at, [10, 10, 25, 25])


def test_ppo_episode_count_is_estimated_from_the_mean_length():
    class Config:
        steps_per_iteration = 100

    metrics = {
        "env_steps": np.array([[[100, 200, 300]]]),
        "episode_return": np.array([[[0.0, 20.0, 50.0]]]),
        "episode_length": np.array([[[0.0, 20.0, 50.0]]]),  # nothing ended in iteration 0
    }
    (((returns, at),),) = experiment.episode_sequences("ppo", metrics, Config())
    np.testing.assert_array_equal(returns, [20.0] * 5 + [50.0] * 2)
    np.testing.assert_array_equal(at, [200] * 5 + [300] * 2)
