"""Summaries over seeds: bootstrap confidence intervals and the interquartile mean (numpy).

IQM and its stratified bootstrap follow rliable (Agarwal et al., 2021): the IQM is the mean of
the middle 50% of scores (scipy's `trim_mean(x, 0.25)`: floor(n/4) scores cut at each end), and
the bootstrap resamples seeds with replacement within each task.
"""

from __future__ import annotations

import warnings

import numpy as np


def _resample_counts(
    rng: np.random.Generator, num_items: int, num_resamples: int
) -> np.ndarray:
    """int[num_resamples, num_items]: how often each item is drawn, resampling with replacement."""
    draws = rng.integers(0, num_items, size=(num_resamples, num_items))
    counts = np.zeros((num_resamples, num_items), np.int64)
    np.add.at(counts, (np.arange(num_resamples)[:, None], draws), 1)
    return counts


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def bootstrap_ci(
    values: np.ndarray,
    confidence: float = 0.95,
    num_resamples: int = 2000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds and its percentile-bootstrap confidence interval, point by point.

    `values`: float[seeds, points] (a 1-D array is one point per seed). Each resample draws
    `seeds` seeds with replacement (the same draw for every point, so a band is a band of
    curves) and takes their mean; the interval is the (1-c)/2 and (1+c)/2 quantiles of those
    means. Non-finite entries count as missing: a point's mean is over its finite seeds, and a
    point with none is NaN. One seed gives low == mean == high.
    Returns (mean, low, high), each float[points] (scalars for 1-D input). Seeded: the same
    `seed` gives the same interval.
    """
    _check_confidence(confidence)
    values = np.asarray(values, dtype=np.float64)
    scalar = values.ndim == 1
    if scalar:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] == 0:
        raise ValueError(
            f"values must be [seeds, points] with seeds >= 1, got shape {values.shape}"
        )
    finite = np.isfinite(values)
    filled = np.where(finite, values, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = filled.sum(0) / finite.sum(0)
        counts = _resample_counts(np.random.default_rng(seed), values.shape[0], num_resamples)
        # A resample's mean over its finite draws: [resamples, points].
        resampled = (counts @ filled) / (counts @ finite)
    # A resample that drew only missing seeds at a point says nothing about that point.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        low, high = np.nanquantile(
            resampled, [(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0], axis=0
        )
    if scalar:
        return mean[0], low[0], high[0]
    return mean, low, high


def iqm(values: np.ndarray) -> float:
    """Interquartile mean of all entries: rliable's `scipy.stats.trim_mean(x, 0.25, axis=None)`.

    Sort the n values, drop floor(n/4) from each end, average the rest (no fractional
    weights). For n < 4 nothing is dropped. NaN entries propagate (the result is NaN).
    """
    flat = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if flat.size == 0:
        raise ValueError("iqm of an empty array")
    cut = flat.size // 4
    return float(flat[cut : flat.size - cut].mean())


def iqm_ci(
    scores: np.ndarray,
    confidence: float = 0.95,
    num_resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM of `scores` and its stratified-bootstrap percentile interval (rliable's method).

    `scores`: float[seeds] (one task) or float[tasks, seeds]. A resample draws, within each
    task separately, `seeds` seeds with replacement, and takes the IQM of the whole resampled
    [tasks, seeds] array. Returns (iqm, low, high). Seeded.
    """
    _check_confidence(confidence)
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim == 1:
        scores = scores[None, :]
    if scores.ndim != 2 or scores.size == 0:
        raise ValueError(f"scores must be [seeds] or [tasks, seeds], got shape {scores.shape}")
    num_tasks, num_seeds = scores.shape
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, num_seeds, size=(num_resamples, num_tasks, num_seeds))
    resampled = scores[np.arange(num_tasks)[None, :, None], draws].reshape(num_resamples, -1)
    resampled.sort(axis=1)
    cut = resampled.shape[1] // 4
    estimates = resampled[:, cut : resampled.shape[1] - cut].mean(axis=1)
    low, high = np.quantile(estimates, [(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0])
    return iqm(scores), float(low), float(high)
