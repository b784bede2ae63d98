"""Seeds x hyperparameter grids as one program per static combination, sharded over devices.

The grid's leaf fields (learning rates, clip epsilon, ...) are stacked into the Config's leaves
and vmapped together with the seeds; the flattened member axis is sharded over the devices,
padded when the member count does not divide them (`rljax.runtime.engine.run_members`). Static
fields (num_envs, network sizes) change the program: each of their combinations is its own
program. Under `jax.distributed.initialize()` the same code spans every host's devices and the
results are gathered on every process.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from types import ModuleType
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rljax.core import config as config_lib
from rljax.core import stats
from rljax.runtime import engine


def split_grid(config: Any, grid: dict[str, Sequence[Any]] | None) -> tuple[dict, dict]:
    """(static part, leaf part) of `grid`; ValueError names unknown fields and empty lists."""
    grid = dict(grid or {})
    names = {f.name for f in dataclasses.fields(config)}
    for name, values in grid.items():
        if name not in names:
            raise ValueError(
                f"grid field {name!r} is not a {type(config).__name__} field; fields are "
                + ", ".join(sorted(names))
            )
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
            raise ValueError(f"grid[{name!r}] must be a non-empty list of values, got {values!r}")
    static = {k: list(v) for k, v in grid.items() if k in config.static_fields}
    leaves = {k: list(v) for k, v in grid.items() if k not in config.static_fields}
    return static, leaves


def grid_points(config: Any, grid: dict[str, Sequence[Any]]) -> list[Any]:
    """The cartesian product of `grid` applied to `config` (each point validated)."""
    names = list(grid)
    return [
        dataclasses.replace(config, **dict(zip(names, values)))
        for values in itertools.product(*(grid[n] for n in names))
    ] or [config]


def stack_single_program(config: Any, grid: dict[str, Sequence[Any]]) -> Any:
    """One stacked Config [P] for a grid of leaf fields; a static field raises ValueError."""
    static, _ = split_grid(config, grid)
    if static:
        raise ValueError(
            f"static field(s) {', '.join(static)} fix the program's shapes or code paths and "
            "cannot be vmapped in a single program; sweep.sweep runs one program per value"
        )
    return config_lib.stack(grid_points(config, grid))


def member_bytes(algo: ModuleType, config: Any, num_eval_episodes: int) -> int:
    """Bytes one member's outputs (final state, metrics, eval returns) occupy.

    Traced once per (algorithm, config structure, episode count) and process: the shapes do not
    depend on the leaf values.
    """
    key = (algo.__name__, jax.tree.structure(config), num_eval_episodes)
    if key not in _MEMBER_BYTES:
        _MEMBER_BYTES[key] = _member_bytes(algo, config, num_eval_episodes)
    return _MEMBER_BYTES[key]


_MEMBER_BYTES: dict[tuple, int] = {}


def _member_bytes(algo: ModuleType, config: Any, num_eval_episodes: int) -> int:
    shapes = jax.eval_shape(
        lambda key: engine.train_and_evaluate(algo, key, config, num_eval_episodes),
        jax.random.key(0),
    )
    return sum(
        int(np.prod(leaf.shape)) * (8 if jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key) else np.dtype(leaf.dtype).itemsize)
        for leaf in jax.tree.leaves(shapes)
    )


def available_bytes(devices: Sequence[Any]) -> int:
    """Memory the sweep may use: the accelerators' limits, or the host's available RAM."""
    limits = []
    for device in devices:
        try:
            memory = device.memory_stats() or {}
        except Exception:
            memory = {}
        if "bytes_limit" in memory:
            limits.append(memory["bytes_limit"] - memory.get("bytes_in_use", 0))
    if limits:
        return int(sum(limits))
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))


# The carry of a scan is held twice (input and output buffers) and each iteration's
# temporaries (rollout batch, gradients) are of the same order: budget 4x the outputs.
MEMORY_FACTOR = 4


def check_memory(algo: ModuleType, config: Any, num_members: int, num_eval_episodes: int,
                 devices: Sequence[Any]) -> int:
    """Raise MemoryError before compiling if `num_members` would not fit; returns bytes needed."""
    per_member = member_bytes(algo, config, num_eval_episodes) * MEMORY_FACTOR
    needed = per_member * num_members
    available = available_bytes(devices)
    if needed > available:
        fit = max(available // max(per_member, 1), 0)
        raise MemoryError(
            f"a sweep of {num_members} members needs about {needed / 2**30:.2f} GiB but "
            f"{available / 2**30:.2f} GiB is available: at most {fit} members would fit"
        )
    return needed


def sweep(
    algo: ModuleType,
    key: jax.Array,
    config: Any,
    num_seeds: int = 8,
    grid: dict[str, Sequence[Any]] | None = None,
    num_eval_episodes: int = 100,
    devices: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Train `num_seeds` seeds at every point of `grid` and evaluate each member greedily.

    Returns a dict with named axes:
      "axes": ("grid_point", "seed", ...), "grid": {field: values [P]},
      "metrics": {name: [P, S, iterations]}, "eval_returns": [P, S, episodes],
      "state": final states [P, S, ...] (one program: a list per static combination),
      "summary": a row per grid point (IQM and stratified-bootstrap 95% CI of the seeds'
      mean evaluation returns, diverged count), "timing": compile and run seconds.
    Every grid point uses the same `num_seeds` seed keys (common random numbers).
    """
    if not isinstance(num_seeds, int) or num_seeds < 1:
        raise ValueError(f"num_seeds must be a positive integer, got {num_seeds!r}")
    devices = list(devices or jax.devices())
    static_grid, leaf_grid = split_grid(config, grid)
    seed_keys = jax.random.split(key, num_seeds)
    groups = []
    for static_config in grid_points(config, static_grid):
        points = grid_points(static_config, leaf_grid)
        stacked = config_lib.stack(points)
        configs = jax.tree.map(lambda x: np.repeat(np.asarray(x), num_seeds, axis=0), stacked)
        keys = jnp.tile(seed_keys, (len(points),))
        check_memory(algo, static_config, len(points) * num_seeds, num_eval_episodes, devices)
        states, metrics, returns, timing = engine.run_members(algo, keys, configs,
                                                              num_eval_episodes, devices)
        unflatten = lambda x: x.reshape(len(points), num_seeds, *x.shape[1:])  # noqa: E731
        groups.append(
            {
                "points": points,
                "state": jax.tree.map(unflatten, states),
                "metrics": {k: unflatten(np.asarray(v)) for k, v in metrics.items()},
                "eval_returns": unflatten(np.asarray(returns)),
                "timing": timing,
            }
        )
    return _assemble(config, static_grid, leaf_grid, groups, num_seeds)


