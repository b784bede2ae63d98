"""Running normalisation of observations and rewards (SB3's VecNormalize), inside the program.

Observations are standardised by a running mean and variance of every observation the policy
has acted in, `clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`. Rewards are divided by the
running standard deviation of each environment's discounted return
(`ret <- gamma * ret + r`, reset where an episode ends), `clip(r / sqrt(var_ret + 1e-8), -10,
10)`, without subtracting a mean. The statistics start as SB3's (mean 0, var 1, count 1e-4)
and merge each batch's moments exactly (Chan et al.'s parallel update), so after any number of
batches they are the mean and variance of the whole stream (with the 1e-4 pseudo-count).

The statistics are frozen for an iteration: its rollout and its updates normalise with the
statistics as they stood at the iteration's start, and the iteration's stream is merged in at
its end. (SB3 merges every step before normalising that step; Brax's PPO merges the rollout
before its updates. Frozen statistics keep the rollout's log-probabilities those of the policy
being updated.) `act` and `evaluate` read them and never change them.

How an algorithm adopts it (PPO, REINFORCE, SAC, TD3, DQN and PQN do; a few lines each):

1. Config: `normalize_observations: bool = static(False, normalize.OBSERVATIONS_DOC, BOOL)` and
   `normalize_rewards: bool = static(False, normalize.REWARDS_DOC, BOOL)`.
2. TrainState: a field `normalizer: Any`; `init` sets it to
   `normalize.init(config.normalize_observations, config.normalize_rewards, obs_shape, num_envs)`.
   A statistic that is off is None (no leaves), so with both off the state, the checkpoint and
   the compiled program are what they were without normalisation.
3. Wherever a network sees an observation (rollout policy, loss batch, bootstrap values, `act`):
   `normalize.observations(state.normalizer, obs)` (the identity when off).
4. Rewards for learning (not for metrics): `normalize.rewards(state.normalizer, rewards)`.
5. At the end of the iteration: `normalize.update(state.normalizer, obs [T, N, ...], rewards
   [T, N], done [T, N], gamma)`. An off-policy algorithm stores raw observations and rewards
   in its replay buffer and applies 3 and 4 at sampling time, with 5 fed each iteration's
   steps (`rljax.core.off_policy.normalize_batch`: SAC, TD3 and DQN).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

INITIAL_COUNT = 1e-4  # SB3's RunningMeanStd(epsilon=1e-4): the prior's pseudo-count
CLIP = 10.0  # SB3's clip_obs and clip_reward
EPSILON = 1e-8  # SB3's VecNormalize epsilon, under the square root

OBSERVATIONS_DOC = (
    "standardise observations by their running mean and variance (SB3's VecNormalize, clip 10; "
    "frozen in act/evaluate)"
)
REWARDS_DOC = (
    "divide rewards for learning by the running std of the discounted return (VecNormalize, "
    "clip 10; metrics and evaluation see the env's rewards)"
)


class RunningMeanStd(NamedTuple):
    """Mean and (population) variance of a stream of arrays of one shape."""

    mean: jax.Array  # float[*shape]
    var: jax.Array  # float[*shape]
    count: jax.Array  # float[]: items merged, plus INITIAL_COUNT


class ReturnStats(NamedTuple):
    """Each environment's running discounted return and the statistics of all of them."""

    returns: jax.Array  # float[N]: discounted return so far of the episode each env is in
    stats: RunningMeanStd  # shape (): of every value `returns` has taken


class Normalizer(NamedTuple):
    """The running statistics a TrainState carries; a statistic that is off is None."""

    obs: RunningMeanStd | None
    returns: ReturnStats | None


OFF = Normalizer(None, None)
"""The Normalizer of a run with both statistics off (no leaves)."""


