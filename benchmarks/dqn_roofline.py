#!/usr/bin/env python
"""How fast DQN could run if an iteration were only its gradient step: a bound for the speed work.

    python -m benchmarks.dqn_roofline            # writes results/dqn_roofline.json
    python -m benchmarks.dqn_roofline --purejaxrl PATH --repeats 5   # and PureJaxRL's run beside

Times, in one process, alternating, median of `--repeats` rounds, at the config of
`benchmarks/speed.py` (PureJaxRL's CartPole DQN, `dqn.REFERENCE_DEFAULTS`, 100k env steps):
- rljax's whole DQN run (`dqn.train`), 1 seed and 8 vmapped seeds;
- the same run's gradient steps alone: a `lax.scan` of as many steps as the run takes
  ((total_timesteps - learning_starts) / train_frequency), each rljax's own `td_loss` gradient
  and Adam update on a replay-sized batch drawn from a fixed pool of random transitions (the
  pool index changes every step, so nothing is hoisted out of the loop); no env, no acting, no
  replay writes or sampling, no target copies;
- the network's matrix products alone, as many steps: per step the target network's forward
  on the next observations, the online forward and its backward (the weight gradients and the
  hidden layers' input gradients), plain `@` products of the same shapes and nothing else (no
  biases, activations, loss or Adam; the weights move by a tiny multiple of their gradients so
  that no step can be skipped);
- with `--purejaxrl PATH`, PureJaxRL's whole DQN run at the same config (its `make_train`,
  `benchmarks/_purejaxrl_dqn.py`'s adapter; needs `flashbax`).
The second is a floor under the first's time, so `env_steps / its time` bounds the env steps per
second any change of program structure could reach with the same network math on XLA:CPU; the
third is a floor under any gradient step of this network. Each is also given as GFLOP/s of the
products (counted from the layer sizes, `products_flops`), and, beside PureJaxRL, as the ratio
its floor allows: PureJaxRL's run time over the floor's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from benchmarks import _common
from rljax.core import replay
from rljax.algos import dqn
from rljax.core.config import to_dict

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


def layer_sizes(config: dqn.Config, obs_size: int = 4, num_actions: int = 2) -> tuple[int, ...]:
    """The Q-network's widths: observation, hidden sizes, actions."""
    return (obs_size, *config.hidden_sizes, num_actions)


def products_flops(config: dqn.Config) -> int:
    """Floating-point operations of one gradient step's matrix products (2 per multiply-add):
    the target network's forward on the next observations, then the online forward and backward
    (`_common.products_flops`)."""
    sizes = layer_sizes(config)
    return (_common.products_flops(sizes, config.batch_size, backward=False)
            + _common.products_flops(sizes, config.batch_size))


def products_only(config: dqn.Config, num_steps: int):
    """train(key) -> a scalar: `num_steps` of the network's matrix products alone (module doc)."""
    sizes = layer_sizes(config)

    def train(key):
        keys = jax.random.split(key, len(sizes))
        weights = [0.1 * jax.random.normal(k, (i, o))
                   for k, i, o in zip(keys, sizes[:-1], sizes[1:])]
        pool = jax.random.normal(keys[-1], (POOL, 2, config.batch_size, sizes[0]))

        def step(weights, index):
            obs, next_obs = pool[index % POOL]
            target = next_obs
            for w in weights:
                target = target @ w
            weights, _ = _common.plain_products_step(weights, obs, target)
            return weights, None

        weights, _ = jax.lax.scan(step, weights, jnp.arange(num_steps))
        return sum(jnp.sum(w) for w in weights)

    return train


def main() -> None:
    args = _common.floor_arguments("python -m benchmarks.dqn_roofline", __doc__, 100_000, "dqn_roofline.json")

    config = dqn.Config(env_id="CartPole-v1", total_timesteps=args.total_timesteps,
                        **dqn.REFERENCE_DEFAULTS)
    env_steps = config.num_iterations * config.steps_per_iteration
    gradient_steps = config.num_gradient_steps
    flops = products_flops(config)
    block = _common.provenance(args.purejaxrl)
    peer_train = None
    if args.purejaxrl:
        from benchmarks import _purejaxrl_dqn

        peer_train = _purejaxrl_dqn.load(args.purejaxrl).make_train(
            _purejaxrl_dqn.config_from(config))
    programs, seeds_of = {}, {}
    for seeds in (1, 8):
        keys = jax.random.key(0) if seeds == 1 else jax.random.split(jax.random.key(0), seeds)
        functions = {"dqn": (lambda key: dqn.train(key, config), keys),
                     "gradient_steps_only": (gradient_steps_only(config, gradient_steps), keys),
                     "products_only": (products_only(config, gradient_steps), keys)}
        if peer_train is not None:
            functions["purejaxrl_dqn"] = (peer_train, jax.random.PRNGKey(0) if seeds == 1
                                          else jax.random.split(jax.random.PRNGKey(0), seeds))
        _common.compile_for_seeds(functions, seeds, programs, seeds_of)
    walls = _common.time_rounds(programs, args.repeats)
    rows = _common.floor_rows(walls, seeds_of, env_steps, gradient_steps * flops)
    _common.print_floor_rows(rows)
    result = {
        "config": to_dict(config),
        "env_steps_per_seed": env_steps,
        "gradient_steps_per_seed": gradient_steps,
        "products_flops_per_gradient_step": flops,
        "programs": rows,
        "gradient_share_of_run": {
            str(s): rows[f"gradient_steps_only_{s}"]["median_run_s"] / rows[f"dqn_{s}"]["median_run_s"]
            for s in (1, 8)},
        "provenance": _common.finish(block),
    }
    print(f"gradient steps alone are {result['gradient_share_of_run']['1']:.0%} (1 seed) and "
          f"{result['gradient_share_of_run']['8']:.0%} (8 seeds) of the run")
    if peer_train is not None:
        # the most rljax / PureJaxRL any program could reach whose time includes the floor
        bounds = _common.peer_over_floors(rows, "purejaxrl_dqn", ("gradient_steps_only", "products_only"),
                                          (1, 8))
        result["purejaxrl_over_floor"] = bounds["median"]
        result["purejaxrl_over_floor_fastest_rounds"] = bounds["fastest_rounds"]
        for s, ratios in bounds["median"].items():
            print(f"{s} seed(s): PureJaxRL's run over rljax's gradient steps alone "
                  f"{ratios['gradient_steps_only']:.2f}x, over the products alone "
                  f"{ratios['products_only']:.2f}x")
    _common.write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
