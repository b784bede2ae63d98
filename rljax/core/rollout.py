"""N vmapped environments x T steps under a policy, as one `lax.scan`, and episode bookkeeping.

Shapes: T = steps, N = environments. Every algorithm collects experience through here.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

# policy(params, obs [N, *obs_shape], key) -> (action [N] or [N, d], extras pytree, leading N)
Policy = Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, Any]]
# action_to_env(action) -> the action the env is stepped with (e.g. a Box action clipped)
ActionToEnv = Callable[[jax.Array], jax.Array]


class Transition(NamedTuple):
    """One step of N environments; stacked by `rollout` to leading axes [T, N]."""

    obs: jax.Array  # [T, N, *obs_shape] observation the action was chosen in
    action: jax.Array  # the policy's action: int32[T, N] (Discrete) or float[T, N, d] (Box, unclipped)
    reward: jax.Array  # [T, N] float
    terminated: jax.Array  # [T, N] bool: a true end; targets do not bootstrap
    truncated: jax.Array  # [T, N] bool: a time-limit cut; targets bootstrap from next_obs
    next_obs: jax.Array  # [T, N, *obs_shape] observation reached, before any auto-reset
    extras: Any  # the policy's extras (log-prob, value, ...), leaves [T, N, ...]


class EpisodeTracker(NamedTuple):
    """Return and length of the episode each environment is in, across auto-resets."""

    running_return: jax.Array  # [N] float: undiscounted return so far
    running_length: jax.Array  # [N] int32: steps so far


class CompletedEpisodes(NamedTuple):
    """Episodes that ended at each step: entries are meaningful only where `done` is True."""

    done: jax.Array  # [T, N] bool: an episode ended at this step (terminated or truncated)
    returns: jax.Array  # [T, N] float: its undiscounted return
    lengths: jax.Array  # [T, N] int32: its length


class EnvRunner(NamedTuple):
    """What a rollout carries from one call to the next: env states, current obs, trackers."""

    env_state: Any  # the env's state pytree, leaves [N, ...]
    obs: jax.Array  # [N, *obs_shape]
    episodes: EpisodeTracker


def init_runner(key: jax.Array, env: Any, env_params: Any, num_envs: int) -> EnvRunner:
    """Reset `num_envs` environments with independent keys; returns the first `EnvRunner`."""
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(key, num_envs), env_params
    )
    reward_dtype = jnp.result_type(float)
    tracker = EpisodeTracker(
        running_return=jnp.zeros((num_envs,), reward_dtype),
        running_length=jnp.zeros((num_envs,), jnp.int32),
    )
    return EnvRunner(env_state=env_state, obs=obs, episodes=tracker)


def step_envs(
    key: jax.Array,
    runner: EnvRunner,
    action: jax.Array,
    env: Any,
    env_params: Any,
    action_to_env: ActionToEnv | None = None,
) -> tuple[EnvRunner, Transition, CompletedEpisodes]:
    """Step N environments once with `action` [N, ...]; auto-resets where an episode ended.

    The envs receive `action_to_env(action)` (default: `action` itself) and the Transition
    records `action` as given. Returns the new runner, the Transition (leaves [N, ...],
    `extras` None) and the episodes completed at this step (leaves [N]). From
    STEP_BATCH_MIN_ENVS of rljax's envs on, on a CPU, through `env.step_batch`.
    """
    num_envs = runner.obs.shape[0]
    return step_envs_drawn(
        jax.random.split(key, num_envs), None, runner, action, env, env_params, action_to_env
    )


# From this many environments on, on a CPU, rljax's environments draw an auto-reset state only
# for the envs whose episode ended (`env.step_batch`), instead of one for every env at every
# step drawn ahead of the rollout; below it the one vectorized draw ahead is faster
# (`python -m benchmarks.env_throughput --reset-crossover`, benchmarks/README.md section 9).
RESETS_WHERE_DONE_MIN_ENVS = 256
# A step at a time (`step_envs`: evaluation, Q-learning) nothing is drawn ahead, and
# `env.step_batch` is faster than `vmap(env.step)` from a handful of envs on
# (results/env_step_batch_small.json, benchmarks/README.md section 9).
STEP_BATCH_MIN_ENVS = 4


def _has_method(env: Any, name: str) -> bool:
    # The class, not the instance: a wrapper that forwards attributes to an inner rljax env
    # must keep its own `step`.
    return callable(getattr(type(env), name, None))


def draws_resets_where_done(env: Any, num_envs: int, min_envs: int | None = None) -> bool:
    """Whether N = `num_envs` envs are stepped with `env.step_batch` (resets drawn only where
    an episode ended): an rljax env, at least `min_envs` (default RESETS_WHERE_DONE_MIN_ENVS)
    of them, on a CPU. On an accelerator the random numbers are cheap and a data-dependent
    loop at every step may not be (untested: no GPU was at hand), so it is not used there."""
    if min_envs is None:
        min_envs = RESETS_WHERE_DONE_MIN_ENVS
    return (
        _has_method(env, "step_batch")
        and num_envs >= min_envs
        and jax.default_backend() == "cpu"
    )


def draw_env_randomness(keys: jax.Array, env: Any, env_params: Any) -> tuple[jax.Array, Any]:
    """What stepping envs with `keys` [..., N] will draw, drawn now: (step keys, resets).

    For fewer than RESETS_WHERE_DONE_MIN_ENVS of rljax's environments (their class has
    `draw_resets`) the auto-reset states are drawn for every key in one vectorized call; for
    more, and for any other env (a gymnax env, a wrapper that forwards attributes to an inner
    env: it must keep its own `step`), the keys are returned as they are and resets is None.
    Feed the slices to `step_envs_drawn`.
    """
    if _has_method(env, "draw_resets") and not draws_resets_where_done(env, keys.shape[-1]):
        return env.draw_resets(keys, env_params)
    return keys, None


def step_envs_drawn(
    step_keys: jax.Array,
    resets: Any,
    runner: EnvRunner,
    action: jax.Array,
    env: Any,
    env_params: Any,
    action_to_env: ActionToEnv | None = None,
) -> tuple[EnvRunner, Transition, CompletedEpisodes]:
    """`step_envs` with the randomness drawn ahead by `draw_env_randomness` (slices [N]);
    with `resets` None the envs draw their auto-resets from `step_keys` themselves: `step`, or
    `step_batch` from STEP_BATCH_MIN_ENVS of rljax's envs on, on a CPU (`draw_env_randomness`
    leaves resets None for rljax's envs only from RESETS_WHERE_DONE_MIN_ENVS on)."""
    env_action = action if action_to_env is None else action_to_env(action)
    if resets is None and draws_resets_where_done(env, step_keys.shape[0], STEP_BATCH_MIN_ENVS):
        stepped = env.step_batch(step_keys, runner.env_state, env_action, env_params)
    elif resets is None:
        stepped = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            step_keys, runner.env_state, env_action, env_params
        )
    else:
        stepped = jax.vmap(env.step_with_reset, in_axes=(0, 0, 0, None, 0))(
            step_keys, runner.env_state, env_action, env_params, resets
        )
    return _advance(runner, action, stepped)


