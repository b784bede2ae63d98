"""Statistics and machine facts for benchmark reports (IQM, bootstrap CIs, CPU, versions)."""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any, Callable

import numpy as np


def iqm(values: Any) -> float:
    """Interquartile mean: mean of the values between the 25th and 75th percentile ranks."""
    ordered = np.sort(np.asarray(values, np.float64).ravel())
    cut = len(ordered) // 4
    middle = ordered[cut : len(ordered) - cut] if len(ordered) > 2 * cut else ordered
    return float(middle.mean())


def bootstrap_ci(
    values: Any, statistic: Callable[[np.ndarray], float] = np.mean, resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """95% percentile-bootstrap interval of `statistic` over resampled `values`."""
    data = np.asarray(values, np.float64).ravel()
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(data), size=(resamples, len(data)))
    stats = np.array([statistic(data[row]) for row in draws])
    low, high = np.percentile(stats, [2.5, 97.5])
    return float(low), float(high)


def summary(values: Any) -> dict[str, Any]:
    """mean, min, max, IQM, and bootstrap 95% CIs of the mean and the IQM."""
    data = np.asarray(values, np.float64).ravel()
    return {
        "mean": float(data.mean()),
        "min": float(data.min()),
        "max": float(data.max()),
        "iqm": iqm(data),
        "mean_ci95": bootstrap_ci(data, np.mean),
        "iqm_ci95": bootstrap_ci(data, iqm),
        "values": data.tolist(),
    }


def machine() -> dict[str, Any]:
    """CPU model, core count, load average, platform and library versions."""
    import jax
    import jaxlib

    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu_model": model,
        "cpu_cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
