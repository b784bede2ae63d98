"""What rljax's environments share: the float dtype rule, auto-reset, and the out-of-range action
rules (Discrete: concrete -> ValueError, traced -> clipped; Box: clipped to the bounds)."""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rljax.envs._gymnax import environment, spaces


def float_dtype() -> jnp.dtype:
    """float64 when `jax_enable_x64` is on, else float32 (read at trace time)."""
    return jnp.result_type(float)


class AutoResetEnvironment(environment.Environment):
    """A gymnax Environment whose `step` checks a concrete action, then steps and auto-resets.

    Subclasses define `validate_action` (called on the action before anything is compiled).
    """

    # Whether `step_env` draws random numbers. The classic-control dynamics are deterministic,
    # so their `step` hands the whole key to the auto-reset instead of splitting it first: one
    # threefry call fewer per env step (RNG, not physics, dominates on CPU).
    step_uses_key: bool = True

    def validate_action(self, action: Any, params: Any) -> None:
        """Raise ValueError for a concrete action the env cannot take (traced: never checked)."""

    def step(self, key: jax.Array, state: Any, action: Any, params: Any = None):
        """gymnax 1.0 step: `(obs, state, reward, terminated, truncated, info)`, auto-reset.

        Where an episode ends (terminated or truncated) the returned obs and state are a fresh
        reset's and `info["final_observation"]` is the observation the step reached.
        """
        if params is None:
            params = self.default_params
        self.validate_action(action, params)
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
        reset = self.reset_env(reset_key, params)
        return self.step_with_reset(step_key, state, action, params, reset)

    def draw_resets(self, keys: jax.Array, params: Any) -> tuple[jax.Array, tuple[Any, Any]]:
        """What `step(key)` would draw, for a whole array of step keys at once.

        `keys`: step keys of any leading shape [...]. Returns (the keys `step_env` gets [...],
        the auto-reset (obs, state) with leaves [..., ...]). Drawing them in one vectorized
        call, outside a rollout's scan, replaces one threefry call per step by one per rollout;
        `step_with_reset(step_key, ..., reset)` then steps exactly as `step(key)` does.
        """
        flat = keys.reshape((-1,))
        step_keys, reset_keys = jax.vmap(self.split_step_key)(flat)
        reset = jax.vmap(self.reset_env, in_axes=(0, None))(reset_keys, params)
        unflatten = lambda x: x.reshape(keys.shape + x.shape[1:])  # noqa: E731
        return unflatten(step_keys), jax.tree.map(unflatten, reset)

    def step_with_reset(
        self, step_key: jax.Array, state: Any, action: Any, params: Any, reset: tuple[Any, Any]
    ):
        """`step` with its auto-reset `(obs, state)` given (from `draw_resets` or `reset_env`).

        Same 6-tuple as `step`; the action is not validated (call `validate_action` first
        for a concrete one).
        """
        obs_step, state_step, reward, terminated, info = self.step_env(step_key, state, action, params)
        truncated = self.is_truncated(state_step, params)
        done = jnp.logical_or(terminated, truncated)
        obs_reset, state_reset = reset
        state = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), state_reset, state_step)
        obs = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_reset, obs_step)
        info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_step}
        return obs, state, reward, terminated, truncated, info


class DiscreteEnvironment(AutoResetEnvironment):
    """A gymnax Environment with a defined rule for out-of-range discrete actions.

    A concrete action (a Python int, a numpy value, a non-traced jax array) outside
    `range(num_actions)` raises ValueError before anything is compiled. A traced action
    (under `jit`/`vmap`/`scan`) cannot be checked; it is clipped into
    `[0, num_actions - 1]`, so action 2 in CartPole pushes right, never with 30 N.
    """

    def validate_action(self, action: Any, params: Any) -> None:
        """ValueError for a concrete action outside `range(num_actions)` or not an integer."""
        check_action(action, self.num_actions, self.name)

    def clip_action(self, action: jax.Array) -> jax.Array:
        """The documented rule for traced actions: clip into `[0, num_actions - 1]`."""
        return jnp.clip(jnp.asarray(action).astype(jnp.int32), 0, self.num_actions - 1)


class BoxEnvironment(AutoResetEnvironment):
    """A gymnax Environment with one-dimensional continuous actions, float[1], and a defined
    rule for out-of-range values: every action is clipped into `action_bounds(params)` before
    the dynamics and the reward see it (Gymnasium's env under `gymnasium.wrappers.ClipAction`).

    A concrete action of the wrong size or with a NaN/inf raises ValueError before compiling;
    an in-range action is stepped exactly as Gymnasium steps it.
    """

    def action_bounds(self, params: Any) -> tuple[Any, Any]:
        """(low, high) of the action, from `params`."""
        raise NotImplementedError

    def validate_action(self, action: Any, params: Any) -> None:
        """ValueError for a concrete action that is not one finite number (shape () or (1,))."""
        if isinstance(action, jax.core.Tracer):
            return
        values = np.asarray(action)
        if values.size != 1 or values.ndim > 1:
            raise ValueError(
                f"{self.name}: action must be float[1] (or a scalar), got shape {values.shape}"
            )
        if values.dtype.kind not in "iufb" or not np.all(np.isfinite(values.astype(float))):
            raise ValueError(f"{self.name}: action {action!r} is not a finite number")

    def clip_action(self, action: Any, params: Any) -> jax.Array:
        """The action as a float scalar, clipped into [low, high]."""
        low, high = self.action_bounds(params)
        value = jnp.reshape(jnp.asarray(action, float_dtype()), ())
        return jnp.clip(value, low, high)

    @property
    def num_actions(self) -> int:
        """gymnax's convention for a Box: the action's dimension."""
        return 1

    def action_space(self, params: Any = None) -> spaces.Box:
        """Box(low, high, (1,), float32) from `params` (defaults when None)."""
        low, high = self.action_bounds(params if params is not None else self.default_params)
        return spaces.Box(low=low, high=high, shape=(1,), dtype=jnp.float32)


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
