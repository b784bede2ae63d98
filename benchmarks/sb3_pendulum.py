"""SAC of Stable-Baselines3 (PyTorch) or of SBX (its JAX version) on Gymnasium's Pendulum-v1 with
rl-baselines3-zoo's hyperparameters: N seeds one after another, each evaluated greedily.

Run by benchmarks/sac_time_to_solve.py with `--sb3-python` / `--sbx-python`, under a separate
Python that has the library (never a dependency of rljax; benchmarks/README.md says how to make
the venvs); it does not import rljax. Prints one JSON line: per seed the mean greedy evaluation
return (`deterministic=True`), the seconds to build and train (the time to a trained agent) and
to evaluate, and the versions used.

    python -m benchmarks.sb3_pendulum --library sb3 --seeds 8
    python -m benchmarks.sb3_pendulum --library sbx --seeds 8 --eval-episodes 20
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from importlib import metadata

import numpy as np

from benchmarks._sb3 import greedy_returns

ENV_ID = "Pendulum-v1"

# rl-baselines3-zoo hyperparams/sac.yml, Pendulum-v1: n_timesteps 20000, policy MlpPolicy,
# learning_rate 1e-3; everything else the library's SAC defaults (buffer 1e6, batch 256,
# learning_starts 100, tau 0.005, gamma 0.99, train_freq 1, gradient_steps 1, ent_coef "auto",
# net_arch [256, 256], one env). The zoo runs SBX from the same file.
ZOO = dict(timesteps=20_000, n_envs=1, kwargs=dict(learning_rate=1e-3))

SOLVED = -200.0
"""Pendulum-v1 counts as solved when the mean over seeds of the greedy evaluation is at least this."""


def sac_class(library: str):
    """The SAC class of `library` ("sb3": stable_baselines3, "sbx": sbx), imported here."""
    if library == "sb3":
        from stable_baselines3 import SAC
    elif library == "sbx":
        from sbx import SAC
    else:
        raise ValueError(f"library must be 'sb3' or 'sbx', got {library!r}")
    return SAC


def run(library: str, seeds: int, episodes: int, timesteps: int) -> dict:
    """Train and evaluate `seeds` seeds one after another; the results entry."""
    from stable_baselines3.common.env_util import make_vec_env

    cls = sac_class(library)
    per_seed, train_s, eval_s = [], [], []
    for seed in range(seeds):
        start = time.perf_counter()
        env = make_vec_env(ENV_ID, n_envs=ZOO["n_envs"], seed=seed)
        model = cls("MlpPolicy", env, seed=seed, verbose=0, **ZOO["kwargs"],
                    **({"device": "cpu"} if library == "sb3" else {}))
        model.learn(total_timesteps=timesteps)
        trained = time.perf_counter()
        per_seed.append(float(np.mean(greedy_returns(model, ENV_ID, seed, episodes))))
        train_s.append(trained - start)
        eval_s.append(time.perf_counter() - trained)
        print(f"{library} seed {seed}: {per_seed[-1]:.1f} in {train_s[-1]:.0f} s "
              f"(+ {eval_s[-1]:.0f} s evaluation)", flush=True)
    return summary(per_seed, train_s, eval_s, timesteps)


def summary(per_seed: list[float], train_s: list[float], eval_s: list[float], timesteps: int) -> dict:
    """The results entry of a library's seeds: per-seed returns and seconds, their means, the
    verdict (mean >= SOLVED) and the seconds per seed to a trained agent."""
    mean = float(np.mean(per_seed))
    return {"timesteps": timesteps, "n_envs": ZOO["n_envs"], "per_seed_mean_eval": per_seed,
            "per_seed_train_s": train_s, "per_seed_eval_s": eval_s, "mean": mean,
            "min": float(np.min(per_seed)), "solved": bool(mean >= SOLVED),
            "train_s": float(np.sum(train_s)), "wall_s": float(np.sum(train_s) + np.sum(eval_s)),
            "train_s_per_seed": float(np.mean(train_s))}


def versions(library: str) -> dict:
    """The versions that ran: the library, its array backend, Gymnasium, Python."""
    names = {"sb3": ("stable_baselines3", "torch"), "sbx": ("sbx-rl", "stable_baselines3", "jax", "jaxlib")}
    found = {name: metadata.version(name) for name in (*names[library], "gymnasium", "numpy")}
    return {**found, "python": platform.python_version()}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sb3_pendulum", description=__doc__.split("\n\n")[0])
    parser.add_argument("--library", choices=["sb3", "sbx"], required=True)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--timesteps", type=int, default=ZOO["timesteps"], help="the zoo's 20000")
    args = parser.parse_args()
    result = run(args.library, args.seeds, args.eval_episodes, args.timesteps)
    extra = {}
    if args.library == "sb3":
        import torch

        extra["torch_threads"] = torch.get_num_threads()
    print(json.dumps({"source": "rl-baselines3-zoo hyperparams/sac.yml, Pendulum-v1", "library": args.library,
                      "hyperparameters": {"learning_rate": ZOO["kwargs"]["learning_rate"],
                                          "note": "the rest: the library's SAC defaults"},
                      "eval_episodes": args.eval_episodes, "versions": versions(args.library), **extra,
                      "sac": result}))


if __name__ == "__main__":
    main()
