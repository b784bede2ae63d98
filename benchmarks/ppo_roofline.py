#!/usr/bin/env python
"""How fast PPO could run if an iteration were only its network's matrix products: a floor.

    python -m benchmarks.ppo_roofline --purejaxrl PATH --repeats 5   # writes results/ppo_roofline.json

Times, in one process, alternating, median of `--repeats` rounds, at the config of
`benchmarks/speed.py` (PureJaxRL's CartPole PPO, rljax's defaults, 204,800 env steps):
- rljax's whole PPO run (`ppo.train`), 1 seed and 8 vmapped seeds;
- the network's matrix products alone, as many iterations: per iteration the rollout's forwards
  (actor and critic on the envs' observations, one step after the other, each step's input
  depending on the last step's outputs as a rollout's does) and, for every epoch and minibatch,
  the actor's and the critic's forward and backward (weight gradients and the hidden layers'
  input gradients) on a minibatch of the rollout's inputs; plain `@` products of the same shapes
  and nothing else (no biases, activations, env, sampling, advantages, loss, clip or Adam; the
  weights move by a tiny multiple of their gradients so that no step can be skipped);
- with `--purejaxrl PATH`, PureJaxRL's whole PPO run at the same config (benchmarks/ppo.py's
  adapter).
Each is also given as GFLOP/s of the products (counted from the layer sizes, `iteration_flops`),
and beside PureJaxRL as the ratio the floor allows: PureJaxRL's run time over the floor's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks import _common
from rljax.algos import ppo
from rljax.core.config import to_dict

SEED_COUNTS = (1, 8)


def network_sizes(config: ppo.Config, obs_size: int = 4, num_actions: int = 2) -> dict:
    """The actor's and the critic's layer widths, observation first."""
    return {"actor": (obs_size, *config.actor_hidden, num_actions),
            "critic": (obs_size, *config.critic_hidden, 1)}


def iteration_flops(config: ppo.Config) -> int:
    """Floating-point operations of one iteration's matrix products (2 per multiply-add): the
    rollout's forwards on num_envs x num_steps observations, then update_epochs x
    num_minibatches forward and backward passes on minibatch_size rows, actor and critic."""
    total = 0
    for sizes in network_sizes(config).values():
        total += _common.products_flops(sizes, config.num_envs * config.num_steps, backward=False)
        total += (config.update_epochs * config.num_minibatches
                  * _common.products_flops(sizes, config.minibatch_size))
    return total


def products_only(config: ppo.Config):
    """train(key) -> a scalar: `config.num_iterations` of the products alone (module doc)."""
    sizes = network_sizes(config)
    envs, steps, minibatch = config.num_envs, config.num_steps, config.minibatch_size

    def train(key):
        keys = iter(jax.random.split(key, 8))
        weights = {name: [0.1 * jax.random.normal(next(keys), (i, o))
                          for i, o in zip(widths[:-1], widths[1:])]
                   for name, widths in sizes.items()}
        observations = jax.random.normal(next(keys), (steps, envs, sizes["actor"][0]))

        def rollout_step(previous, obs):
            x = obs + 1e-6 * previous
            logits, value = x, x
            for w in weights["actor"]:
                logits = logits @ w
            for w in weights["critic"]:
                value = value @ w
            return jnp.sum(logits, axis=-1, keepdims=True) + value, x

        def iteration(weights, _):
            _, inputs = jax.lax.scan(rollout_step, jnp.zeros((envs, 1)), observations)
            batch = inputs.reshape(steps * envs, -1)

            def minibatch_step(weights, index):
                x = jax.lax.dynamic_slice_in_dim(batch, index * minibatch, minibatch)
                return {name: _common.plain_products_step(w, x)[0] for name, w in weights.items()}, None

            indices = jnp.arange(config.update_epochs * config.num_minibatches) % config.num_minibatches
            weights, _ = jax.lax.scan(minibatch_step, weights, indices)
            return weights, None

        weights, _ = jax.lax.scan(iteration, weights, None, length=config.num_iterations)
        return sum(jnp.sum(w) for w in jax.tree.leaves(weights))

    return train


def main() -> None:
    args = _common.floor_arguments("python -m benchmarks.ppo_roofline", __doc__, 204_800, "ppo_roofline.json")

    config = ppo.Config(env_id="CartPole-v1", total_timesteps=args.total_timesteps)
    env_steps = config.num_iterations * config.steps_per_iteration
    flops = iteration_flops(config)
    block = _common.provenance(args.purejaxrl)
    peer_train = None
    if args.purejaxrl:
        from benchmarks import ppo as ppo_benchmark  # PureJaxRL's PPO on rljax's envs

        peer_module, _ = ppo_benchmark.load_purejaxrl(args.purejaxrl)
        peer_train = peer_module.make_train(ppo_benchmark.purejaxrl_config(config))
    programs, seeds_of = {}, {}
    for seeds in SEED_COUNTS:
        keys = jax.random.key(0) if seeds == 1 else jax.random.split(jax.random.key(0), seeds)
        functions = {"ppo": (lambda key: ppo.train(key, config), keys),
                     "products_only": (products_only(config), keys)}
        if peer_train is not None:
            functions["purejaxrl_ppo"] = (peer_train, jax.random.PRNGKey(0) if seeds == 1
                                          else jax.random.split(jax.random.PRNGKey(0), seeds))
        _common.compile_for_seeds(functions, seeds, programs, seeds_of)
    walls = _common.time_rounds(programs, args.repeats)
    rows = _common.floor_rows(walls, seeds_of, env_steps, config.num_iterations * flops)
    _common.print_floor_rows(rows)
    result = {
        "config": to_dict(config),
        "env_steps_per_seed": env_steps,
        "products_flops_per_iteration": flops,
        "programs": rows,
        "provenance": _common.finish(block),
    }
    if peer_train is not None:
        bounds = _common.peer_over_floors(rows, "purejaxrl_ppo", ("ppo", "products_only"), SEED_COUNTS)
        result["purejaxrl_over_floor"] = bounds["median"]
        result["purejaxrl_over_floor_fastest_rounds"] = bounds["fastest_rounds"]
        for s, ratios in bounds["median"].items():
            print(f"{s} seed(s): PureJaxRL's run over rljax's {ratios['ppo']:.2f}x, over the "
                  f"products alone {ratios['products_only']:.2f}x")
    _common.write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
