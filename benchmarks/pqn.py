"""PQN learning: seeds vmapped in one program, greedy evaluation of every seed, the worst seed.

    python -m benchmarks.pqn                                   # every cell below, 8 seeds
    python -m benchmarks.pqn --cells cartpole_default acrobot_default
    python -m benchmarks.pqn --cells breakout_minatar --seeds 2 --total-timesteps 1000000

Writes results/pqn_learning.json (or `--out`: the tuned and MinAtar cells go to
results/pqn_tuned.json and results/pqn_minatar.json): a provenance block for the invocation and one entry per cell (config, per-seed greedy means over
`--eval-episodes` episodes, mean, IQM with its 95% CI, worst seed, the target and whether it
was met, compile and run seconds, env steps per second), each with its own provenance block;
cells already in the file and not rerun are kept. `--total-timesteps` and `--seeds` override
a cell's budget and seed count (the entry records what ran); a MinAtar cell run for less than
its preset's budget is judged against nothing (its target applies to the full budget).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from benchmarks._common import (
    RESULTS_DIR, cell_line, finish, provenance, read_results, run_cells, sweep_cell, write_json,
)
from rljax.algos import pqn

OUT = RESULTS_DIR / "pqn_learning.json"

# name: (config factory, target mean, seed floor); the targets (issue 36).
CELLS = {
    "cartpole_default": (lambda: pqn.Config(env_id="CartPole-v1"), 475.0, 400.0),
    "acrobot_default": (lambda: pqn.Config(env_id="Acrobot-v1"), -90.0, None),
    "cartpole_tuned": (lambda: pqn.tuned("CartPole-v1"), 475.0, None),
    "breakout_minatar": (lambda: pqn.tuned("Breakout-MinAtar"), None, None),
    "space_invaders_minatar": (lambda: pqn.tuned("SpaceInvaders-MinAtar"), None, None),
    "asterix_minatar": (lambda: pqn.tuned("Asterix-MinAtar"), None, None),
}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pqn", description=__doc__.split("\n")[0])
    parser.add_argument("--cells", nargs="+", choices=list(CELLS), default=list(CELLS))
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, default=OUT,
                        help="the results file (default results/pqn_learning.json); cells merge into it")
    parser.add_argument("--total-timesteps", type=int, default=None,
                        help="override every chosen cell's budget (recorded in its entry)")
    args = parser.parse_args()

    def run_cell(name: str) -> dict:
        make, target, floor = CELLS[name]
        config = make()
        if args.total_timesteps is not None and args.total_timesteps != config.total_timesteps:
            # a shorter run of a preset is not judged against the preset's target
            config = dataclasses.replace(config, total_timesteps=args.total_timesteps)
            target, floor = None, None
        entry, _ = sweep_cell(pqn, config, args.seeds, 0, args.eval_episodes, target, floor)
        steps = config.num_iterations * config.steps_per_iteration
        entry["env_steps_per_seed"] = steps
        entry["env_steps_per_s_all_seeds"] = args.seeds * steps / entry["run_s"]
        print(cell_line(name, entry, f"  {entry['env_steps_per_s_all_seeds']:,.0f} steps/s"
                                     f"  compile {entry['compile_s']:.1f} s run {entry['run_s']:.1f} s"),
              flush=True)
        return entry

    block = provenance()
    fresh = run_cells({}, args.cells, list(CELLS), run_cell)
    # merged with the file as it is now, not as it was at the start: runs of other cells may
    # have written it meanwhile
    cells = {**read_results(args.out).get("cells", {}), **fresh}
    write_json(args.out, {"provenance": finish(block), "cells": {n: cells[n] for n in CELLS if n in cells}})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
