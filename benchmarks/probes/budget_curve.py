"""Greedy return against budget: how many env steps a config needs, 8 seeds vmapped.

Trains `--seeds` seeds of every grid point (numeric Config leaves, one vmapped program) in
chunks of `--chunk-iterations` iterations up to `--max-timesteps`, and after every chunk
evaluates each seed greedily over `--eval-episodes` episodes. Because a run in chunks is
bitwise the run of the whole budget, and nothing in REINFORCE (or DQN once epsilon has decayed)
depends on the total budget, the point at N env steps is what a run with total_timesteps = N
ends with. This is how REINFORCE's presets got their budgets: the smallest budget at which the
mean over seeds reaches the target.

    python -m benchmarks.probes.budget_curve --algo reinforce --env CartPole-v1 \\
        --grid learning_rate=0.003,0.01 --max-timesteps 600000

Writes results/probes/budget_<algo>_<env>.json. Not for configs whose schedule depends on the budget
(PPO with anneal_lr, or DQN's epsilon decay while it is still decaying): refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._common import PROBE_RESULTS_DIR, finish, provenance, write_json
from rljax import algos
from rljax.core.config import stack, to_dict


def parse_grid(config, items: list[str]) -> list:
    """Configs for FIELD=V1,V2 items (numeric leaves only: one program for all points)."""
    points = [config]
    for item in items:
        field, _, values = item.partition("=")
        if field not in config.leaf_fields:
            raise SystemExit(f"--grid {field}: only numeric Config leaves ({', '.join(config.leaf_fields)})")
        points = [dataclasses.replace(p, **{field: float(v)}) for p in points for v in values.split(",")]
    return points


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.budget_curve",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", required=True, choices=("reinforce", "dqn"))
    parser.add_argument("--env", required=True)
    parser.add_argument("--tuned", action="store_true", help="start from the algorithm's preset")
    parser.add_argument("--grid", nargs="*", default=[])
    parser.add_argument("--max-timesteps", type=int, required=True)
    parser.add_argument("--chunk-iterations", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    module = algos.get(args.algo)
    base = (module.tuned(args.env, total_timesteps=args.max_timesteps) if args.tuned
            else module.Config(env_id=args.env, total_timesteps=args.max_timesteps))
    if args.algo == "dqn" and base.epsilon_decay_steps > args.chunk_iterations * base.steps_per_iteration:
        print("note: points before epsilon_decay_steps are not what a shorter run would end with")
    points = parse_grid(base, args.grid)
    block = provenance()
    num_points = len(points)
    configs = stack(points)
    configs = jax.tree.map(lambda x: np.repeat(np.asarray(x), args.seeds, axis=0), configs)
    keys = jnp.tile(jax.random.split(jax.random.key(args.seed), args.seeds), (num_points,))

    init = jax.jit(jax.vmap(module.init))
    chunk = jax.jit(jax.vmap(lambda s, c: module.run(s, c, args.chunk_iterations)[0]))
    evaluate = jax.jit(jax.vmap(lambda k, c, s: module.evaluate(k, c, s, args.eval_episodes),
                                in_axes=(None, 0, 0)))
    state = init(keys, configs)
    budgets, means, mins, per_seed = [], [], [], []
    start = time.perf_counter()
    for done in range(args.chunk_iterations, base.num_iterations + 1, args.chunk_iterations):
        state = chunk(state, configs)
        returns = np.asarray(evaluate(jax.random.key(1), configs, state)).mean(axis=-1)
        returns = returns.reshape(num_points, args.seeds)
        budgets.append(done * base.steps_per_iteration)
        means.append(returns.mean(axis=1).tolist())
        mins.append(returns.min(axis=1).tolist())
        per_seed.append(returns.tolist())
        print(f"{budgets[-1]:>10,} " + "  ".join(f"{m:8.1f} (min {n:7.1f})" for m, n in
                                                zip(means[-1], mins[-1])), flush=True)
    out = args.out or PROBE_RESULTS_DIR / f"budget_{args.algo}_{args.env}.json"
    write_json(out, {
        "provenance": finish(block),
        "description": "greedy return (mean over seeds of 100 episodes) after each budget",
        "algo": args.algo,
        "config": to_dict(base),
        "grid": [{f: getattr(p, f) for f in p.leaf_fields if getattr(p, f) != getattr(base, f)}
                 for p in points],
        "num_seeds": args.seeds,
        "budgets": budgets,
        "mean": means,
        "min": mins,
        "per_seed": per_seed,
        "wall_s": time.perf_counter() - start,
    })
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
