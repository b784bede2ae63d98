"""REINFORCE's update with its defaults' switches on (return standardisation, the learned
baseline, the textbook's gamma^t weighting, the entropy bonus), against the estimator written out
in numpy: the policy loss, the value loss and the policy gradient of `loss_gradients`. The
networks' outputs come from the networks; what is checked is how the update combines them."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import reinforce

BASE = reinforce.Config(env_id="CartPole-v1", num_envs=3, total_timesteps=3 * 500,
                        policy_hidden=(8,), value_hidden=(8,), bootstrap_truncation=False)

CASES = {
    "defaults": {},
    "returns as they are": {"normalize_returns": False},
    "no gamma^t weighting": {"discount_weighting": False},
    "entropy bonus 0.5": {"ent_coef": 0.5},
    "no baseline": {"baseline": "none"},
    "gamma 0.9": {"gamma": 0.9},
}


@pytest.fixture(scope="module")
def episodes():
    parts = reinforce.make_parts(BASE)
    state = reinforce.init(jax.random.key(0), BASE)
    batch = jax.jit(lambda k, p: reinforce.collect_episodes(k, BASE, p, parts.env, parts.env_params))(
        jax.random.key(1), state.params["policy"])
    return parts, state.params, batch


def expected(parts, params, batch, config):
    """(policy loss, value loss, policy gradient) from the estimator's formula, in jnp float32
    written here, not taken from rljax: G_t from the rewards (at the discount the episodes were
    collected with, BASE's), w = G - V, standardised over the real steps,
    L = -(1/N) sum mask gamma^t w log pi, minus ent_coef (1/N) sum mask H."""
    mask = np.asarray(batch.mask)
    reward = np.asarray(batch.reward, np.float64)
    T, N = mask.shape
    returns = np.zeros((T, N))
    running = np.zeros(N)
    for t in reversed(range(T)):
        running = np.where(mask[t], reward[t] + float(BASE.gamma) * running, 0.0)
        returns[t] = running
    np.testing.assert_allclose(np.where(mask, batch.returns, 0.0), returns, rtol=1e-5)
    count = mask.sum()
    if config.baseline == "value":
        values = np.asarray(parts.value.apply(params["value"], batch.obs), np.float64)
        value_loss = np.sum(np.where(mask, (values - returns) ** 2, 0.0)) / count
        weights = returns - values
    else:
        value_loss, weights = 0.0, returns
    if config.normalize_returns:
        mean = weights[mask].mean()
        weights = (weights - mean) / (np.sqrt(((weights[mask] - mean) ** 2).mean()) + 1e-8)
    if config.discount_weighting:
        weights = weights * (float(config.gamma) ** np.arange(T))[:, None]
    weights = jnp.asarray(weights, jnp.float32)

    def total(policy_params):
        logits = parts.policy.apply(policy_params, batch.obs)
        log_p = jax.nn.log_softmax(logits)
        chosen = jnp.take_along_axis(log_p, batch.action[..., None], axis=-1)[..., 0]
        loss = -jnp.sum(jnp.where(mask, weights * chosen, 0.0)) / N
        entropy = -jnp.sum(jnp.exp(log_p) * log_p, axis=-1)
        return loss - config.ent_coef * jnp.sum(jnp.where(mask, entropy, 0.0)) / N, loss

    (_, loss), grads = jax.value_and_grad(total, has_aux=True)(params["policy"])
    return float(loss), value_loss, grads


@pytest.mark.parametrize("overrides", CASES.values(), ids=CASES.keys())
def test_the_update_combines_returns_baseline_weighting_and_bonus_as_the_estimator(episodes, overrides):
    parts, params, batch = episodes
    config = dataclasses.replace(BASE, **overrides)
    if config.baseline == "none":
        params = {"policy": params["policy"]}
    got = reinforce.loss_gradients(params, batch, config, parts.env, parts.env_params)
    loss, value_loss, grads = expected(parts, params, batch, config)
    np.testing.assert_allclose(float(got.policy_loss), loss, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(float(got.value_loss), value_loss, rtol=2e-4)
    chex.assert_trees_all_close(jax.tree.map(np.asarray, got.policy_grads),
                                jax.tree.map(np.asarray, grads), rtol=2e-3, atol=1e-6)


def test_the_cases_tell_every_switch_apart(episodes):
    parts, params, batch = episodes
    gradients = {}
    for name, overrides in CASES.items():
        config = dataclasses.replace(BASE, **overrides)
        p = params if config.baseline == "value" else {"policy": params["policy"]}
        gradients[name] = np.concatenate([np.ravel(g) for g in jax.tree.leaves(expected(parts, p, batch, config)[2])])
    names = list(gradients)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not np.allclose(gradients[a], gradients[b], rtol=1e-3), (a, b)
