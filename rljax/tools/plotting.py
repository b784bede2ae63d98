"""Learning curves with bootstrap confidence bands over seeds, IQM statistics, and the lecture's
clip-objective figure. Figures are drawn on matplotlib's Agg canvas and never touch pyplot's state.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from rljax.runtime.atomic import atomic_write
from rljax.core.stats import bootstrap_ci, iqm, iqm_ci  # noqa: F401 - re-exported

# (label, env_steps [seeds, iters] or [iters], returns [seeds, iters])
Run = tuple[str, np.ndarray, np.ndarray]


# --------------------------------------------------------------------------- learning curves


def common_grid(
    env_steps: np.ndarray, values: np.ndarray, num_points: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Put every seed's curve on one env-steps grid.

    `env_steps`: [iters] (shared) or [seeds, iters]; `values`: [seeds, iters]. If all seeds
    share one grid it is returned unchanged. Otherwise the grid spans the range every seed
    covers (the latest first step to the earliest last step, as rl-baselines3-zoo truncates
    to the shortest run), so each point is backed by all seeds, with `num_points` (default:
    the longest seed's iteration count) evenly spaced points, each seed linearly
    interpolated. A NaN value stays NaN on the intervals next to it: a diverged stretch is
    never bridged. Returns (grid float[points], values float[seeds, points]).
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[None, :]
    steps = np.asarray(env_steps, dtype=np.float64)
    if steps.ndim == 1 and steps.shape[0] == values.shape[1]:
        steps = np.broadcast_to(steps, values.shape)
    if steps.shape != values.shape or values.shape[1] == 0:
        raise ValueError(
            f"env_steps {np.shape(env_steps)} and returns {values.shape} do not match: "
            "expected [iters] or [seeds, iters] steps for [seeds, iters] returns, iters >= 1"
        )
    if np.all(steps == steps[:1]):
        return steps[0].copy(), values
    start, stop = np.max(steps.min(axis=1)), np.min(steps.max(axis=1))
    if start > stop:
        raise ValueError(
            "the seeds' env-step ranges do not overlap "
            f"(latest start {start:g} > earliest end {stop:g})"
        )
    grid = np.linspace(start, stop, num_points or steps.shape[1])
    out = np.empty((values.shape[0], grid.size))
    for seed, (x, y) in enumerate(zip(steps, values)):
        order = np.argsort(x, kind="stable")
        out[seed] = np.interp(grid, x[order], y[order])
    return grid, out


def _new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, out_path: str | os.PathLike) -> Path:
    suffix = Path(out_path).suffix.lower().lstrip(".")
    fmt = suffix if suffix in ("png", "pdf", "svg", "jpg", "jpeg") else "png"
    return atomic_write(out_path, lambda file: figure.savefig(file, format=fmt))


def learning_curves(
    runs: Sequence[Run],
    out_path: str | os.PathLike,
    title: str | None = None,
    xlabel: str = "environment steps",
    ylabel: str = "mean episode return",
    confidence: float = 0.95,
    num_resamples: int = 1000,
    seed: int = 0,
) -> Path:
    """Write a figure of several runs: each run's mean over seeds and its bootstrap CI band.

    `runs`: (label, env_steps [seeds, iters] or [iters], returns [seeds, iters]) per run;
    seeds with different env-step grids are interpolated onto one (`common_grid`), and
    non-finite returns count as missing seeds at those points (`bootstrap_ci`). The legend
    gives each run's seed count and how many seeds had non-finite values. The file is written
    atomically; its format follows the suffix (.png by default). Returns the path written.
    """
    if not runs:
        raise ValueError("learning_curves needs at least one run")
    figure = _new_figure(7.0, 4.5)
    axes = figure.add_subplot()
    for label, env_steps, returns in runs:
        grid, values = common_grid(env_steps, returns)
        mean, low, high = bootstrap_ci(values, confidence, num_resamples, seed)
        num_seeds = values.shape[0]
        finite_seeds = np.isfinite(np.asarray(returns, float)).reshape(num_seeds, -1).all(axis=1)
        broken = int(num_seeds - finite_seeds.sum())
        note = f"{num_seeds} seed{'s' if num_seeds != 1 else ''}"
        if broken:
            note += f", {broken} with non-finite values"
        (line,) = axes.plot(grid, mean, linewidth=1.8, label=f"{label} ({note})")
        axes.fill_between(grid, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    if title:
        axes.set_title(title)
    axes.grid(True, alpha=0.3)
    axes.legend(
        loc="best", fontsize="small", title_fontsize="small",
        title=f"line: mean over seeds; band: {confidence:.0%} bootstrap CI",
    )
    axes.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4), useMathText=True)
    return _save(figure, out_path)


# --------------------------------------------------------------------------- the clip objective


def clip_objective(ratio: np.ndarray, advantage: float, epsilon: float = 0.2) -> np.ndarray:
    """L^CLIP(r) = min(r A, clip(r, 1 - eps, 1 + eps) A), elementwise over `ratio`.

    For A >= 0 this is A min(r, 1 + eps); for A < 0 it is A max(r, 1 - eps) (the notes'
    Appendix A, question 1).
    """
    ratio = np.asarray(ratio, dtype=np.float64)
    return np.minimum(ratio * advantage, np.clip(ratio, 1.0 - epsilon, 1.0 + epsilon) * advantage)


def clip_objective_figure(
    out_path: str | os.PathLike, epsilon: float = 0.2, advantage: float = 1.0
) -> Path:
    """Write the lecture's problem-set figure (Appendix A, question 3): L^CLIP against r.

    Two panels, A > 0 (left, A = +|advantage|) and A < 0 (right, A = -|advantage|). The
    unclipped r A is dashed, the region where the clip makes L flat (zero gradient) is shaded,
    r = 1 (the old policy, L = A) is the red dot, and 1 - eps and 1 + eps are marked.
    Returns the path written.
    """
    if not 0.0 < epsilon < 1.0:
        raise ValueError(f"epsilon must be in (0, 1), got {epsilon}")
    magnitude = abs(float(advantage))
    if magnitude == 0.0 or not math.isfinite(magnitude):
        raise ValueError(f"advantage must be a non-zero finite number, got {advantage}")
    low, high = 1.0 - epsilon, 1.0 + epsilon
    r_max = max(2.0, high + 0.5)
    ratio = np.linspace(0.0, r_max, 801)
    figure = _new_figure(9.0, 3.8)
    panels = figure.subplots(1, 2)
    for axes, sign in zip(panels, (1.0, -1.0)):
        a = sign * magnitude
        objective = clip_objective(ratio, a, epsilon)
        axes.plot(
            ratio, ratio * a, linestyle="--", color="0.6", linewidth=1.0, label=r"$rA$ (unclipped)"
        )
        axes.plot(ratio, objective, color="tab:blue", linewidth=2.2, label=r"$L^{CLIP}$")
        flat = (high, r_max) if sign > 0 else (0.0, low)
        axes.axvspan(
            *flat, color="tab:orange", alpha=0.15, linewidth=0, label="clipped: flat, zero gradient"
        )
        for edge in (low, high):
            axes.axvline(edge, color="0.35", linestyle=":", linewidth=1.0)
        axes.axhline(0.0, color="0.8", linewidth=0.8)
        axes.plot(
            [1.0], [a], "o", color="red", markersize=7, zorder=5, label=r"$r = 1$ (old policy)"
        )
        axes.set_xlim(0.0, r_max)
        axes.set_xticks([0.0, low, 1.0, high, r_max])
        axes.set_xticklabels(
            [
                "0",
                rf"$1-\epsilon$" + f"\n{low:g}",
                "1",
                rf"$1+\epsilon$" + f"\n{high:g}",
                f"{r_max:g}",
            ]
        )
        axes.set_xlabel(r"probability ratio $r = \pi_\theta(a|s)\,/\,\pi_{\theta_k}(a|s)$")
        axes.set_ylabel(r"$L^{CLIP}$")
        axes.set_title(("A > 0" if sign > 0 else "A < 0") + f"  (A = {a:g})")
        axes.grid(True, alpha=0.25)
        axes.legend(loc="upper left" if sign > 0 else "upper right", fontsize="x-small")
    figure.suptitle(
        r"$L^{CLIP} = \min(rA,\ \mathrm{clip}(r, 1-\epsilon, 1+\epsilon)\,A)$, "
        rf"$\epsilon = {epsilon:g}$"
    )
    return _save(figure, out_path)


__all__ = [
    "bootstrap_ci",
    "iqm",
    "iqm_ci",
    "common_grid",
    "learning_curves",
    "clip_objective",
    "clip_objective_figure",
]
