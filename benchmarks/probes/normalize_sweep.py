"""A sweep of one PPO preset's numeric fields with observation and reward normalisation on, on
seeds other than the presets' (key 100; benchmarks/presets.py uses key 0): how the normalised
presets' departures were chosen (docs/preset_sources.md).

    python -m benchmarks.probes.normalize_sweep --env MountainCarContinuous-v0 \\
        --timesteps 100000 --grid ent_coef=0.0,0.00429,0.01,0.1

Writes results/probes/normalize_sweep_<env>.json: each grid point's per-seed greedy means
(100 episodes), their mean and lowest seed.
"""

from __future__ import annotations

import argparse
import os

from rljax.runtime.devices import use_cpu_cores  # (imports no jax)

if "XLA_FLAGS" not in os.environ:  # one CPU device per core: the seeds are sharded over them
    use_cpu_cores()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks._common import PROBE_RESULTS_DIR, finish, provenance, write_json  # noqa: E402
from rljax.algos import ppo  # noqa: E402
from rljax.core.config import to_dict  # noqa: E402
from rljax.runtime import sweep  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.normalize_sweep", description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="MountainCarContinuous-v0")
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--grid", default="ent_coef=0.0,0.00429,0.01,0.1", help="FIELD=V1,V2,...")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--key", type=int, default=100)
    args = parser.parse_args()
    field, values = args.grid.split("=")
    grid = {field: [float(v) for v in values.split(",")]}
    block = provenance()
    config = ppo.tuned(args.env, total_timesteps=args.timesteps, normalize_observations=True,
                       normalize_rewards=True)
    result = sweep.sweep(ppo, jax.random.key(args.key), config, num_seeds=args.seeds, grid=grid)
    per_seed = np.asarray(result["eval_returns"]).mean(-1)  # [points, seeds]
    points = [{field: value, "per_seed_mean_eval": row.tolist(), "mean": float(row.mean()),
               "min": float(row.min())} for value, row in zip(grid[field], per_seed)]
    for point in points:
        print(f"{field}={point[field]:g}: mean {point['mean']:.1f}, lowest seed {point['min']:.1f}")
    out = PROBE_RESULTS_DIR / f"normalize_sweep_{args.env}.json"
    write_json(out, {"provenance": finish(block), "config": to_dict(config), "key": args.key,
                     "num_seeds": args.seeds, "grid": grid, "points": points,
                     "timing": result["timing"]})
    print(out)


if __name__ == "__main__":
    main()