def _assemble(config, static_grid, leaf_grid, groups, num_seeds) -> dict[str, Any]:
    fields = list(static_grid) + list(leaf_grid)
    points = [p for g in groups for p in g["points"]]
    grid_values = {f: [getattr(p, f) for p in points] for f in fields}
    metric_names = groups[0]["metrics"].keys()

    def pad_to(x, shape):
        """NaN-pad a metric [points, seeds, iterations, ...] to `shape` (static grid points may
        differ in iterations and in per-iteration shapes such as num_envs)."""
        if x.shape[2:] == shape:
            return x
        padded = np.full((*x.shape[:2], *shape), np.nan)
        padded[tuple(slice(0, n) for n in x.shape)] = x
        return padded

    def merged(name):
        parts = [g["metrics"][name] for g in groups]
        shape = tuple(np.max([p.shape[2:] for p in parts], axis=0))
        return np.concatenate([pad_to(p, shape) for p in parts])

    metrics = {k: merged(k) for k in metric_names}
    eval_returns = np.concatenate([g["eval_returns"] for g in groups])
    summary = []
    for i, point in enumerate(points):
        per_seed = eval_returns[i].mean(axis=-1)
        # diverged is sticky, so its maximum over iterations is its last value; nanmax skips the
        # NaN padding of a static grid point that ran fewer iterations
        diverged = (np.nanmax(metrics["diverged"][i].astype(float), axis=-1) > 0
                    if "diverged" in metrics else np.zeros(num_seeds, bool))
        score, low, high = stats.iqm_ci(per_seed, seed=i)
        summary.append(
            {
                **{f: _plain(getattr(point, f)) for f in fields},
                "mean": float(per_seed.mean()),
                "iqm": float(score),
                "iqm_ci95": [float(low), float(high)],
                "min": float(per_seed.min()),
                "max": float(per_seed.max()),
                "diverged": int(diverged.sum()),
                "num_seeds": num_seeds,
            }
        )
    return {
        "axes": ("grid_point", "seed"),
        "grid": grid_values,
        "metrics": metrics,
        "eval_returns": eval_returns,
        "state": groups[0]["state"] if len(groups) == 1 else [g["state"] for g in groups],
        "summary": summary,
        "timing": [g["timing"] for g in groups],
        "config": config,
    }


def _plain(value: Any) -> Any:
    if isinstance(value, (np.generic, np.ndarray, jax.Array)):
        return np.asarray(value).item()
    return value


def format_summary(result: dict[str, Any]) -> str:
    """The summary rows as a markdown table."""
    rows = result["summary"]
    fields = list(result["grid"])
    header = fields + ["mean", "IQM", "IQM 95% CI", "min", "max", "diverged"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [f"{row[f]}" for f in fields] + [
            f"{row['mean']:.1f}", f"{row['iqm']:.1f}",
            f"[{row['iqm_ci95'][0]:.1f}, {row['iqm_ci95'][1]:.1f}]",
            f"{row['min']:.1f}", f"{row['max']:.1f}", f"{row['diverged']}/{row['num_seeds']}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
