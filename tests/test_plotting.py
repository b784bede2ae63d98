"""Bootstrap and IQM statistics against hand-checked values; the figures are written, atomically."""

from __future__ import annotations

import os

import matplotlib
import numpy as np
import pytest
from PIL import Image

from rljax.tools import plotting
from rljax.runtime.atomic import atomic_write


# --------------------------------------------------------------------------- bootstrap_ci


def test_bootstrap_ci_of_two_seeds_spans_their_resample_means():
    # Resampling two seeds {1, 3} gives means 1, 2, 3 with probabilities 1/4, 1/2, 1/4.
    mean, low, high = plotting.bootstrap_ci(np.array([1.0, 3.0]), confidence=0.95)
    assert (mean, low, high) == (2.0, 1.0, 3.0)
    # The central 40% lies inside the mass at 2.
    assert plotting.bootstrap_ci(np.array([1.0, 3.0]), confidence=0.4) == (2.0, 2.0, 2.0)


def test_bootstrap_ci_of_identical_seeds_is_a_point():
    mean, low, high = plotting.bootstrap_ci(np.full((5, 3), 7.0))
    np.testing.assert_array_equal(mean, [7.0] * 3)
    np.testing.assert_array_equal(low, mean)
    np.testing.assert_array_equal(high, mean)


def test_bootstrap_ci_width_matches_the_normal_approximation():
    # The mean of n = 400 samples has standard error s / 20: a 95% CI about 2 * 1.96 s / 20 wide.
    values = np.random.default_rng(1).standard_normal((400, 1))
    mean, low, high = plotting.bootstrap_ci(values, num_resamples=4000)
    assert low[0] < mean[0] < high[0]
    assert high[0] - low[0] == pytest.approx(2 * 1.96 * values.std() / 20, rel=0.1)


def test_bootstrap_ci_is_seeded_and_shaped_per_point():
    values = np.random.default_rng(0).standard_normal((6, 11))
    first = plotting.bootstrap_ci(values, seed=3)
    again = plotting.bootstrap_ci(values, seed=3)
    other = plotting.bootstrap_ci(values, seed=4)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
        assert a.shape == (11,)
    assert not np.array_equal(first[1], other[1])
    np.testing.assert_allclose(first[0], values.mean(0))


def test_bootstrap_ci_treats_nonfinite_seeds_as_missing():
    values = np.array([[1.0, 1.0, np.nan], [3.0, np.nan, np.nan]])
    mean, low, high = plotting.bootstrap_ci(values)
    np.testing.assert_array_equal(mean[:2], [2.0, 1.0])
    assert (low[1], high[1]) == (1.0, 1.0)
    assert np.isnan([mean[2], low[2], high[2]]).all()


def test_bootstrap_ci_rejects_a_confidence_outside_zero_one():
    with pytest.raises(ValueError, match="confidence"):
        plotting.bootstrap_ci(np.ones((2, 2)), confidence=95)


# --------------------------------------------------------------------------- iqm


@pytest.mark.parametrize(
    "values, expected",
    [
        (np.arange(8.0), 3.5),  # drop 2 from each end: mean(2, 3, 4, 5)
        (np.arange(10.0), 4.5),  # drop floor(10/4) = 2 from each end: mean(2..7)
        ([1.0, 2.0, 3.0, 100.0], 2.5),  # the outlier goes
        ([5.0, -1.0, 2.0], 2.0),  # n < 4: nothing dropped
        ([[9.0, 0.0], [1.0, 1.0]], 1.0),  # all entries of a [tasks, seeds] array together
    ],
)
def test_iqm_is_the_mean_of_the_middle_half(values, expected):
    assert plotting.iqm(values) == pytest.approx(expected)


def test_iqm_agrees_with_scipy_trim_mean_as_rliable_uses_it():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    for n in (4, 5, 7, 10, 13, 33):
        values = rng.standard_normal((n,))
        assert plotting.iqm(values) == pytest.approx(stats.trim_mean(values, 0.25, axis=None))


def test_iqm_ci_resamples_within_each_task():
    # Task A scores 0 on every seed, task B 10: a stratified resample always holds four 0s and
    # four 10s, so the interval collapses to the IQM 5 (an unstratified one would not).
    scores = np.array([[0.0] * 4, [10.0] * 4])
    assert plotting.iqm_ci(scores) == (5.0, 5.0, 5.0)


def test_iqm_ci_brackets_the_estimate_and_is_seeded():
    scores = np.random.default_rng(2).normal(100.0, 20.0, size=(10,))
    estimate, low, high = plotting.iqm_ci(scores, seed=1)
    assert estimate == plotting.iqm(scores)
    assert low < estimate < high
    assert plotting.iqm_ci(scores, seed=1) == (estimate, low, high)


