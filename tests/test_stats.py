"""IQM and bootstrap intervals against hand-checked values."""

import warnings

import numpy as np
import pytest

from rljax.core import stats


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


# The exact bootstrap distribution of a tiny sample fixes each quantile of the interval: with
# 2000 resamples the empirical CDF sits within ~0.01 (one sd) of the exact one, and every level
# below is at least 0.05 from a jump.


def test_iqm_ci_levels_of_two_seeds_match_the_exact_bootstrap_distribution():
    # Seeds {0, 1}, n < 4 so nothing is cut: resample IQMs 0, 0.5, 1 with probability 1/4, 1/2,
    # 1/4, i.e. CDF 0.25 at 0 and 0.75 at 0.5.
    scores = np.array([0.0, 1.0])
    # confidence 0.4: levels 0.3 and 0.7 -> 0.5 and 0.5
    assert stats.iqm_ci(scores, confidence=0.4) == (0.5, 0.5, 0.5)
    # confidence 0.8: levels 0.1 and 0.9 -> 0 and 1
    assert stats.iqm_ci(scores, confidence=0.8) == (0.5, 0.0, 1.0)


def test_iqm_ci_cuts_a_quarter_of_the_pooled_resample():
    # Tasks [0, 0] and [10, 20]: each resample pools 4 scores, 0 0 and two of task B's, and the
    # IQM drops one at each end: B draws 10 10 or 10 20 (p = 3/4) -> mean(0, 10) = 5; 20 20 -> 10.
    scores = np.array([[0.0, 0.0], [10.0, 20.0]])
    assert stats.iqm_ci(scores, confidence=0.4) == (5.0, 5.0, 5.0)  # levels 0.3, 0.7
    assert stats.iqm_ci(scores, confidence=0.8) == (5.0, 5.0, 10.0)  # levels 0.1, 0.9


def test_iqm_ci_defaults_are_2000_resamples_and_seed_0():
    # The intervals in results/*.json were made with the defaults; they must not drift.
    scores = np.random.default_rng(5).normal(size=(3, 7))
    assert stats.iqm_ci(scores) == stats.iqm_ci(scores, 0.95, num_resamples=2000, seed=0)
    assert stats.iqm_ci(scores) != stats.iqm_ci(scores, 0.95, num_resamples=2001, seed=0)
    assert stats.iqm_ci(scores) != stats.iqm_ci(scores, 0.95, num_resamples=2000, seed=1)


def test_iqm_and_its_interval_average_in_float64():
    # float32(1/3) ten times averages back to itself in float64, not in float32; 20 scores keep
    # the middle 10.
    third = np.float32(1.0 / 3.0)
    assert np.full(10, third).mean() != third  # the float32 mean would be off
    assert stats.iqm(np.full(20, third)) == float(third)
    assert stats.iqm_ci(np.full(20, third)) == (float(third),) * 3


def test_iqm_of_one_score_is_that_score():
    assert stats.iqm(np.array([7.0])) == 7.0
    assert stats.iqm_ci(np.array([7.0])) == (7.0, 7.0, 7.0)


def test_iqm_and_iqm_ci_reject_empty_and_three_dimensional_scores():
    with pytest.raises(ValueError, match="^iqm of an empty array$"):
        stats.iqm(np.array([]))
    message = r"^scores must be \[seeds\] or \[tasks, seeds\], got shape \(1, 0\)$"
    with pytest.raises(ValueError, match=message):
        stats.iqm_ci(np.array([]))
    with pytest.raises(ValueError, match=r"got shape \(2, 2, 2\)"):
        stats.iqm_ci(np.ones((2, 2, 2)))


def test_bootstrap_ci_defaults_are_2000_resamples_and_seed_0():
    values = np.random.default_rng(6).normal(size=(40, 3))
    default = stats.bootstrap_ci(values)
    for explicit, same in [((2000, 0), True), ((2001, 0), False), ((2000, 1), False)]:
        other = stats.bootstrap_ci(values, 0.95, num_resamples=explicit[0], seed=explicit[1])
        assert all(np.array_equal(a, b) for a, b in zip(default, other)) == same, explicit


def test_bootstrap_ci_averages_in_float64():
    third = np.float32(1.0 / 3.0)
    assert np.full(20, third).sum() / np.float32(20) != third  # the float32 mean would be off
    mean, low, high = stats.bootstrap_ci(np.full(20, third))
    assert (mean, low, high) == (float(third),) * 3


def test_resample_counts_draw_each_row_of_items_with_replacement():
    counts = stats._resample_counts(np.random.default_rng(0), num_items=5, num_resamples=300)
    assert counts.shape == (300, 5) and counts.dtype == np.int64
    np.testing.assert_array_equal(counts.sum(1), np.full(300, 5))  # 5 draws per resample
    assert counts.min() == 0 and counts.max() > 1  # with replacement: some twice, some never
    # every item drawn 1 time per resample on average
    np.testing.assert_allclose(counts.mean(0), np.ones(5), atol=0.2)


@pytest.mark.parametrize("shape", [(0,), (0, 3), (2, 2, 2)])
def test_bootstrap_ci_rejects_no_seeds_and_three_dimensional_values(shape):
    message = r"^values must be \[seeds, points\] with seeds >= 1, got shape \("
    with pytest.raises(ValueError, match=message):
        stats.bootstrap_ci(np.ones(shape))



def test_bootstrap_ci_of_a_point_without_finite_seeds_is_nan_without_a_warning():
    values = np.array([[1.0, np.nan], [3.0, np.inf]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, low, high = stats.bootstrap_ci(values)
    assert mean[0] == 2.0 and np.isnan([mean[1], low[1], high[1]]).all()


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5, -0.1])
@pytest.mark.parametrize("interval", [stats.bootstrap_ci, stats.iqm_ci])
def test_confidence_must_lie_strictly_between_zero_and_one(interval, confidence):
    with pytest.raises(ValueError, match=rf"^confidence must be in \(0, 1\), got {confidence}$"):
        interval(np.ones(4), confidence=confidence)
