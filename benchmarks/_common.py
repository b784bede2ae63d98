"""Small pieces every benchmark shares: robust statistics, provenance, timing, JSON output."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from rljax import stats
from rljax import machine
from rljax.machine import machine_info as rljax_machine_info

RESULTS_DIR = Path(__file__).resolve().parent.parent / "results"


def iqm(values: np.ndarray) -> float:
    """Interquartile mean of all entries (rljax.stats.iqm, rliable's definition)."""
    return stats.iqm(values)


def bootstrap_band(
    curves: np.ndarray, num_resamples: int = 2_000, confidence: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise bootstrap CI of the mean over axis 0 of `curves` [runs, points]."""
    _, low, high = stats.bootstrap_ci(curves, confidence, num_resamples, seed)
    return low, high


def summarize(values: np.ndarray) -> dict[str, Any]:
    """Mean, min, max, IQM and bootstrap 95% CIs of the mean and the IQM of per-run scores."""
    values = np.asarray(values, dtype=np.float64).ravel()
    _, mean_low, mean_high = stats.bootstrap_ci(values, num_resamples=10_000)
    score, iqm_low, iqm_high = stats.iqm_ci(values, num_resamples=10_000)
    return {
        "mean": float(values.mean()),
        "min": float(values.min()),
        "max": float(values.max()),
        "iqm": score,
        "mean_ci95": (float(mean_low), float(mean_high)),
        "iqm_ci95": (iqm_low, iqm_high),
        "per_run": values.tolist(),
    }


machine_info = rljax_machine_info

PUREJAXRL_REPOSITORY = "github.com/luchris429/purejaxrl"
"""The peer the PPO and DQN benchmarks load from a local checkout (recorded by its commit)."""


def provenance(purejaxrl: str | None = None) -> dict[str, Any]:
    """The results file's provenance block (rljax.machine.provenance), taken before the work.

    `purejaxrl`: the checkout path given on the command line, if any; it is recorded as
    PureJaxRL's repository and commit, never as the path. Call `finish(block)` after the work.
    """
    peers = {} if purejaxrl is None else {"purejaxrl": (purejaxrl, PUREJAXRL_REPOSITORY)}
    return machine.provenance(peers=peers)


finish = machine.finish


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """(fn(), wall seconds) with every output array ready."""
    import jax

    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - start


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write `payload` as indented JSON, creating the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
