"""Every term and switch of PPO's loss and update, with the defaults' non-zero weights, against the
formulas written out in numpy: the entropy bonus (sign and weight), the value loss (weight and
clip), advantage standardisation, the ratio clip, and the update's gradient-norm clip (through two
Adam steps, where a clip changes the relative size of the steps).

The "network" is a table: its parameters are the logits and values themselves, so the expected
numbers need no network and the loss is exercised exactly as `ppo.ppo_loss` computes it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import ppo
from rljax.core.policies import Categorical

BASE = ppo.Config(num_envs=2, num_steps=2, num_minibatches=1, update_epochs=1, total_timesteps=4)


class TableNetwork:
    """`apply(params, obs) -> (logits [B, A], values [B])`: the parameters themselves."""

    num_actions = 3

    def apply(self, params, obs, method=None):
        return params["logits"], params["values"]


OBS = np.zeros((4, 1), np.float32)
ACTION = np.array([0, 2, 1, 0])
# ratios 1.5 (A > 0) and 0.6 (A < 0): the clip binds on both at eps 0.2, on neither at 0.5
OLD_LOG_PROB = np.log(np.array([0.2749, 0.3105, 0.3, 0.4], np.float32))
OLD_VALUE = np.array([1.0, 0.0, -1.0, 2.0], np.float32)
ADVANTAGE = np.array([1.0, -2.0, 0.5, 3.0], np.float32)
TARGET = np.array([1.5, -0.5, 0.0, 1.0], np.float32)
PARAMS = {
    "logits": np.array([[0.3, -0.2, 0.1], [0.0, 0.5, -0.5], [1.0, 0.2, 0.0], [-0.3, 0.3, 0.0]],
                       np.float32),
    "values": np.array([1.3, -0.4, -0.5, 2.1], np.float32),
}


def batch():
    return ppo.Batch(jnp.asarray(OBS), jnp.asarray(ACTION), jnp.asarray(OLD_LOG_PROB),
                     jnp.asarray(OLD_VALUE), None, jnp.asarray(ADVANTAGE), jnp.asarray(TARGET))


def formula_loss(xp, logits, values, rows, config):
    """(loss, entropy, value loss) of the samples `rows` from the formulas (the notes' L^CLIP, the
    peers' clipped value loss, the entropy bonus), in `xp` (numpy, or jax.numpy to differentiate);
    `logits` [len(rows), A] and `values` [len(rows)] are the network's outputs on those rows."""
    log_p = logits - xp.log(xp.exp(logits).sum(-1, keepdims=True))
    ratio = xp.exp(log_p[xp.arange(len(rows)), ACTION[rows]] - OLD_LOG_PROB[rows])
    adv = ADVANTAGE[rows].astype(np.float64)
    if config.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    eps = config.clip_eps
    if config.objective == "clip":
        surrogate = xp.minimum(ratio * adv, xp.clip(ratio, 1 - eps, 1 + eps) * adv).mean()
    else:
        surrogate = (ratio * adv).mean()
    target, old_value = TARGET[rows], OLD_VALUE[rows]
    unclipped = (values - target) ** 2
    if config.clip_value_loss:
        clipped = old_value + xp.clip(values - old_value, -eps, eps)
        value_loss = 0.5 * xp.maximum(unclipped, (clipped - target) ** 2).mean()
    else:
        value_loss = 0.5 * unclipped.mean()
    entropy = -(xp.exp(log_p) * log_p).sum(-1).mean()
    return -surrogate + config.vf_coef * value_loss - config.ent_coef * entropy, entropy, value_loss


def numpy_loss(params, config):
    """`formula_loss` of every sample of the table in float64 numpy."""
    return formula_loss(np, np.asarray(params["logits"], np.float64),
                        np.asarray(params["values"], np.float64), np.arange(4), config)


CASES = {
    "defaults": {},
    "entropy bonus weighted 0.5": {"ent_coef": 0.5},
    "value loss weighted 2": {"vf_coef": 2.0},
    "value loss unclipped": {"clip_value_loss": False},
    "advantages as they are": {"normalize_advantages": False},
    "wider ratio clip": {"clip_eps": 0.5},
    "no clip objective": {"objective": "none"},
}


@pytest.mark.parametrize("overrides", CASES.values(), ids=CASES.keys())
def test_the_loss_and_its_parts_match_the_formulas(overrides):
    config = dataclasses.replace(BASE, **overrides)
    loss, aux = ppo.ppo_loss(jax.tree.map(jnp.asarray, PARAMS), batch(), jnp.float32(0.0), config,
                             TableNetwork(), Categorical(3))
    expected, entropy, value_loss = numpy_loss(PARAMS, config)
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5)
    np.testing.assert_allclose(float(aux["entropy"]), entropy, rtol=1e-5)
    np.testing.assert_allclose(float(aux["value_loss"]), value_loss, rtol=1e-5)


