"""Stable-Baselines3's PPO and DQN on Gymnasium's CartPole-v1 with rl-baselines3-zoo's
hyperparameters: N seeds one after another, each evaluated greedily (deterministic=True).

Run by benchmarks/presets.py with `--sb3-python`, under a separate Python that has
stable-baselines3 and torch (never dependencies of rljax); it does not import rljax, and
presets.py records its output in results/presets.json under a provenance block of its own (the
machine, the load). Prints one JSON line: per algorithm the per-seed mean evaluation return, mean, min and the wall seconds of
all seeds (construction, training and evaluation; the time to a solved CartPole when every
seed reaches 475), and the versions used.

    python -m benchmarks.sb3_cartpole --seeds 8
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import LinearSchedule

from benchmarks._sb3 import greedy_returns

ENV_ID = "CartPole-v1"


def linear(initial: float):
    """The zoo's lin_<x>: the value falls linearly from x to 0 over training."""
    return LinearSchedule(initial, 0.0, 1.0)


# rl-baselines3-zoo hyperparams/ppo.yml and dqn.yml, CartPole-v1.
SETTINGS = {
    "ppo": dict(
        timesteps=100_000, n_envs=8,
        kwargs=dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20,
                    ent_coef=0.0, learning_rate=linear(1e-3), clip_range=linear(0.2)),
    ),
    "dqn": dict(
        timesteps=50_000, n_envs=1,
        kwargs=dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
                    learning_starts=1_000, gamma=0.99, target_update_interval=10,
                    train_freq=256, gradient_steps=128, exploration_fraction=0.16,
                    exploration_final_eps=0.04, policy_kwargs=dict(net_arch=[256, 256])),
    ),
}


def run(algo: str, seeds: int, episodes: int) -> dict:
    """Train and evaluate `seeds` seeds of one algorithm; its results entry."""
    setting = SETTINGS[algo]
    cls = {"ppo": PPO, "dqn": DQN}[algo]
    per_seed, per_seed_s = [], []
    start = time.perf_counter()
    for seed in range(seeds):
        seed_start = time.perf_counter()
        env = make_vec_env(ENV_ID, n_envs=setting["n_envs"], seed=seed)
        model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **setting["kwargs"])
        model.learn(total_timesteps=setting["timesteps"])
        per_seed.append(float(np.mean(greedy_returns(model, ENV_ID, seed, episodes))))
        per_seed_s.append(time.perf_counter() - seed_start)
    wall_s = time.perf_counter() - start
    return {
        "timesteps": setting["timesteps"],
        "n_envs": setting["n_envs"],
        "per_seed_mean_eval": per_seed,
        "per_seed_wall_s": per_seed_s,
        "mean": float(np.mean(per_seed)),
        "min": float(np.min(per_seed)),
        "wall_s": wall_s,
        "solved_every_seed": bool(np.min(per_seed) >= 475.0),
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sb3_cartpole", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--algos", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    args = parser.parse_args()
    results = {algo: run(algo, args.seeds, args.eval_episodes) for algo in args.algos}
    print(json.dumps({
        "source": "rl-baselines3-zoo hyperparams/{ppo,dqn}.yml, CartPole-v1",
        "versions": {"stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "gymnasium": gym.__version__,
                     "python": platform.python_version()},
        "torch_threads": torch.get_num_threads(),
        "algorithms": results,
    }))


if __name__ == "__main__":
    main()
