"""Robustness of the documented defaults: 32 seeds per algorithm x environment, vmapped.

Every cell is the algorithm's default Config at its documented budget (PPO and DQN 500k env
steps, REINFORCE 1M step slots), or a tuned preset where its name says so (SAC's and TD3's
Pendulum-v1 presets, PQN's CartPole-v1 preset), trained for 32 seeds in one program (sharded over the CPU
devices) and evaluated greedily over 100 episodes per seed. The seeds come from `--seed`, which
no other benchmark uses, so no default was tuned on them. Prints and records, per cell: mean, IQM
with its stratified-bootstrap 95% CI, the worst and best seed, how many seeds fall below the
issue's floor, and whether the cell meets its target.

    python -m benchmarks.robustness                       # every cell
    python -m benchmarks.robustness --cells dqn/CartPole-v1 --seeds 32

Writes results/robustness.json (cells given with --cells replace their entries, the others are
kept).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rljax.runtime.devices import use_cpu_cores  # (imports no jax)

if "XLA_FLAGS" not in os.environ:  # one CPU device per core: the seeds are sharded over them
    use_cpu_cores()

import numpy as np  # noqa: E402

from benchmarks._common import (  # noqa: E402
    RESULTS_DIR, cell_line, finish, provenance, read_results, run_cells, sweep_cell, write_json,
)
from rljax.algos import dqn, ppo, pqn, reinforce, sac, td3  # noqa: E402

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
    # the tuned Pendulum presets (the issue asks for their worst seed over 32)
    "sac_tuned/Pendulum-v1": (sac, sac.PRESETS["Pendulum-v1"].fields, -175.0, -250.0),
    "td3_tuned/Pendulum-v1": (td3, td3.PRESETS["Pendulum-v1"].fields, -175.0, -250.0),
    # PQN's 98k-step CartPole-v1 preset (the issue asks for a mean of 475)
    "pqn_tuned/CartPole-v1": (pqn, pqn.PRESETS["CartPole-v1"].fields, 475.0, None),
}
CURVE_POINTS = 100


def downsample(curves: np.ndarray, points: int = CURVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Column indices and the columns of `curves` [seeds, iterations] at <= `points` iterations."""
    index = np.unique(np.linspace(0, curves.shape[1] - 1, points).round().astype(int))
    return index, curves[:, index]


def run_cell(name: str, num_seeds: int, seed: int, eval_episodes: int) -> dict:
    """Train and evaluate one cell's `num_seeds` seeds; returns its results entry."""
    module, fields, target_mean, floor = CELLS[name]
    config = module.Config(env_id=name.split("/")[1], **fields)
    entry, result = sweep_cell(module, config, num_seeds, seed, eval_episodes, target_mean, floor)
    per_seed = np.asarray(entry["per_seed_mean_eval"])
    index, returns = downsample(np.asarray(result["metrics"]["episode_return"][0], float))
    _, env_steps = downsample(np.asarray(result["metrics"]["env_steps"][0], float))
    entry.update({
        "worst_seed_index": int(per_seed.argmin()),
        "seeds_below_floor": None if floor is None else int((per_seed < floor).sum()),
        "curve_iterations": index.tolist(),
        "curve_env_steps": env_steps.tolist(),
        "curve_episode_return": returns.tolist(),
    })
    floor_text = "" if floor is None else f", {entry['seeds_below_floor']} below {floor:g}"
    print(cell_line(name, entry, f"{floor_text}  ({entry['compile_s']:.0f} s compile, "
                                 f"{entry['run_s']:.0f} s run)"), flush=True)
    return entry


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.robustness", description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    parser.add_argument("--seeds", type=int, default=32)
    parser.add_argument("--seed", type=int, default=20_261_215,
                        help="key the seeds are split from (no other benchmark uses it)")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "robustness.json")
    args = parser.parse_args()

    run_block = provenance()
    cells = run_cells(read_results(args.out).get("cells", {}), args.cells, CELLS,
                      lambda name: run_cell(name, args.seeds, args.seed, args.eval_episodes))
    write_json(args.out, {
        "provenance": finish(run_block),
        "description": "documented defaults at their budgets, many seeds vmapped, greedy evaluation",
        "cells": cells,
    })
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
