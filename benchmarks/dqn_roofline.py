#!/usr/bin/env python
"""How fast DQN could run if an iteration were only its gradient step: a bound for the speed work.

    python benchmarks/dqn_roofline.py            # writes results/dqn_roofline.json

Times, in one process, alternating, median of `--repeats` rounds, at the config of
`benchmarks/speed.py` (PureJaxRL's CartPole DQN, `dqn.REFERENCE_DEFAULTS`, 100k env steps):
- rljax's whole DQN run (`dqn.train`), 1 seed and 8 vmapped seeds;
- the same run's gradient steps alone: a `lax.scan` of as many steps as the run takes
  ((total_timesteps - learning_starts) / train_frequency), each rljax's own `td_loss` gradient
  and Adam update on a replay-sized batch drawn from a fixed pool of random transitions (the
  pool index changes every step, so nothing is hoisted out of the loop); no env, no acting, no
  replay writes or sampling, no target copies.
The second is a floor under the first's time, so `env_steps / its time` bounds the env steps per
second any change of program structure could reach with the same network math on XLA:CPU.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import _common  # noqa: E402
from rljax import replay  # noqa: E402
from rljax.algos import dqn  # noqa: E402
from rljax.config import to_dict  # noqa: E402

POOL = 64  # distinct batches the gradient-only loop cycles through


def gradient_steps_only(config: dqn.Config, num_steps: int):
    """train(key) -> final loss: `num_steps` of DQN's gradient step alone (see module doc)."""
    network = dqn.make_network(config, num_actions=2)
    optimizer = dqn.make_optimizer(config)

    def train(key):
        init_key, data_key = jax.random.split(key)
        params = network.init(init_key, jnp.zeros(4))
        keys = jax.random.split(data_key, 4)
        shape = (POOL, config.batch_size)
        pool = replay.Experience(
            obs=jax.random.normal(keys[0], (*shape, 4)),
            action=jax.random.randint(keys[1], shape, 0, 2),
            reward=jnp.ones(shape),
            terminated=jax.random.uniform(keys[2], shape) < 0.02,
            next_obs=jax.random.normal(keys[3], (*shape, 4)),
        )

        def step(carry, index):
            params, target_params, opt_state = carry
            batch = jax.tree.map(lambda x: x[index % POOL], pool)
            (loss, _), grads = jax.value_and_grad(dqn.td_loss, has_aux=True)(
                params, target_params, batch, network, config)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            params = jax.tree.map(jnp.add, params, updates)
            return (params, target_params, opt_state), loss

        carry = (params, params, optimizer.init(params))
        _, losses = jax.lax.scan(step, carry, jnp.arange(num_steps))
        return losses[-1]

    return train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--total-timesteps", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=_common.RESULTS_DIR / "dqn_roofline.json")
    args = parser.parse_args()

    config = dqn.Config(env_id="CartPole-v1", total_timesteps=args.total_timesteps,
                        **dqn.REFERENCE_DEFAULTS)
    env_steps = config.num_iterations * config.steps_per_iteration
    gradient_steps = config.num_gradient_steps
    block = _common.provenance()
    programs = {}
    for seeds in (1, 8):
        keys = jax.random.key(0) if seeds == 1 else jax.random.split(jax.random.key(0), seeds)
        run = lambda key: dqn.train(key, config)  # noqa: E731
        only = gradient_steps_only(config, gradient_steps)
        if seeds > 1:
            run, only = jax.vmap(run), jax.vmap(only)
        programs[f"dqn_{seeds}"] = (jax.jit(run).lower(keys).compile(), keys, seeds)
        programs[f"gradient_steps_only_{seeds}"] = (jax.jit(only).lower(keys).compile(), keys, seeds)
    for compiled, keys, _ in programs.values():  # one untimed run each
        jax.block_until_ready(compiled(keys))
    walls = {name: [] for name in programs}
    for _ in range(args.repeats):
        for name, (compiled, keys, _) in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(compiled(keys))
            walls[name].append(time.perf_counter() - start)
    rows = {}
    for name, (_, _, seeds) in programs.items():
        median = statistics.median(walls[name])
        rows[name] = {"seeds": seeds, "run_s": walls[name], "median_run_s": median,
                      "env_steps_per_s": seeds * env_steps / median}
        print(f"{name:24s} {median:7.3f} s  {rows[name]['env_steps_per_s']:10,.0f} env steps/s "
              f"({'aggregate' if seeds > 1 else 'one seed'})", flush=True)
    result = {
        "config": to_dict(config),
        "env_steps_per_seed": env_steps,
        "gradient_steps_per_seed": gradient_steps,
        "programs": rows,
        "gradient_share_of_run": {
            str(s): rows[f"gradient_steps_only_{s}"]["median_run_s"] / rows[f"dqn_{s}"]["median_run_s"]
            for s in (1, 8)},
        "provenance": _common.finish(block),
    }
    _common.write_json(args.out, result)
    print(f"gradient steps alone are {result['gradient_share_of_run']['1']:.0%} (1 seed) and "
          f"{result['gradient_share_of_run']['8']:.0%} (8 seeds) of the run; wrote {args.out}")


if __name__ == "__main__":
    main()
