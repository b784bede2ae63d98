"""The divergence rule, for every algorithm: an iteration whose update is not finite leaves what the
run learns (parameters, optimizer state, the Q table) as it was at the end of the iteration
before, not as it was at the start of the run, sets `diverged`, and every later iteration keeps
it so. The update is poisoned with a NaN discount, a leaf every algorithm has: every TD target,
return and advantage it touches is NaN, so the loss (or the table) is."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from rljax import algos
from rljax.algos import ppo
from tiny import raw, tiny_config

NAMES = algos.algorithm_names()


def learned(state):
    """What a run learns: its parameters (the Q table) and optimizer states. (DQN's target
    network is not in it: a sync copies the kept online parameters, as the rule intends.)"""
    return {name: getattr(state, name) for name in ("params", "opt_state", "value_opt_state", "q_table")
            if name in {f.name for f in dataclasses.fields(state)}}


def poisoned_run(module, state, config, num_iterations, field="gamma", value=jnp.nan):
    """`module.run` with `field` (gamma) set to `value` (NaN): built inside the trace, where
    Config checks skip tracers."""

    def run(state, poison):
        return module.run(state, dataclasses.replace(config, **{field: poison}), num_iterations)

    return jax.jit(run)(state, jnp.asarray(value, jnp.result_type(float)))


@pytest.mark.parametrize("name", NAMES)
def test_a_non_finite_update_keeps_the_previous_iterations_state_for_good(name):
    module = algos.get(name)
    # Q-learning's table moves from the first step only where Q starts off the rewards' scale
    config = tiny_config(name, **({"initial_q": 0.5} if name == "q_learning" else {}))
    run = jax.jit(module.run, static_argnums=2)
    initial = module.init(jax.random.key(0), config)
    # enough iterations for learning to have started (DQN's learning_starts) and moved the state,
    # one at a time: the one-iteration program below is then the only one compiled
    before = initial
    for _ in range(config.num_iterations - 1):
        before, _ = run(before, config, 1)
    assert not bool(before.diverged)
    changed = jax.tree.leaves(jax.tree.map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))),
        raw(learned(before)), raw(learned(initial))))
    assert any(changed), "the iterations before the poisoned one changed nothing"

    after, metrics = poisoned_run(module, before, config, 1)
    assert bool(after.diverged) and bool(metrics["diverged"][-1])
    chex.assert_trees_all_equal(raw(learned(after)), raw(learned(before)))
    chex.assert_tree_all_finite(learned(after))

    # sticky: healthy iterations afterwards do not update either
    later, metrics = run(after, config, 1)
    assert bool(later.diverged) and bool(metrics["diverged"][-1])
    chex.assert_trees_all_equal(raw(learned(later)), raw(learned(before)))


# Those whose gradient steps go through core.training.guarded_gradient_step, which checks the
# loss and gradients only: with a finite step size, finite gradients give finite Adam updates.
CHECKS_LOSS_AND_GRADIENTS_ONLY = {"dqn", "sac", "td3"}
# PPO's update: one gradient step, so that step's loss and gradients are finite and only the new
# parameters are not (with more, the next step's loss is already non-finite).
ONE_GRADIENT_STEP = {"ppo": {"update_epochs": 1, "num_minibatches": 1},
                     "q_learning": {"initial_q": 0.5}}


@pytest.mark.parametrize("name", NAMES)
def test_an_update_that_overflows_the_parameters_alone_is_discarded(name):
    """An infinite step size: the loss and gradients, computed at the old parameters, are
    finite; only the new parameters are not, so a rule that checks them must discard it."""
    if name in CHECKS_LOSS_AND_GRADIENTS_ONLY:
        pytest.skip("guarded_gradient_step's rule: finite step size assumed (core/training.py)")
    module = algos.get(name)
    config = tiny_config(name, **ONE_GRADIENT_STEP.get(name, {}))
    assert "learning_rate" in config.leaf_fields
    run = jax.jit(module.run, static_argnums=2)
    before, _ = run(module.init(jax.random.key(0), config), config, config.num_iterations - 1)
    after, metrics = poisoned_run(module, before, config, 1, "learning_rate", jnp.inf)
    assert bool(after.diverged) and bool(metrics["diverged"][-1])
    chex.assert_trees_all_equal(raw(learned(after)), raw(learned(before)))


def first_gradients(state, config):
    """PPO's gradients of the first iteration's first (only) minibatch step, at `state`."""
    parts = ppo.make_parts(config)

    def gradients(state):
        _, rollout_key, _ = jax.random.split(state.rng, 3)  # the split `ppo.iterate` makes
        _, transitions, _, advantages, targets = ppo.collect(rollout_key, state.params,
                                                             state.runner, config, parts)
        batch = ppo.flatten_batch(transitions, advantages, targets)
        return jax.grad(lambda p: ppo.ppo_loss(p, batch, state.kl_beta, config, parts.network,
                                               parts.head)[0])(state.params)

    return jax.jit(gradients)(state)


def test_a_ppo_step_whose_loss_overflows_while_its_gradients_stay_finite_is_discarded():
    """Probe-ConstantReward's one-step episodes scaled to rewards of 2e19: the squared value error
    (4e38) overflows float32 (3.4e38), while vf_coef 1e-12 keeps its gradient near 4e7 and the
    advantages, all equal, standardise to 0. The loss is inf, every gradient and Adam's step are
    finite, so only the rule's check of the loss can discard the update."""
    config = ppo.Config(env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4,
                        num_minibatches=1, update_epochs=1, total_timesteps=8, actor_hidden=(4,),
                        critic_hidden=(4,), reward_scale=2e19, vf_coef=1e-12)
    state = ppo.init(jax.random.key(0), config)
    after, metrics = jax.jit(ppo.run, static_argnums=2)(state, config, 1)
    assert np.isinf(metrics["value_loss"][0])
    grads = first_gradients(state, config)
    chex.assert_tree_all_finite(grads)
    assert bool(after.diverged)
    chex.assert_trees_all_equal(raw(learned(after)), raw(learned(state)))


def test_a_ppo_step_whose_gradient_norm_overflows_while_its_loss_stays_finite_is_discarded():
    """One step of one env, rewarded 1.73e19, vf_coef 1: the value error d = 1.73e19 gives a
    finite loss (0.5 d^2 = 1.5e38, below float32's 3.4e38) and finite gradient entries (the value head's
    bias: d), but their global norm overflows (d^2 = 3e38 from that bias, plus the hidden
    biases'): the rule reads the norm, so the update is discarded."""
    config = ppo.Config(env_id="Probe-ConstantReward-v0", num_envs=1, num_steps=1,
                        num_minibatches=1, update_epochs=1, total_timesteps=1, actor_hidden=(4,),
                        critic_hidden=(4,), reward_scale=1.73e19, vf_coef=1.0)
    state = ppo.init(jax.random.key(0), config)
    after, metrics = jax.jit(ppo.run, static_argnums=2)(state, config, 1)
    assert np.isfinite(metrics["value_loss"][0])
    grads = first_gradients(state, config)
    chex.assert_tree_all_finite(grads)
    assert np.isinf(optax.tree.norm(grads))
    assert bool(after.diverged)
    chex.assert_trees_all_equal(raw(learned(after)), raw(learned(state)))
