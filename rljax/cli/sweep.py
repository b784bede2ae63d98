"""`rljax sweep ALGO --grid FIELD=V1,V2`: seeds x a hyperparameter grid into a folder of
per-point metrics, a summary table and curves.
"""

from __future__ import annotations

import dataclasses
import shutil

from rljax.cli.options import (UsageError, flag_type, log_backends, options_class, parse, split_options,
                               take_algorithm)
from rljax.cli.plot import learning_curve
from rljax.cli.run_folder import prepare_run_folder, write_json, write_metrics_csv
from rljax.tools.machine import machine_info


def command_sweep(args: list[str]) -> int:
    """`rljax sweep ALGO --grid FIELD=V1,V2 ...`: a folder of metrics_I.csv per grid point, a
    summary table and curves; the exit status."""
    import jax
    import numpy as np

    from rljax.tools import plotting
    from rljax.runtime import sweep as sweep_lib

    algo_name, algo, rest = take_algorithm(args, "sweep")
    grid_args, rest = _take_grid(rest)
    values = parse(options_class(algo_name, algo.Config), rest, f"rljax sweep {algo_name}")
    options, config = split_options(values, algo, rest)
    for name in ("seeds", "eval_episodes"):
        if getattr(options, name) < 1:
            raise UsageError(f"rljax sweep: --{name.replace('_', '-')} must be a positive integer")
    grid = {}
    for text in grid_args:
        name, _, listed = text.partition("=")
        if not listed:
            raise UsageError(f"rljax sweep: --grid expects FIELD=V1,V2,..., got {text!r}")
        names = {f.name: f for f in dataclasses.fields(algo.Config)}
        if name not in names:
            raise UsageError(f"rljax sweep: --grid field {name!r} is not a {algo_name} Config field")
        kind = flag_type(names[name].default)
        try:
            grid[name] = [kind(v) if kind is not bool else v.lower() in ("1", "true") for v in listed.split(",")]
        except ValueError:
            raise UsageError(f"rljax sweep: --grid {name} values must be {kind.__name__}") from None
    backends = log_backends(options.log, f"rljax sweep {algo_name}")
    folder = prepare_run_folder(options.out, f"sweep-{algo_name}", config.env_id, options.overwrite)
    try:
        result = sweep_lib.sweep(algo, jax.random.key(options.seed), config, num_seeds=options.seeds,
                                 grid=grid, num_eval_episodes=options.eval_episodes)
    except (ValueError, MemoryError) as error:
        shutil.rmtree(folder)
        raise UsageError(f"rljax sweep: {error}") from None
    from rljax.core.config import to_dict

    write_json(folder / "config.json", {"algo": algo_name, "config": to_dict(config), "grid": grid,
                                        "seeds": options.seeds, "seed": options.seed,
                                        "eval_episodes": options.eval_episodes,
                                        "tuned": options.tuned})
    # per-member metrics: one csv per grid point, a row per iteration per seed
    runs = []
    for i, _ in enumerate(result["summary"]):
        point = {k: result["grid"][k][i] for k in result["grid"]}
        label = ",".join(f"{k}={v}" for k, v in point.items()) or "default"
        metrics = {k: v[i] for k, v in result["metrics"].items()}
        write_metrics_csv(folder / f"metrics_{i}.csv", metrics)
        env_steps, returns = learning_curve(metrics)
        if returns.shape[1] == 0:  # no finished episode in some seed: the raw metric, marked
            env_steps = np.asarray(metrics["env_steps"], float)
            returns = np.where(np.asarray(metrics["episode_length"]) > 0,
                               np.asarray(metrics["episode_return"], float), np.nan)
        runs.append((label, env_steps, returns))
        if backends:
            _log_point(backends, folder, i, label, {**to_dict(config), **point}, metrics,
                       result["eval_returns"][i].mean(axis=-1))
    table = sweep_lib.format_summary(result)
    write_json(folder / "summary.json", {"summary": result["summary"], "timing": result["timing"],
                                         "machine": machine_info()})
    (folder / "summary.md").write_text(table + "\n")
    plotting.learning_curves(runs, folder / "curves.png", title=f"{algo_name} {config.env_id}")
    print(table)
    print(f"written to {folder}")
    return 0


def _log_point(backends: tuple[str, ...], folder, index: int, label: str, config: dict,
               metrics: dict, per_seed) -> None:
    """One grid point's metrics [S, iterations] and greedy returns float[S] to the trackers:
    tags `LABEL/seed_s/metric` and `LABEL/mean/metric` (LABEL names the grid values) in
    tensorboard/point_INDEX, and a W&B run named LABEL in the sweep folder's group."""
    import numpy as np

    from rljax.tools import tracking

    logger = tracking.open_logger(backends, folder, config, name=label, group=folder.name,
                                  subdir=f"point_{index}")
    try:
        tracking.log_metrics(logger, metrics, prefix=f"{label}/")
        steps = np.asarray(metrics["env_steps"][0], float)  # NaN past a shorter point's end
        last = steps[np.isfinite(steps)][-1]
        tracking.log_evaluation(logger, per_seed, int(last), prefix=f"{label}/")
    finally:
        logger.close()


def _take_grid(args: list[str]) -> tuple[list[str], list[str]]:
    grid, rest, i = [], [], 0
    while i < len(args):
        if args[i] == "--grid":
            if i + 1 >= len(args):
                raise UsageError("rljax sweep: --grid needs FIELD=V1,V2,...")
            grid.append(args[i + 1])
            i += 2
        elif args[i].startswith("--grid="):
            grid.append(args[i][len("--grid="):])
            i += 1
        else:
            rest.append(args[i])
            i += 1
    return grid, rest
