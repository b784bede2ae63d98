"""Summaries over seeds: the interquartile mean and bootstrap confidence intervals (numpy).

IQM and its stratified bootstrap follow rliable (Agarwal et al., 2021): the IQM is the mean of
the middle 50% of scores (scipy's `trim_mean(x, 0.25)`: floor(n/4) scores cut at each end), and
the bootstrap resamples seeds with replacement within each task.
"""

from __future__ import annotations

import numpy as np


def iqm(scores: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along `axis`: sort, drop floor(n/4) at each end, average the rest."""
    scores = np.sort(np.asarray(scores, dtype=float), axis=axis)
    n = scores.shape[axis]
    cut = int(np.floor(0.25 * n))
    kept = np.take(scores, np.arange(cut, n - cut), axis=axis)
    return kept.mean(axis=axis)


def iqm_confidence_interval(
    scores: np.ndarray, confidence: float = 0.95, num_resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile CI of the IQM by stratified bootstrap over seeds.

    `scores` is [seeds] (one task) or [tasks, seeds]: seeds are resampled with replacement
    within each task, and the IQM is taken over all resampled scores together.
    """
    scores = np.asarray(scores, dtype=float)
    if scores.ndim == 1:
        scores = scores[None]
    rng = np.random.default_rng(seed)
    num_tasks, num_seeds = scores.shape
    picks = rng.integers(0, num_seeds, size=(num_resamples, num_tasks, num_seeds))
    resampled = scores[np.arange(num_tasks)[None, :, None], picks]
    values = iqm(resampled.reshape(num_resamples, -1), axis=-1)
    alpha = (1 - confidence) / 2
    return float(np.quantile(values, alpha)), float(np.quantile(values, 1 - alpha))


def mean_confidence_band(
    values: np.ndarray, confidence: float = 0.95, num_resamples: int = 1000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) over seeds for values [seeds, points], percentile bootstrap of the mean.

    NaNs (e.g. diverged seeds) are ignored point by point.
    """
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    num_seeds = values.shape[0]
    picks = rng.integers(0, num_seeds, size=(num_resamples, num_seeds))
    with np.errstate(all="ignore"), _quiet_nan_warnings():
        means = np.nanmean(values[picks], axis=1)
        alpha = (1 - confidence) / 2
        return (
            np.nanmean(values, axis=0),
            np.nanquantile(means, alpha, axis=0),
            np.nanquantile(means, 1 - alpha, axis=0),
        )


class _quiet_nan_warnings:
    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._catch.__exit__(*exc)
