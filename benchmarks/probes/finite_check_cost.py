#!/usr/bin/env python
"""What the gradients' finiteness check costs a training run, in three forms, one process.

    python -m benchmarks.probes.finite_check_cost                    # PQN 64-64 and 256-256, 1 seed
    python -m benchmarks.probes.finite_check_cost --hidden 64,64 --seeds 8 --rounds 9

`rljax.core.training.norm_is_finite` (every gradient step's check) in the forms tried:
- "entries' sum": isfinite of the sum of every gradient entry (rljax's check before 2026-12-24);
- "squared norm": isfinite of `optax.tree.norm(grads, squared=True)`, the expression the
  gradient clip computes, so XLA computes it once (rljax's check now);
- "none": no check (the bound: what a free check would cost).
Each form is patched into `rljax.algos.pqn` and compiled as its own program; the programs run in
alternating rounds (`--rounds`), and the median seconds of each are printed with the final
loss's sum (the forms compute the same run). Prints only.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from rljax.algos import pqn
from rljax.core import training


def entries_sum(tree):
    sums = [jnp.sum(leaf) for leaf in training._float_leaves(tree)]
    return jnp.isfinite(sum(sums))


FORMS = {"entries' sum": entries_sum, "squared norm": training.norm_is_finite,
         "none": lambda tree: jnp.array(True)}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.finite_check_cost",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", nargs="+", default=["64,64", "256,256"])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=9)
    args = parser.parse_args()
    keys = jax.random.split(jax.random.key(0), args.seeds)
    for hidden in args.hidden:
        sizes = tuple(int(h) for h in hidden.split(","))
        config = pqn.Config(hidden_sizes=sizes, total_timesteps=pqn.Config().steps_per_iteration * args.iterations)
        programs, losses = {}, {}
        for name, form in FORMS.items():
            pqn.norm_is_finite = form  # read when the program is traced
            programs[name] = jax.jit(jax.vmap(lambda k: pqn.train(k, config))).lower(keys).compile()
            losses[name] = float(jax.block_until_ready(programs[name](keys))[1]["q_loss"].sum())
        pqn.norm_is_finite = training.norm_is_finite
        seconds = {name: [] for name in programs}
        for _ in range(args.rounds):
            for name, program in programs.items():
                start = time.perf_counter()
                jax.block_until_ready(program(keys))
                seconds[name].append(time.perf_counter() - start)
        print(f"PQN {hidden}, {args.seeds} seed(s), {args.iterations} iterations:")
        for name in programs:
            print(f"  {name:14s} median {np.median(seconds[name]):7.3f} s   loss sum {losses[name]:.6f}")


if __name__ == "__main__":
    main()