def test_the_cases_tell_every_term_apart():
    """Each switch moves the loss at these numbers, so a switch the loss ignored would fail."""
    losses = {name: numpy_loss(PARAMS, dataclasses.replace(BASE, **o))[0] for name, o in CASES.items()}
    assert len({round(v, 6) for v in losses.values()}) == len(losses), losses


def numpy_adam_steps(gradients, lr, max_grad_norm, b1=0.9, b2=0.999, eps=1e-5):
    """Parameter changes of successive Adam steps (optax's scale_by_adam, bias-corrected) on
    flat gradients, each first scaled to global norm at most `max_grad_norm`."""
    m = v = 0.0
    changes = []
    for t, g in enumerate(gradients, start=1):
        norm = np.sqrt(sum(np.sum(x**2) for x in g))
        g = np.concatenate([x.ravel() for x in g]) * min(1.0, max_grad_norm / norm)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g**2
        changes.append(-lr * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps))
    return changes


@pytest.mark.parametrize("max_grad_norm", [0.05, 100.0])
def test_the_update_clips_the_gradient_norm_before_adam(max_grad_norm):
    """Two minibatches, so two Adam steps: the clip changes the second step's size relative to
    the first (one Adam step alone does not see a gradient's scale)."""
    config = dataclasses.replace(BASE, num_minibatches=2, max_grad_norm=max_grad_norm,
                                 normalize_advantages=False)
    # one shared row of logits and one value for every sample, so both minibatches move them
    params = {"logits": jnp.asarray(PARAMS["logits"][:1]), "values": jnp.asarray(PARAMS["values"][:1])}

    class SharedRow(TableNetwork):
        def apply(self, params, obs, method=None):
            n = obs.shape[0]
            return (jnp.broadcast_to(params["logits"], (n, 3)), jnp.broadcast_to(params["values"], (n,)))

    # make_parts' optimizer for this config, with the table in place of the actor-critic
    parts = ppo.make_parts(config)._replace(network=SharedRow(), head=Categorical(3))
    learner = ppo.Learner(params, parts.optimizer.init(params), jnp.array(True))
    key = jax.random.key(0)
    new, _ = ppo.update(key, learner, batch(), jnp.float32(0.0), jnp.float32(0.1), config, parts)
    # the order update visits the samples in: the permutation it draws from the same key
    order = np.asarray(jax.random.permutation(jax.random.split(key, 1)[0], 4)).reshape(2, 2)

    def minibatch_grads(p, rows):
        def loss(p):
            logits = jnp.broadcast_to(p["logits"], (len(rows), 3))
            return formula_loss(jnp, logits, jnp.broadcast_to(p["values"], (len(rows),)), rows, config)[0]
        g = jax.grad(loss)(p)
        return [np.asarray(g["logits"], np.float64), np.asarray(g["values"], np.float64)]

    g1 = minibatch_grads(params, order[0])
    changes = numpy_adam_steps([g1], 0.1, max_grad_norm)
    after_first = {"logits": params["logits"] + changes[0][:3].reshape(1, 3).astype(np.float32),
                   "values": params["values"] + changes[0][3:].astype(np.float32)}
    g2 = minibatch_grads(after_first, order[1])
    changes = numpy_adam_steps([g1, g2], 0.1, max_grad_norm)
    expected = np.concatenate([np.asarray(params["logits"]).ravel(), np.asarray(params["values"])])
    expected = expected + changes[0] + changes[1]
    got = np.concatenate([np.asarray(new.params["logits"]).ravel(), np.asarray(new.params["values"])])
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)
    unclipped = numpy_adam_steps([g1, g2], 0.1, np.inf)
    if max_grad_norm < 1:  # the clip is active here: ignoring it would give another update
        assert not np.allclose(changes[1], unclipped[1], rtol=1e-3), "the clip changes nothing here"
