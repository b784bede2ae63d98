"""What CartPole and Acrobot share: the float dtype rule and the out-of-range action rule."""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from gymnax.environments import environment


def float_dtype() -> jnp.dtype:
    """float64 when `jax_enable_x64` is on, else float32 (read at trace time)."""
    return jnp.result_type(float)


class DiscreteEnvironment(environment.Environment):
    """A gymnax Environment with a defined rule for out-of-range discrete actions.

    A concrete action (a Python int, a numpy value, a non-traced jax array) outside
    `range(num_actions)` raises ValueError before anything is compiled. A traced action
    (under `jit`/`vmap`/`scan`) cannot be checked; it is clipped into
    `[0, num_actions - 1]`, so action 2 in CartPole pushes right, never with 30 N.
    """

    # Whether `step_env` draws random numbers. CartPole's and Acrobot's dynamics are
    # deterministic, so their `step` hands the whole key to the auto-reset instead of splitting
    # it first: one threefry call fewer per env step (RNG, not physics, dominates on CPU).
    step_uses_key: bool = True

    def step(self, key: jax.Array, state: Any, action: Any, params: Any = None):
        """gymnax 1.0 step: `(obs, state, reward, terminated, truncated, info)`, auto-reset.

        Where an episode ends (terminated or truncated) the returned obs and state are a fresh
        reset's and `info["final_observation"]` is the observation the step reached.
        """
        check_action(action, self.num_actions, self.name)
        if params is None:
            params = self.default_params
        return self._step(key, state, action, params)

    def split_step_key(self, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(key for `step_env`, key for the auto-reset) as `step` derives them."""
        if self.step_uses_key:
            step_key, reset_key = jax.random.split(key)
            return step_key, reset_key
        return key, key

    @partial(jax.jit, static_argnames=("self",))
    def _step(self, key: jax.Array, state: Any, action: Any, params: Any):
        step_key, reset_key = self.split_step_key(key)
        obs_step, state_step, reward, terminated, info = self.step_env(step_key, state, action, params)
        truncated = self.is_truncated(state_step, params)
        done = jnp.logical_or(terminated, truncated)
        obs_reset, state_reset = self.reset_env(reset_key, params)
        state = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), state_reset, state_step)
        obs = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_reset, obs_step)
        info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_step}
        return obs, state, reward, terminated, truncated, info

    def clip_action(self, action: jax.Array) -> jax.Array:
        """The documented rule for traced actions: clip into `[0, num_actions - 1]`."""
        return jnp.clip(jnp.asarray(action).astype(jnp.int32), 0, self.num_actions - 1)


def check_action(action: Any, num_actions: int, env_name: str) -> None:
    """Raise ValueError for a concrete action outside `range(num_actions)`."""
    if isinstance(action, jax.core.Tracer):
        return
    values = np.asarray(action)
    if values.dtype.kind not in "iub" and not (
        values.dtype.kind == "f" and np.all(values == np.round(values))
    ):
        raise ValueError(
            f"{env_name}: action {action!r} is not an integer; allowed actions are "
            f"0..{num_actions - 1}"
        )
    if np.any(values < 0) or np.any(values >= num_actions):
        raise ValueError(
            f"{env_name}: action {action!r} is out of range; allowed actions are "
            f"0..{num_actions - 1}"
        )
