"""REINFORCE benchmark: 8 seeds vmapped at the defaults (with the value baseline, and plain
REINFORCE beside it), 1M env-step slots each, 100 greedy evaluation episodes per seed.

Prints mean, min, max and IQM (bootstrap 95% CI) of the per-seed mean evaluation return,
compile and run time, env steps/s (real steps and step slots); writes
results/reinforce_<env>.json and results/reinforce_<env>.png (mean and CI band over seeds).

    python -m benchmarks.reinforce --env CartPole-v1
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import numpy as np

from rljax import reinforce
from rljax.tools import machine
from rljax.core.config import to_dict


def iqm(x: np.ndarray) -> float:
    x = np.sort(x)
    n = len(x)
    return float(x[n // 4: n - n // 4].mean()) if n >= 4 else float(x.mean())


def bootstrap_ci(x: np.ndarray, stat, reps: int = 2000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    values = [stat(rng.choice(x, len(x))) for _ in range(reps)]
    return float(np.percentile(values, 2.5)), float(np.percentile(values, 97.5))


def bench(config: reinforce.Config, num_seeds: int, eval_episodes: int) -> dict:
    keys = jax.random.split(jax.random.key(0), num_seeds)
    start = time.perf_counter()
    compiled = jax.jit(jax.vmap(reinforce.train, in_axes=(0, None)), static_argnums=1).lower(
        keys, config).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    state, metrics = jax.block_until_ready(compiled(keys))
    run_s = time.perf_counter() - start
    evaluate = jax.jit(jax.vmap(
        lambda k, s: reinforce.evaluate(k, config, s, eval_episodes), in_axes=(None, 0)))
    returns = np.asarray(evaluate(jax.random.key(1), state))  # [seeds, episodes]
    per_seed = returns.mean(axis=1)
    real = np.asarray(metrics["env_steps"][:, -1])
    return {
        "config": to_dict(config),
        "num_seeds": num_seeds,
        "per_seed_mean_eval": per_seed.tolist(),
        "mean": float(per_seed.mean()),
        "min": float(per_seed.min()),
        "max": float(per_seed.max()),
        "iqm": iqm(per_seed),
        "iqm_ci95": bootstrap_ci(per_seed, iqm),
        "mean_ci95": bootstrap_ci(per_seed, np.mean),
        "compile_s": compile_s,
        "run_s": run_s,
        "real_env_steps_per_seed": real.tolist(),
        "real_env_steps_per_s": float(real.sum() / run_s),
        "slot_steps_per_s": float(num_seeds * config.num_iterations * config.steps_per_iteration
                                  / run_s),
        "diverged": np.asarray(metrics["diverged"][:, -1]).tolist(),
        "curve_env_steps": np.asarray(metrics["env_steps"]).tolist(),
        "curve_episode_return": np.asarray(metrics["episode_return"]).tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.reinforce", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CartPole-v1", choices=("CartPole-v1", "Acrobot-v1"))
    parser.add_argument("--steps", type=int, default=1_000_000, help="env-step slots per seed")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--baselines", nargs="+", default=["value", "none"],
                        choices=("value", "none"))
    parser.add_argument("--out-dir", default="results")
    args = parser.parse_args()
    os.makedirs(args.out_dir, exist_ok=True)
    results = {"env_id": args.env, "provenance": machine.provenance(), "runs": {}}
    for baseline in args.baselines:
        config = reinforce.Config(env_id=args.env, total_timesteps=args.steps, baseline=baseline)
        r = bench(config, args.seeds, args.eval_episodes)
        results["runs"][baseline] = r
        name = "REINFORCE + baseline" if baseline == "value" else "REINFORCE"
        print(f"{name} {args.env} {args.steps:,} slots x {args.seeds} seeds: greedy eval mean "
              f"{r['mean']:.1f} min {r['min']:.1f} max {r['max']:.1f} IQM {r['iqm']:.1f} "
              f"[{r['iqm_ci95'][0]:.1f}, {r['iqm_ci95'][1]:.1f}]; per seed "
              f"{np.round(r['per_seed_mean_eval'], 1).tolist()}; compile {r['compile_s']:.1f} s, "
              f"run {r['run_s']:.1f} s, {r['real_env_steps_per_s']:,.0f} real env steps/s "
              f"({r['slot_steps_per_s']:,.0f} slots/s); real steps per seed "
              f"{int(np.mean(r['real_env_steps_per_seed'])):,}; diverged {sum(r['diverged'])}",
              flush=True)
    machine.finish(results["provenance"])
    path = os.path.join(args.out_dir, f"reinforce_{args.env}.json")
    with open(path, "w") as f:
        json.dump(results, f)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for baseline, r in results["runs"].items():
        steps = np.asarray(r["curve_env_steps"]).mean(0)
        ret = np.asarray(r["curve_episode_return"])
        mean, half = ret.mean(0), 1.96 * ret.std(0, ddof=1) / np.sqrt(len(ret))
        line, = ax.plot(steps, mean, label="REINFORCE + baseline" if baseline == "value"
                        else "REINFORCE")
        ax.fill_between(steps, mean - half, mean + half, alpha=0.2, color=line.get_color())
    ax.set_xlabel("real env steps (mean over seeds)")
    ax.set_ylabel("episode return (mean of the update's episodes)")
    ax.set_title(f"REINFORCE on {args.env}, {args.seeds} seeds, 95% CI")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(args.out_dir, f"reinforce_{args.env}.png"), dpi=110)
    print("wrote", path)


if __name__ == "__main__":
    main()
