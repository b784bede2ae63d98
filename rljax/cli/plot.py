"""`rljax plot FOLDER...`: learning curves of runs; `rljax plot-objective`: the lecture's figure
of L^CLIP against the probability ratio.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rljax.cli.options import UsageError, options_only, parse, positional_class
from rljax.cli.run_folder import read_metrics_csv


def learning_curve(metrics: dict[str, Any]) -> tuple[Any, Any]:
    """(env_steps, returns), float[seeds, iterations'], of a run's metrics as a learning curve
    shows them: from the first iteration by which every seed has finished an episode (before
    that, `episode_return` is a placeholder 0, which on Pendulum would read as the best possible
    score), with NaN after a seed diverged. iterations' is 0 if no such iteration exists."""
    import numpy as np

    returns = np.array(metrics["episode_return"], dtype=np.float64, ndmin=2)
    steps = np.broadcast_to(np.asarray(metrics["env_steps"], dtype=np.float64), returns.shape)
    if "diverged" in metrics:
        returns[np.asarray(metrics["diverged"]).reshape(returns.shape) > 0] = np.nan
    first = 0
    if "episode_length" in metrics:
        # a finished episode lasts at least one step, and the metric keeps its last value
        started = np.all(np.asarray(metrics["episode_length"]).reshape(returns.shape) > 0, axis=0)
        first = int(np.argmax(started)) if started.any() else returns.shape[1]
    return steps[:, first:].copy(), returns[:, first:]


def command_plot(args: list[str]) -> int:
    """`rljax plot FOLDER... [--out curves.png]`: the runs' learning curves in one figure; the exit status."""
    from rljax.tools import plotting

    values = parse(
        positional_class("Plot", "runs", {
            "out": (str, "curves.png", "figure to write (refuses to overwrite without --overwrite)"),
            "title": (str, "", "figure title (default: the environment)"),
            "overwrite": (bool, False, "replace an existing file"),
        }, many=True),
        args, "rljax plot",
    )
    if not values.runs:
        raise UsageError("rljax plot: name at least one run folder")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    runs, envs = [], []
    for folder in values.runs:
        path = Path(folder)
        if not (path / "metrics.csv").is_file() or not (path / "config.json").is_file():
            raise UsageError(f"{path} is not a finished rljax run folder (no metrics.csv)")
        info = json.loads((path / "config.json").read_text())
        metrics = read_metrics_csv(path / "metrics.csv")
        env_steps, returns = learning_curve(metrics)
        if returns.shape[1] == 0:
            raise UsageError(f"rljax plot: {path}: no episode ended in every seed during "
                             "training; nothing to plot")
        runs.append((f"{info['algo']} ({path.name})", env_steps, returns))
        envs.append(info["config"]["env_id"])
    title = values.title or ", ".join(sorted(set(envs)))
    plotting.learning_curves(runs, out, title=title)
    print(f"{out}: {len(runs)} run(s)")
    return 0


def command_plot_objective(args: list[str]) -> int:
    """`rljax plot-objective [--epsilon 0.2]`: the figure of L^CLIP against r; the exit status."""
    from rljax.tools import plotting

    values = parse(
        options_only("PlotObjective", {
            "out": (str, "clip.png", "figure to write"),
            "epsilon": (float, 0.2, "clip epsilon, in (0, 1)"),
            "overwrite": (bool, False, "replace an existing file"),
        }),
        args, "rljax plot-objective",
    )
    if not 0 < values.epsilon < 1:
        raise UsageError("rljax plot-objective: --epsilon must be in (0, 1)")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    plotting.clip_objective_figure(out, epsilon=values.epsilon)
    print(f"{out}: L^CLIP against r for A > 0 and A < 0, epsilon {values.epsilon}")
    return 0