# --------------------------------------------------------------------------- curves


def test_common_grid_keeps_a_shared_grid():
    steps = np.array([10, 20, 30])
    grid, values = plotting.common_grid(np.stack([steps, steps]), np.ones((2, 3)))
    np.testing.assert_array_equal(grid, steps)
    assert values.shape == (2, 3)


def test_common_grid_interpolates_onto_the_range_all_seeds_cover():
    steps = np.array([[0.0, 10.0, 20.0], [5.0, 15.0, 25.0]])
    returns = np.array([[0.0, 10.0, 20.0], [0.0, 10.0, 20.0]])
    grid, values = plotting.common_grid(steps, returns)
    np.testing.assert_allclose(grid, [5.0, 12.5, 20.0])
    np.testing.assert_allclose(values, [[5.0, 12.5, 20.0], [0.0, 7.5, 15.0]])


def test_common_grid_never_bridges_a_nan():
    steps = np.array([[0.0, 10.0, 20.0, 30.0], [0.0, 9.0, 21.0, 30.0]])
    returns = np.array([[1.0, np.nan, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    grid, values = plotting.common_grid(steps, returns, num_points=4)
    assert np.isnan(values[0, 1]) and np.isfinite(values[0, [0, 3]]).all()


def _png_size(path) -> tuple[int, int]:
    with open(path, "rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as image:
        return image.size


def test_learning_curves_writes_a_png_without_touching_global_matplotlib_state(tmp_path):
    backend, rc = matplotlib.get_backend(), dict(matplotlib.rcParams)
    rng = np.random.default_rng(0)
    steps = np.arange(1, 21) * 1000
    uneven = np.stack([steps, steps * 1.1, steps * 0.9])
    diverged = rng.normal(size=(3, 20))
    diverged[1, 10:] = np.nan
    out = plotting.learning_curves(
        [("ppo", steps, rng.normal(size=(4, 20))), ("reinforce", uneven, diverged)],
        tmp_path / "figures" / "curves.png",
        title="test",
        num_resamples=200,
    )
    assert out == tmp_path / "figures" / "curves.png"
    assert _png_size(out) == (700, 450)
    assert os.listdir(tmp_path / "figures") == ["curves.png"]  # no temporary file left
    assert matplotlib.get_backend() == backend
    assert dict(matplotlib.rcParams) == rc


def test_learning_curves_rejects_mismatched_shapes(tmp_path):
    with pytest.raises(ValueError, match="env_steps"):
        plotting.learning_curves([("x", np.arange(3), np.ones((2, 4)))], tmp_path / "c.png")


def test_atomic_write_leaves_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "old.png"
    target.write_bytes(b"old")

    def broken(file):
        file.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["old.png"]


# --------------------------------------------------------------------------- the clip objective


@pytest.mark.parametrize(
    "ratio, advantage, expected",
    [
        (0.5, 1.0, 0.5),  # A > 0, r below 1 - eps: unclipped
        (1.0, 1.0, 1.0),
        (1.5, 1.0, 1.2),  # A > 0, r above 1 + eps: flat at (1 + eps) A
        (0.5, -1.0, -0.8),  # A < 0, r below 1 - eps: flat at (1 - eps) A
        (1.5, -1.0, -1.5),  # A < 0, r above 1 + eps: unclipped (the min keeps the worse)
        (1.1, -2.0, -2.2),
    ],
)
def test_clip_objective_by_hand(ratio, advantage, expected):
    assert plotting.clip_objective(ratio, advantage, 0.2) == pytest.approx(expected)


def test_clip_objective_figure_has_two_panels_and_the_red_dot(tmp_path):
    out = plotting.clip_objective_figure(tmp_path / "clip.png", epsilon=0.2)
    assert _png_size(out) == (900, 380)
    pixels = np.asarray(Image.open(out).convert("RGB")).astype(int)
    red = (pixels[..., 0] > 200) & (pixels[..., 1] < 60) & (pixels[..., 2] < 60)
    columns = np.nonzero(red.any(axis=0))[0]
    # One red dot in each panel: red pixels in both halves of the figure.
    assert (columns < 450).any() and (columns > 450).any()


def test_clip_objective_figure_rejects_a_bad_epsilon(tmp_path):
    with pytest.raises(ValueError, match="epsilon"):
        plotting.clip_objective_figure(tmp_path / "clip.png", epsilon=1.5)


def test_learning_curves_accepts_a_single_seed_as_one_dimensional_arrays(tmp_path):
    steps = np.arange(1, 11) * 100
    out = plotting.learning_curves([("one seed", steps, np.linspace(0, 1, 10))], tmp_path / "c.png")
    assert _png_size(out) == (700, 450)
