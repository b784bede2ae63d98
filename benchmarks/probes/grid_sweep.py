"""A sweep on seeds kept apart from the reported ones: how presets (`pqn.tuned`, `sac.tuned`,
...) were chosen.

    python -m benchmarks.probes.grid_sweep --env CartPole-v1 --name cartpole_100k \\
        --set total_timesteps=98304 num_envs=16 num_steps=32 \\
        --grid learning_rate=0.0003,0.001,0.003 --seeds 4
    python -m benchmarks.probes.grid_sweep --algo sac --env MountainCarContinuous-v0 --preset \\
        --name mcc_temperature --grid temperature=0.1,0.2,0.3 --seeds 8

`--algo` (default pqn) picks the algorithm; `--preset` starts from its `tuned(env)` Config
instead of the defaults. `--set` fixes fields (static or leaf, Python literals); `--grid` sweeps
numeric leaves (one vmapped program for every point x seed, `rljax.runtime.sweep`). Seed keys
come from `--seed` (default 1000: never the seed 0 the benchmarks report). Writes
results/probes/<algo>_sweep_<name>.json with every point's per-seed greedy means and provenance.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from benchmarks._common import PROBE_RESULTS_DIR, config_fields, finish, provenance, write_json
from rljax.algos import registry
from rljax.core.config import to_dict
from rljax.runtime import sweep


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.grid_sweep",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="pqn")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--preset", action="store_true", help="start from ALGO.tuned(ENV)")
    parser.add_argument("--name", required=True)
    parser.add_argument("--set", nargs="*", default=[])
    parser.add_argument("--grid", nargs="*", default=[])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    args = parser.parse_args()
    fields = config_fields(args.set)
    grid = {k: [float(x) for x in v.split(",")] for k, v in (item.split("=", 1) for item in args.grid)}
    module = registry.get(args.algo)
    config = module.tuned(args.env, **fields) if args.preset else module.Config(env_id=args.env, **fields)
    block = provenance()
    result = sweep.sweep(module, jax.random.key(args.seed), config, num_seeds=args.seeds, grid=grid or None,
                         num_eval_episodes=args.eval_episodes)
    points = []
    for index, row in enumerate(result["summary"]):
        per_seed = np.asarray(result["eval_returns"][index]).mean(axis=-1)
        point = {k: float(np.asarray(v)[index]) for k, v in result["grid"].items()}
        points.append({"point": point, "per_seed_mean_eval": per_seed.tolist(),
                       "mean": float(per_seed.mean()), "min": float(per_seed.min()),
                       "diverged": int(row["diverged"])})
        print(f"{point}  mean {per_seed.mean():8.1f}  worst {per_seed.min():8.1f}", flush=True)
    out = PROBE_RESULTS_DIR / f"{args.algo}_sweep_{args.name}.json"
    write_json(out, {"provenance": finish(block), "algo": args.algo, "config": to_dict(config), "seeds": args.seeds,
                     "seed": args.seed, "eval_episodes": args.eval_episodes, "points": points,
                     "timing": result["timing"]})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
