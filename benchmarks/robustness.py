"""Robustness of the documented defaults: 32 seeds per algorithm x environment, vmapped.

Every cell is the algorithm's default Config at its documented budget (PPO and DQN 500k env
steps, REINFORCE 1M step slots), trained for 32 seeds in one program (sharded over the CPU
devices) and evaluated greedily over 100 episodes per seed. The seeds come from `--seed`, which
no other benchmark uses, so no default was tuned on them. Prints and records, per cell: mean, IQM
with its stratified-bootstrap 95% CI, the worst and best seed, how many seeds fall below the
issue's floor, and whether the cell meets its target.

    python benchmarks/robustness.py                       # all eight cells
    python benchmarks/robustness.py --cells dqn/CartPole-v1 --seeds 32

Writes results/robustness.json (cells given with --cells replace their entries, the others are
kept).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

if "XLA_FLAGS" not in os.environ:  # one CPU device per core: the seeds are sharded over them
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={os.cpu_count() or 1}"

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from _common import RESULTS_DIR, finish, provenance, write_json  # noqa: E402
from rljax import stats, sweep  # noqa: E402
from rljax.algos import dqn, ppo, reinforce  # noqa: E402
from rljax.config import to_dict  # noqa: E402

# name -> (module, Config fields beyond env_id, target mean, floor every seed must reach or None)
CELLS = {
    "ppo/CartPole-v1": (ppo, {}, 490.0, 450.0),
    "ppo/Acrobot-v1": (ppo, {}, -90.0, None),
    "reinforce/CartPole-v1": (reinforce, {"baseline": "none"}, None, None),
    "reinforce/Acrobot-v1": (reinforce, {"baseline": "none"}, None, None),
    "reinforce_baseline/CartPole-v1": (reinforce, {"baseline": "value"}, 450.0, None),
    "reinforce_baseline/Acrobot-v1": (reinforce, {"baseline": "value"}, -100.0, -200.0),
    "dqn/CartPole-v1": (dqn, {}, 475.0, 400.0),
    "dqn/Acrobot-v1": (dqn, {}, -100.0, None),
}
CURVE_POINTS = 100


def downsample(curves: np.ndarray, points: int = CURVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Column indices and the columns of `curves` [seeds, iterations] at <= `points` iterations."""
    index = np.unique(np.linspace(0, curves.shape[1] - 1, points).round().astype(int))
    return index, curves[:, index]


def run_cell(name: str, num_seeds: int, seed: int, eval_episodes: int) -> dict:
    """Train and evaluate one cell's `num_seeds` seeds; returns its results entry."""
    module, fields, target_mean, floor = CELLS[name]
    env_id = name.split("/")[1]
    config = module.Config(env_id=env_id, **fields)
    start = time.perf_counter()
    result = sweep.sweep(module, jax.random.key(seed), config, num_seeds=num_seeds,
                         num_eval_episodes=eval_episodes)
    wall_s = time.perf_counter() - start
    per_seed = result["eval_returns"][0].mean(axis=-1)
    score, low, high = stats.iqm_ci(per_seed, num_resamples=10_000)
    diverged = int(result["summary"][0]["diverged"])
    worst = float(per_seed.min())
    mean = float(per_seed.mean())
    meets = None
    if target_mean is not None:
        meets = bool(mean >= target_mean and (floor is None or worst >= floor) and not diverged)
    index, returns = downsample(np.asarray(result["metrics"]["episode_return"][0], float))
    _, env_steps = downsample(np.asarray(result["metrics"]["env_steps"][0], float))
    timing = result["timing"][0]
    entry = {
        "config": to_dict(config),
        "num_seeds": num_seeds,
        "seed": seed,
        "eval_episodes": eval_episodes,
        "per_seed_mean_eval": per_seed.tolist(),
        "mean": mean,
        "iqm": float(score),
        "iqm_ci95": [float(low), float(high)],
        "min": worst,
        "max": float(per_seed.max()),
        "worst_seed_index": int(per_seed.argmin()),
        "target_mean": target_mean,
        "target_floor": floor,
        "seeds_below_floor": None if floor is None else int((per_seed < floor).sum()),
        "meets_target": meets,
        "diverged": diverged,
        "compile_s": timing["compile_s"],
        "run_s": timing["run_s"],
        "wall_s": wall_s,
        "num_devices": timing["num_devices"],
        "curve_iterations": index.tolist(),
        "curve_env_steps": env_steps.tolist(),
        "curve_episode_return": returns.tolist(),
    }
    floor_text = "" if floor is None else f", {entry['seeds_below_floor']} below {floor:g}"
    verdict = "" if meets is None else ("  meets target" if meets else "  MISSES target")
    print(f"{name:32s} mean {mean:8.1f}  IQM {score:8.1f} [{low:.1f}, {high:.1f}]  worst {worst:8.1f}"
          f"{floor_text}  diverged {diverged}  ({timing['compile_s']:.0f} s compile, "
          f"{timing['run_s']:.0f} s run){verdict}", flush=True)
    return entry


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--seed", type=int, default=20_261_215,
                        help="key the seeds are split from (no other benchmark uses it)")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "robustness.json")
    args = parser.parse_args()

    run_block = provenance()
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    cells = dict(previous.get("cells", {}))
    for name in args.cells:
        block = provenance()
        cells[name] = run_cell(name, args.seeds, args.seed, args.eval_episodes)
        cells[name]["provenance"] = finish(block)
    write_json(args.out, {
        "provenance": finish(run_block),
        "description": "documented defaults at their budgets, many seeds vmapped, greedy evaluation",
        "cells": {name: cells[name] for name in CELLS if name in cells},
    })
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
