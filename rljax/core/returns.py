"""Discounted returns-to-go, GAE(gamma, lambda) and Q(lambda) targets as reverse `lax.scan`s,
and what is done to them after: standardising (over a whole batch, or its masked entries), and,
for whole episodes (REINFORCE's), the mask of each env's first episode and the bootstrap of a
time-limit cut.

Terminated and truncated stay apart: at a termination a target bootstraps from 0, at a
time-limit truncation (and at the end of the rollout) from V(next observation), and no
recursion ever crosses an episode boundary. Leading axes are [T, N].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _cut(terminated: jax.Array, truncated: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(episode ended at t, bootstrap allowed at t), with the rollout's last step a cut."""
    done = jnp.logical_or(terminated, truncated)
    done = done.at[-1].set(True)  # the rollout ends: nothing after T-1 belongs to this batch
    return done, jnp.logical_not(terminated)


def discounted_returns(
    rewards: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    next_values: jax.Array,
    gamma: float | jax.Array,
) -> jax.Array:
    """Returns-to-go G_t, float[T, N].

        G_t = r_t + gamma * (1 - terminated_t) * (cut_t ? next_values_t : G_{t+1}),
        cut_t = terminated_t or truncated_t or t = T-1.

    `next_values` [T, N] is V(next observation) (the final observation before an auto-reset);
    pass zeros for a pure Monte-Carlo return that never bootstraps.
    """
    done, bootstrap = _cut(terminated, truncated)

    def backward(next_return, inputs):
        reward, done_t, bootstrap_t, next_value = inputs
        following = jnp.where(done_t, next_value, next_return)
        g = reward + gamma * jnp.where(bootstrap_t, following, 0.0)
        return g, g

    _, returns = jax.lax.scan(
        backward,
        jnp.zeros_like(rewards[0]),
        (rewards, done, bootstrap, next_values.astype(rewards.dtype)),
        reverse=True,
    )
    return returns


def gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: float | jax.Array,
    gae_lambda: float | jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimates and value targets, each float[T, N].

        delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
        A_t     = delta_t + gamma * lambda * (1 - cut_t) * A_{t+1}
        target_t = A_t + values_t

    with cut_t = terminated_t or truncated_t or t = T-1. `values` [T, N] is V(obs_t) and
    `next_values` [T, N] is V(next observation before any auto-reset), so a truncated step's
    target is r + gamma * V(final observation) and a terminated step's is r.
    """
    done, bootstrap = _cut(terminated, truncated)
    deltas = rewards + gamma * jnp.where(bootstrap, next_values, 0.0) - values

    def backward(next_advantage, inputs):
        delta, done_t = inputs
        advantage = delta + gamma * gae_lambda * jnp.where(done_t, 0.0, next_advantage)
        return advantage, advantage

    _, advantages = jax.lax.scan(
        backward, jnp.zeros_like(deltas[0]), (deltas, done), reverse=True
    )
    return advantages, advantages + values


def q_lambda_returns(
    rewards: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    next_max_q: jax.Array,
    gamma: float | jax.Array,
    lam: float | jax.Array,
) -> jax.Array:
    """Peng's Q(lambda) targets G_t (PQN's, purejaxql's `_get_target`), float[T, N]:

        G_t = r_t + gamma * (1 - terminated_t) * (cut_t ? M_t : (1 - lambda) M_t + lambda G_{t+1}),
        cut_t = terminated_t or truncated_t or t = T-1,

    `next_max_q` [T, N] is M_t = max_a Q(next observation of step t, a) (the final observation
    before an auto-reset), so a truncated step bootstraps from max Q there, a terminated one
    from 0, and no return crosses an episode boundary. lambda = 0 is the one-step target
    r + gamma max Q; lambda = 1 the discounted return to the cut, bootstrapped there.
    """
    done, bootstrap = _cut(terminated, truncated)

    def backward(next_return, inputs):
        reward, done_t, bootstrap_t, next_q = inputs
        following = jnp.where(done_t, next_q, next_q + lam * (next_return - next_q))
        g = reward + gamma * jnp.where(bootstrap_t, following, 0.0)
        return g, g

    _, returns = jax.lax.scan(
        backward,
        jnp.zeros_like(rewards[0]),
        (rewards, done, bootstrap, next_max_q.astype(rewards.dtype)),
        reverse=True,
    )
    return returns


def standardize(x: jax.Array) -> jax.Array:
    """(x - mean x) / (std x + 1e-8) over all of `x` (a minibatch's advantages), float[...]."""
    return (x - x.mean()) / (x.std() + 1e-8)


def masked_standardise(x: jax.Array, mask: jax.Array) -> jax.Array:
    """(x - mean) / (std + 1e-8) with mean and std over the entries where `mask` is True."""
    count = jnp.maximum(jnp.sum(mask), 1)
    mean = jnp.sum(jnp.where(mask, x, 0.0)) / count
    var = jnp.sum(jnp.where(mask, (x - mean) ** 2, 0.0)) / count
    return (x - mean) / (jnp.sqrt(var) + 1e-8)


def alive_mask(terminated: jax.Array, truncated: jax.Array) -> jax.Array:
    """bool[T, N]: step t belongs to the env's first episode (it has not ended before t)."""
    done = jnp.logical_or(terminated, truncated).astype(jnp.int32)
    ended_before = jnp.cumsum(done, axis=0) - done
    return ended_before == 0


def bootstrapped_returns(
    returns: jax.Array, reached_limit: jax.Array, final_values: jax.Array, gamma: float | jax.Array
) -> jax.Array:
    """float[T, N]: `returns` (Monte-Carlo, [T, N]) plus gamma^(T-t) * final_values[n] in the
    columns whose episode was cut by the time limit (`reached_limit`, bool[N]); others unchanged.
    """
    num_steps = returns.shape[0]
    steps_to_cut = jnp.arange(num_steps, 0, -1, dtype=returns.dtype)  # T - t
    tail = jnp.where(reached_limit, final_values, 0.0).astype(returns.dtype)
    return returns + (gamma ** steps_to_cut)[:, None] * tail[None, :]
