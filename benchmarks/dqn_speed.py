"""DQN speed only: rljax and PureJaxRL, 1 and 8 seeds, compiled once, timed best-of-N interleaved.

    python benchmarks/dqn_speed.py --env CartPole-v1 --total-timesteps 100000 \
        --purejaxrl /path/to/purejaxrl

Interleaving the four programs and keeping each one's best wall time (and CPU time) compares
them under the same machine state, which a single long run on a shared machine does not.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402

import _purejaxrl_dqn  # noqa: E402
from rljax.algos import dqn  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--total-timesteps", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--purejaxrl", required=True, help="path of a PureJaxRL checkout")
    args = parser.parse_args()

    config = dqn.Config(env_id=args.env, total_timesteps=args.total_timesteps)
    peer_train = _purejaxrl_dqn.load(args.purejaxrl).make_train(_purejaxrl_dqn.config_from(config))
    programs = {
        ("purejaxrl", 1): (peer_train, (jax.random.PRNGKey(0),)),
        ("rljax", 1): (dqn.train, (jax.random.key(0), config)),
        ("purejaxrl", 8): (jax.vmap(peer_train), (jax.random.split(jax.random.PRNGKey(0), 8),)),
        ("rljax", 8): (
            jax.vmap(dqn.train, in_axes=(0, None)),
            (jax.random.split(jax.random.key(0), 8), config),
        ),
    }
    compiled = {k: jax.jit(fn).lower(*a).compile() for k, (fn, a) in programs.items()}
    best = {k: [float("inf"), float("inf")] for k in programs}
    for _ in range(args.repeats):
        for key, (_, call_args) in programs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(compiled[key](*call_args))
            best[key][0] = min(best[key][0], time.perf_counter() - wall)
            best[key][1] = min(best[key][1], time.process_time() - cpu)
    steps = config.num_iterations * config.steps_per_iteration
    print(f"{args.env}, {steps} env steps per seed, best of {args.repeats}, "
          f"load average {os.getloadavg()}")
    for (name, seeds), (wall, cpu) in best.items():
        print(f"{name:9s} {seeds} seed(s): {seeds * steps / wall:8.0f} env steps/s wall, "
              f"{seeds * steps / cpu:8.0f} per CPU second")


if __name__ == "__main__":
    main()
