#!/usr/bin/env python
"""PPO's update phase (4 epochs x 4 minibatches at the CartPole defaults) under other program
structures: what each costs per iteration on this CPU, 1 seed.

    python -m benchmarks.probes.update_variants            # every variant, 3 rounds
    python -m benchmarks.probes.update_variants --rounds 5

The batch is one real rollout's; each variant is `ppo.update` (or a copy with one piece
changed) scanned over `--updates` iterations as one compiled program, timed in alternating
rounds; the median per iteration is printed with the largest difference of the variant's
policy loss from rljax's own (the variants compute the same function). The network variants
replace only how the actor-critic's forward is written, with the same parameters:
- flax Dense: `x @ kernel + bias` per layer, what nn.Dense computes (rljax before its Linear);
- narrow heads only / transposed weight gradient only: one of rljax.core.networks.linear's two paths;
- merged first layer: actor and critic first layers as one [obs, 128] product;
- stacked actor-critic: hidden layers as one batched [2, B, 64] x [2, 64, 64] product;
- block-diagonal actor-critic: one [B, 128] x [128, 128] product per layer.
And three removals, to price pieces of the update: no gradient clip, no optimizer (the
gradient itself as the step), no shuffle (contiguous minibatches). Prints only.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import optax

from rljax.core import networks
from rljax.algos import ppo


class ForwardOnly:
    """Stands in for the ActorCritic inside `ppo.ppo_loss`: (logits, value) from `forward`."""

    def __init__(self, forward, num_actions):
        self.forward, self.num_actions = forward, num_actions

    def apply(self, params, obs, method=None):
        return self.forward(params["params"], obs)


def layer_names(torso):
    return sorted(torso, key=lambda name: int(name.split("_")[1]))


def dense_forward(layer):
    """An actor-critic forward where each layer is `layer(x, kernel, bias)`."""

    def forward(p, obs):
        outputs = []
        for torso in (p["actor"], p["critic"]):
            x, names = obs, layer_names(torso)
            for name in names[:-1]:
                x = jnp.tanh(layer(x, torso[name]["kernel"], torso[name]["bias"]))
            outputs.append(layer(x, torso[names[-1]]["kernel"], torso[names[-1]]["bias"]))
        return outputs[0], outputs[1][..., 0]

    return forward


def plain(x, kernel, bias):
    return x @ kernel + bias


def narrow_only(x, kernel, bias):
    if kernel.shape[1] <= networks.NARROW_OUTPUTS:
        return networks.linear(x, kernel, bias)
    return plain(x, kernel, bias)


def wide_only(x, kernel, bias):
    if kernel.shape[1] <= networks.NARROW_OUTPUTS:
        return plain(x, kernel, bias)
    return networks.linear(x, kernel, bias)


def merged_first_layer(p, obs):
    a, c = p["actor"], p["critic"]
    names = layer_names(a)
    first = names[0]
    width = a[first]["kernel"].shape[1]
    h = jnp.tanh(obs @ jnp.concatenate([a[first]["kernel"], c[first]["kernel"]], 1)
                 + jnp.concatenate([a[first]["bias"], c[first]["bias"]]))
    ha, hc = h[..., :width], h[..., width:]
    for name in names[1:-1]:
        ha = jnp.tanh(plain(ha, a[name]["kernel"], a[name]["bias"]))
        hc = jnp.tanh(plain(hc, c[name]["kernel"], c[name]["bias"]))
    last = names[-1]
    return plain(ha, a[last]["kernel"], a[last]["bias"]), plain(hc, c[last]["kernel"], c[last]["bias"])[..., 0]


def stacked(p, obs):
    a, c = p["actor"], p["critic"]
    names = layer_names(a)
    h = jnp.stack([jnp.tanh(plain(obs, t[names[0]]["kernel"], t[names[0]]["bias"])) for t in (a, c)])
    for name in names[1:-1]:
        kernels = jnp.stack([a[name]["kernel"], c[name]["kernel"]])
        biases = jnp.stack([a[name]["bias"], c[name]["bias"]])[:, None]
        h = jnp.tanh(jnp.einsum("nbh,nhk->nbk", h, kernels) + biases)
    last = names[-1]
    return plain(h[0], a[last]["kernel"], a[last]["bias"]), plain(h[1], c[last]["kernel"], c[last]["bias"])[..., 0]


def block_diagonal(p, obs):
    a, c = p["actor"], p["critic"]
    names = layer_names(a)
    h = obs
    for index, name in enumerate(names):
        ka, kc = a[name]["kernel"], c[name]["kernel"]
        if index == 0:
            kernel = jnp.concatenate([ka, kc], 1)
        else:
            kernel = jnp.block([[ka, jnp.zeros((ka.shape[0], kc.shape[1]), ka.dtype)],
                                [jnp.zeros((kc.shape[0], ka.shape[1]), ka.dtype), kc]])
        h = h @ kernel + jnp.concatenate([a[name]["bias"], c[name]["bias"]])
        if name != names[-1]:
            h = jnp.tanh(h)
    return h[..., :-1], h[..., -1]


def contiguous_update(key, learner, batch, kl_beta, lr, config, parts):
    """`ppo.update` without the shuffle: minibatches are consecutive slices of the batch."""
    del key

    def minibatch_step(learner, minibatch):
        (loss, aux), grads = jax.value_and_grad(ppo.ppo_loss, has_aux=True)(
            learner.params, minibatch, kl_beta, config, parts.network, parts.head)
        updates, opt_state = parts.optimizer.update(grads, learner.opt_state, learner.params)
        params = optax.apply_updates(learner.params, jax.tree.map(lambda u: -lr * u, updates))
        return ppo.Learner(params, opt_state, learner.finite), aux

    def epoch(learner, _):
        minibatches = jax.tree.map(
            lambda x: x.reshape((config.num_minibatches, -1) + x.shape[1:]), batch)
        return jax.lax.scan(minibatch_step, learner, minibatches)

    learner, aux = jax.lax.scan(epoch, learner, None, length=config.update_epochs)
    return learner, jax.tree.map(jnp.mean, aux)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.update_variants",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--updates", type=int, default=100, help="iterations per timed program")
    args = parser.parse_args()

    config = ppo.Config()
    parts = ppo.make_parts(config)
    state = jax.jit(lambda k: ppo.init(k, config))(jax.random.key(0))
    _, transitions, _, advantages, targets = jax.jit(
        lambda s: ppo.collect(s.rng, s.params, s.runner, config, parts))(state)
    batch = ppo.flatten_batch(transitions, advantages, targets)
    actions = parts.network.num_actions

    variants = {
        "rljax (networks.linear)": {},
        "flax Dense (x @ kernel + bias)": {"network": ForwardOnly(dense_forward(plain), actions)},
        "narrow heads only": {"network": ForwardOnly(dense_forward(narrow_only), actions)},
        "transposed weight gradient only": {"network": ForwardOnly(dense_forward(wide_only), actions)},
        "merged first layer": {"network": ForwardOnly(merged_first_layer, actions)},
        "stacked actor-critic": {"network": ForwardOnly(stacked, actions)},
        "block-diagonal actor-critic": {"network": ForwardOnly(block_diagonal, actions)},
        "no gradient clip": {"optimizer": optax.scale_by_adam(eps=config.adam_eps)},
        "no optimizer": {"optimizer": optax.identity()},
        "no shuffle": {"update": contiguous_update},
    }

    def program(network=None, optimizer=None, update=ppo.update):
        variant_parts = parts._replace(**{k: v for k, v in (("network", network), ("optimizer", optimizer))
                                          if v is not None})

        def run(state, batch):
            def body(learner, key):
                learner, losses = update(key, learner, batch, state.kl_beta, jnp.float32(2.5e-4),
                                         config, variant_parts)
                return learner, losses["policy_loss"]

            learner = ppo.Learner(state.params, variant_parts.optimizer.init(state.params),
                                  jnp.ones((), bool))
            return jax.lax.scan(body, learner, jax.random.split(state.rng, args.updates))[1]

        return jax.jit(run).lower(state, batch).compile()

    compiled = {name: program(**kw) for name, kw in variants.items()}
    losses = {name: fn(state, batch) for name, fn in compiled.items()}
    times = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, fn in compiled.items():
            start = time.perf_counter()
            jax.block_until_ready(fn(state, batch))
            times[name].append((time.perf_counter() - start) / args.updates)
    base = statistics.median(times["rljax (networks.linear)"])
    print(f"PPO update phase, CartPole defaults, 1 seed: median of {args.rounds} rounds of "
          f"{args.updates} iterations")
    for name in variants:
        median = statistics.median(times[name])
        gap = float(jnp.max(jnp.abs(losses[name] - losses["rljax (networks.linear)"])))
        print(f"  {name:34s} {median * 1e3:6.3f} ms per iteration  ({median / base:5.2f}x rljax's; "
              f"policy loss differs by at most {gap:.1e})")


if __name__ == "__main__":
    main()
