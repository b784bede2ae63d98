"""Tuned presets (`ALGO.tuned(env_id)`): 8 seeds each, vmapped, greedy evaluation of 100 episodes.

Each cell trains the preset for 8 seeds in one program (sharded over the CPU devices), evaluates
every seed greedily over 100 episodes and checks the issue's target (mean over seeds, and a
floor every seed must reach where one is set). On CartPole-v1 the wall-clock time of the whole
cell, compile included (no compilation cache), is the time to a solved CartPole when every seed
reaches 475; beside it, with `--sb3-python PATH` (a Python with stable-baselines3 and torch,
never a dependency of rljax), SB3's PPO and DQN with rl-baselines3-zoo's CartPole-v1
hyperparameters, 8 seeds one after another in one process (benchmarks/sb3_cartpole.py).

    python -m benchmarks.presets                                  # every preset
    python -m benchmarks.presets --cells dqn/CartPole-v1 --sb3-python ../sb3/bin/python
    python -m benchmarks.presets --figures-only                   # redraw the figures, no training

Writes results/presets.json (cells given with --cells replace their entries) and
results/presets_<env>.png (mean return against env steps with a 95% CI band over seeds, each
tuned preset beside the default from results/robustness.json where it has one).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
from pathlib import Path

from rljax.runtime.devices import use_cpu_cores  # (imports no jax)

if "XLA_FLAGS" not in os.environ:  # one CPU device per core: the seeds are sharded over them
    use_cpu_cores()

import numpy as np  # noqa: E402

from benchmarks._common import (  # noqa: E402
    RESULTS_DIR, cell_line, finish, provenance, read_results, run_cells, sweep_cell, write_json,
)
from rljax.tools import plotting  # noqa: E402
from rljax.algos import dqn, ppo, reinforce, sac, td3  # noqa: E402
from rljax.cli.plot import learning_curve  # noqa: E402

MODULES = {"ppo": ppo, "dqn": dqn, "reinforce": reinforce, "sac": sac, "td3": td3}
# name -> (target mean over seeds or None: reported only, floor every seed must reach or None)
CELLS = {
    "ppo/CartPole-v1": (490.0, 450.0),
    "ppo/Acrobot-v1": (-78.0, None),
    "ppo/MountainCar-v0": (None, None),
    "ppo/Pendulum-v1": (-250.0, None),
    "ppo/MountainCarContinuous-v0": (None, None),
    "dqn/CartPole-v1": (475.0, None),
    "dqn/Acrobot-v1": (-85.0, None),
    "dqn/MountainCar-v0": (-120.0, None),
    "reinforce/CartPole-v1": (475.0, None),
    "reinforce/Acrobot-v1": (-100.0, None),
    "reinforce/Pendulum-v1": (None, None),
    "sac/Pendulum-v1": (-175.0, -250.0),
    "td3/Pendulum-v1": (-175.0, -250.0),
    "sac/MountainCarContinuous-v0": (85.0, None),
    "td3/MountainCarContinuous-v0": (85.0, None),
}
SOLVED = 475.0  # CartPole-v1's reward threshold: time to solve needs every seed at or above it
CURVE_POINTS = 100
DEFAULT_CELL = {"reinforce": "reinforce_baseline"}  # robustness.json's name of the default


def run_cell(name: str, num_seeds: int, seed: int, eval_episodes: int) -> dict:
    """Train and evaluate one preset's seeds; returns its results entry."""
    algo_name, env_id = name.split("/")
    module = MODULES[algo_name]
    config = module.tuned(env_id)
    entry, result = sweep_cell(module, config, num_seeds, seed, eval_episodes, *CELLS[name])
    metrics = {k: np.asarray(v[0]) for k, v in result["metrics"].items()}
    env_steps, returns = learning_curve(metrics)
    index = np.unique(np.linspace(0, returns.shape[1] - 1, CURVE_POINTS).round().astype(int))
    entry.update({
        "source": module.PRESETS[env_id].source,
        "env_steps_budget": config.total_timesteps,
        "real_env_steps_per_seed": np.asarray(metrics["env_steps"][:, -1]).tolist(),
        "solved_every_seed": bool(entry["min"] >= SOLVED) if env_id == "CartPole-v1" else None,
        "curve_env_steps": env_steps[:, index].tolist(),
        "curve_episode_return": returns[:, index].tolist(),
    })
    print(cell_line(name, entry, f"  budget {config.total_timesteps:,}  wall {entry['wall_s']:.0f} s "
                                 f"({entry['compile_s']:.0f} s compile)"), flush=True)
    return entry


def run_sb3(python: str, num_seeds: int, eval_episodes: int) -> dict:
    """`python -m benchmarks.sb3_cartpole` under `python` (a separate venv); its JSON output."""
    out = subprocess.run([python, "-m", "benchmarks.sb3_cartpole", "--seeds", str(num_seeds),
                          "--eval-episodes", str(eval_episodes)],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def figures(cells: dict, robustness: dict, folder: Path) -> list[Path]:
    """<folder>/presets_<env>.png: each preset's curve beside its algorithm's default's."""
    written = []
    for env_id in sorted({name.split("/")[1] for name in cells}):
        runs = []
        for name, entry in cells.items():
            algo_name, env = name.split("/")
            if env != env_id:
                continue
            default = robustness.get(f"{DEFAULT_CELL.get(algo_name, algo_name)}/{env_id}")
            if default is not None:
                runs.append((f"{algo_name} default", np.asarray(default["curve_env_steps"]),
                             np.asarray(default["curve_episode_return"])))
            runs.append((f"{algo_name} tuned", np.asarray(entry["curve_env_steps"]),
                         np.asarray(entry["curve_episode_return"])))
        path = folder / f"presets_{env_id}.png"
        plotting.learning_curves(runs, path, title=f"{env_id}: tuned presets and defaults")
        written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.presets", description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--sb3-python", help="a Python with stable-baselines3 (separate venv)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "presets.json")
    parser.add_argument("--figures-only", action="store_true",
                        help="redraw the figures from the results files (after a robustness.py "
                             "re-run changed a default's curve); trains nothing")
    args = parser.parse_args()
    if args.figures_only:
        robustness = read_results(RESULTS_DIR / "robustness.json").get("cells", {})
        for path in figures(read_results(args.out)["cells"], robustness, args.out.parent):
            print(f"wrote {path}")
        return

    run_block = provenance()
    previous = read_results(args.out)
    ordered = run_cells(previous.get("cells", {}), args.cells, CELLS,
                        lambda name: run_cell(name, args.seeds, args.seed, args.eval_episodes))
    sb3 = previous.get("stable_baselines3")
    if args.sb3_python:
        block = provenance()
        sb3 = run_sb3(args.sb3_python, args.seeds, args.eval_episodes)
        sb3["provenance"] = finish(block)
        for algo_name, entry in sb3["algorithms"].items():
            print(f"SB3 {algo_name:5s} CartPole-v1  mean {entry['mean']:8.1f}  worst {entry['min']:8.1f}"
                  f"  wall {entry['wall_s']:.0f} s for {args.seeds} seeds", flush=True)
    robustness = read_results(RESULTS_DIR / "robustness.json").get("cells", {})
    figures(ordered, robustness, args.out.parent)
    payload = {"provenance": finish(run_block),
               "description": "tuned presets, seeds vmapped, greedy evaluation",
               "cells": ordered}
    if sb3 is not None:
        payload["stable_baselines3"] = sb3
    write_json(args.out, payload)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
