"""IQM and bootstrap intervals against hand-checked values."""

import numpy as np
import pytest

from rljax import stats


def test_iqm_of_eight_scores_averages_the_middle_four():
    scores = np.array([100.0, 1, 2, 3, 4, 5, 6, -50])
    # sorted: -50 1 2 3 4 5 6 100 -> middle four 2 3 4 5
    assert stats.iqm(scores) == pytest.approx(3.5)


def test_iqm_of_five_scores_drops_one_at_each_end():
    assert stats.iqm(np.array([10.0, 0, 1, 2, 3])) == pytest.approx(2.0)


def test_iqm_ci_of_identical_scores_is_a_point():
    assert stats.iqm_ci(np.full(8, 500.0)) == (500.0, 500.0, 500.0)


def test_iqm_ci_brackets_the_iqm_and_is_seeded():
    scores = np.array([480.0, 490, 500, 500, 500, 500, 450, 495])
    score, low, high = stats.iqm_ci(scores, seed=3)
    assert low <= score <= high
    assert (score, low, high) == stats.iqm_ci(scores, seed=3)
    assert 450 <= low and high <= 500


def test_stratified_bootstrap_resamples_within_tasks():
    # two tasks on very different scales: a stratified resample always holds 4 of each
    scores = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    assert stats.iqm_ci(scores)[1:] == (0.5, 0.5)


def test_bootstrap_ci_ignores_nan_seeds():
    values = np.array([[1.0, 2.0], [3.0, np.nan], [5.0, 4.0]])
    mean, low, high = stats.bootstrap_ci(values)
    np.testing.assert_allclose(mean, [3.0, 3.0])
    assert np.all(low <= mean) and np.all(mean <= high)