def running_mean_std(shape: tuple[int, ...], dtype=None) -> RunningMeanStd:
    """SB3's starting statistics: mean 0, var 1, count INITIAL_COUNT (float of `dtype`,
    default the run's float)."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    return RunningMeanStd(
        mean=jnp.zeros(shape, dtype), var=jnp.ones(shape, dtype),
        count=jnp.asarray(INITIAL_COUNT, dtype),
    )


def merge(stats: RunningMeanStd, batch: jax.Array, mask: jax.Array | None = None) -> RunningMeanStd:
    """`stats` with the items of `batch` [*lead, *shape] merged in (those where `mask`
    bool[*lead] is True, default all), by the exact parallel update of the moments:

        n = n_a + n_b,  mean = mean_a + d·n_b/n,
        var = (var_a·n_a + var_b·n_b + d²·n_a·n_b/n) / n,   d = mean_b - mean_a.
    """
    lead = batch.ndim - stats.mean.ndim
    axes = tuple(range(lead))
    dtype = stats.mean.dtype
    batch = batch.astype(dtype)
    if mask is None:
        weight = jnp.ones(batch.shape[:lead], dtype)
    else:
        weight = mask.astype(dtype)
    weight = weight.reshape(weight.shape + (1,) * stats.mean.ndim)
    batch_count = jnp.sum(weight)
    safe = jnp.maximum(batch_count, 1.0)
    batch_mean = jnp.sum(weight * batch, axis=axes) / safe
    batch_var = jnp.sum(weight * jnp.square(batch - batch_mean), axis=axes) / safe
    total = stats.count + batch_count
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * batch_count / total
    m2 = stats.var * stats.count + batch_var * batch_count + jnp.square(delta) * stats.count * batch_count / total
    return RunningMeanStd(mean=mean, var=m2 / total, count=total)


def standardize(stats: RunningMeanStd, x: jax.Array, clip: float = CLIP) -> jax.Array:
    """clip((x - mean) / sqrt(var + EPSILON), -clip, clip), in x's dtype; x [..., *shape]."""
    z = (x - stats.mean) / jnp.sqrt(stats.var + EPSILON)
    return jnp.clip(z, -clip, clip).astype(x.dtype)


def init(observations_on: bool, rewards_on: bool, obs_shape: tuple[int, ...], num_envs: int) -> Normalizer:
    """The starting Normalizer: observation statistics of `obs_shape` and the return
    statistics of `num_envs` envs where on, None where off."""
    dtype = jnp.result_type(float)
    returns = None
    if rewards_on:
        returns = ReturnStats(jnp.zeros((num_envs,), dtype), running_mean_std((), dtype))
    return Normalizer(obs=running_mean_std(obs_shape, dtype) if observations_on else None, returns=returns)


def observations(normalizer: Normalizer, obs: jax.Array) -> jax.Array:
    """`obs` [..., *obs_shape] standardised by the frozen statistics; itself when off."""
    if normalizer.obs is None:
        return obs
    return standardize(normalizer.obs, obs)


def rewards(normalizer: Normalizer, reward: jax.Array) -> jax.Array:
    """`reward` [...] / sqrt(var_return + EPSILON), clipped to +-CLIP; itself when off."""
    if normalizer.returns is None:
        return reward
    scale = jnp.sqrt(normalizer.returns.stats.var + EPSILON)
    return jnp.clip(reward / scale, -CLIP, CLIP).astype(reward.dtype)


def discounted_running_returns(
    returns: jax.Array, reward: jax.Array, done: jax.Array, gamma: float | jax.Array
) -> tuple[jax.Array, jax.Array]:
    """VecNormalize's per-env return over T steps: ret_t = gamma·ret_{t-1} + r_t, then 0 where
    the episode ended at t. From `returns` [N] and `reward`, `done` [T, N]: (returns after the
    last step [N], every ret_t [T, N] before its reset)."""

    def step(ret, inputs):
        r, d = inputs
        ret = ret * gamma + r
        return jnp.where(d, 0.0, ret).astype(ret.dtype), ret

    return jax.lax.scan(step, returns, (reward.astype(returns.dtype), done))


def update(
    normalizer: Normalizer,
    obs: jax.Array,
    reward: jax.Array,
    done: jax.Array,
    gamma: float | jax.Array,
    mask: jax.Array | None = None,
) -> Normalizer:
    """The Normalizer after an iteration's stream: observations `obs` [T, N, *obs_shape] the
    policy acted in, the env's `reward` and `done` (terminated or truncated) [T, N]; with
    `mask` bool[T, N] only those steps count (the running returns still advance on every
    step). What is off stays None."""
    obs_stats = normalizer.obs
    if obs_stats is not None:
        obs_stats = merge(obs_stats, obs, mask)
    return_stats = normalizer.returns
    if return_stats is not None:
        last, every = discounted_running_returns(return_stats.returns, reward, done, gamma)
        return_stats = ReturnStats(last, merge(return_stats.stats, every, mask))
    return Normalizer(obs_stats, return_stats)


def restart_returns(normalizer: Normalizer) -> Normalizer:
    """The Normalizer with every env's running return at 0 (an algorithm whose iterations each
    start fresh episodes, as REINFORCE's, calls it around `update`)."""
    if normalizer.returns is None:
        return normalizer
    returns = normalizer.returns
    return normalizer._replace(returns=returns._replace(returns=jnp.zeros_like(returns.returns)))
