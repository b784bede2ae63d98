"""Evaluation episodes for any trained agent: N complete episodes in parallel, one program."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from rljax.core.rollout import init_runner, step_envs

# act(params, obs [N, *obs_shape], key) -> env action int32[N] or float[N, d] (already clipped)
Act = Callable[[Any, jax.Array, jax.Array], jax.Array]


def episode_returns(
    key: jax.Array,
    act: Act,
    params: Any,
    env: Any,
    env_params: Any,
    num_episodes: int,
    max_steps: int | None = None,
) -> jax.Array:
    """Undiscounted returns float[num_episodes] of complete episodes under `act`.

    Each of `num_episodes` environments plays exactly one episode from a fresh reset; steps
    after its end are ignored. `max_steps` defaults to `env_params.max_steps_in_episode`
    (the time limit guarantees every episode completes). Jittable and vmappable over params.
    """
    if max_steps is None:
        max_steps = int(env_params.max_steps_in_episode)
    reset_key, run_key = jax.random.split(key)
    runner = init_runner(reset_key, env, env_params, num_episodes)
    dtype = jnp.result_type(float)

    def one_step(carry, step_key):
        runner, totals, finished = carry
        act_key, env_key = jax.random.split(step_key)
        action = act(params, runner.obs, act_key)
        runner, transition, completed = step_envs(env_key, runner, action, env, env_params)
        totals = totals + jnp.where(finished, 0.0, transition.reward)
        finished = jnp.logical_or(finished, completed.done)
        return (runner, totals, finished), None

    init = (runner, jnp.zeros((num_episodes,), dtype), jnp.zeros((num_episodes,), bool))
    (_, totals, _), _ = jax.lax.scan(one_step, init, jax.random.split(run_key, max_steps))
    return totals