def _advance(runner: EnvRunner, action: jax.Array, stepped) -> tuple[EnvRunner, Transition, CompletedEpisodes]:
    """The runner, Transition and completed episodes after N envs returned `stepped`."""
    obs, env_state, reward, terminated, truncated, info = stepped
    done = jnp.logical_or(terminated, truncated)
    episode_return = runner.episodes.running_return + reward
    episode_length = runner.episodes.running_length + 1
    tracker = EpisodeTracker(
        running_return=jnp.where(done, 0.0, episode_return).astype(episode_return.dtype),
        running_length=jnp.where(done, 0, episode_length),
    )
    transition = Transition(
        obs=runner.obs,
        action=action,
        reward=reward,
        terminated=terminated,
        truncated=truncated,
        next_obs=info["final_observation"],
        extras=None,
    )
    completed = CompletedEpisodes(done=done, returns=episode_return, lengths=episode_length)
    return EnvRunner(env_state=env_state, obs=obs, episodes=tracker), transition, completed


def rollout(
    key: jax.Array,
    runner: EnvRunner,
    policy: Policy,
    policy_params: Any,
    env: Any,
    env_params: Any,
    num_steps: int,
    action_to_env: ActionToEnv | None = None,
    policy_noise: Callable[[jax.Array], Any] | None = None,
) -> tuple[EnvRunner, Transition, CompletedEpisodes]:
    """Run `num_steps` steps of N environments under `policy` as one `lax.scan`.

    The envs are stepped with `action_to_env(action)` while the Transition keeps the policy's
    own action (a policy head's `to_env`: a Gaussian sample is clipped to the Box bounds for
    the env, and its log-prob stays that of the unclipped sample). Returns the final runner,
    a `Transition` with leaves [T, N, ...] and the `CompletedEpisodes` with leaves [T, N].

    Randomness is drawn before the scan, for all T steps at once: the per-step keys, the
    envs' auto-reset states (`draw_resets`, for fewer than RESETS_WHERE_DONE_MIN_ENVS of
    rljax's environments; from there on only the resets that happen are drawn, in the
    scan, `env.step_batch`) and, with
    `policy_noise(key) -> noise`, the policy's noise, which `policy` then receives in place
    of its key. On a CPU every random draw is a small loop of its own, so one vectorized draw
    per rollout instead of several per step is most of a rollout's time; the trajectory is
    the one that stepping `env.step` with the same keys gives.
    """
    num_envs = runner.obs.shape[0]
    policy_keys, env_keys = jax.vmap(jax.random.split, out_axes=1)(
        jax.random.split(key, num_steps)
    )
    env_keys = jax.vmap(lambda k: jax.random.split(k, num_envs))(env_keys)  # [T, N]
    policy_inputs = policy_keys if policy_noise is None else jax.vmap(policy_noise)(policy_keys)
    env_keys, resets = draw_env_randomness(env_keys, env, env_params)

    def one_step(runner: EnvRunner, inputs):
        policy_input, step_keys, reset = inputs
        action, extras = policy(policy_params, runner.obs, policy_input)
        runner, transition, completed = step_envs_drawn(
            step_keys, reset, runner, action, env, env_params, action_to_env
        )
        return runner, (transition._replace(extras=extras), completed)

    runner, (transitions, completed) = jax.lax.scan(
        one_step, runner, (policy_inputs, env_keys, resets)
    )
    return runner, transitions, completed


def mean_completed(
    completed: CompletedEpisodes, previous_return: jax.Array, previous_length: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Mean return and length of the episodes that ended in `completed` (any leading shape).

    Where none ended, the previous values are kept (the metric convention of DESIGN.md).
    """
    count = jnp.sum(completed.done)
    total_return = jnp.sum(jnp.where(completed.done, completed.returns, 0.0))
    total_length = jnp.sum(jnp.where(completed.done, completed.lengths, 0))
    safe = jnp.maximum(count, 1)
    mean_return = jnp.where(count > 0, total_return / safe, previous_return)
    mean_length = jnp.where(count > 0, total_length / safe, previous_length)
    return mean_return.astype(jnp.result_type(float)), mean_length.astype(jnp.result_type(float))
