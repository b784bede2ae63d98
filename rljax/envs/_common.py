"""What rljax's environments share: the float dtype rule, auto-reset, and the out-of-range action
rules (Discrete: concrete -> ValueError, traced -> clipped; Box: clipped to the bounds)."""

from __future__ import annotations

from functools import partial
from typing import Any, Callable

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

    def validate_actions(self, actions: Any, params: Any) -> None:
        """`validate_action` for a batch of actions, leading axis N (traced: never checked)."""
        if isinstance(actions, jax.core.Tracer):
            return
        for action in np.asarray(actions):
            self.validate_action(action, params)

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
        stepped = self.step_env(step_key, state, action, params)
        return self._auto_reset(stepped, params, reset)

    def _auto_reset(self, stepped: tuple, params: Any, reset: tuple[Any, Any]):
        """`step`'s 6-tuple from `step_env`'s 5-tuple and the auto-reset `(obs, state)`."""
        obs_step, state_step, reward, terminated, info = stepped
        truncated = self.is_truncated(state_step, params)
        done = jnp.logical_or(terminated, truncated)
        obs_reset, state_reset = reset
        state = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), state_reset, state_step)
        obs = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_reset, obs_step)
        info = {**info, "terminated": terminated, "truncated": truncated, "final_observation": obs_step}
        return obs, state, reward, terminated, truncated, info

    def step_batch(
        self, keys: jax.Array, state: Any, action: Any, params: Any = None,
        resets_per_pass: int | None = None,
    ):
        """`jax.vmap(step)` over N envs, drawing auto-reset states only where an episode ended.

        `keys` [N], `state` leaves [N, ...], `action` [N, ...] (params shared). Returns `step`'s
        6-tuple with leaves [N, ...]: each env steps as `step(keys[i], ...)` does and a reset's
        state is drawn from that env's key, but only for the envs whose episode ended, in passes
        of `resets_per_pass` envs (default N // 16, at least 1) of a `lax.while_loop` that runs
        as many passes as there are resets to draw, none at a step where no episode ended.
        On a CPU, where the random-number kernel rather than the physics is most of an env step,
        that makes large batches faster (benchmarks/env_throughput.py); floats agree with
        `vmap(step)` up to the last bits XLA's fusion of the physics may change.
        """
        if params is None:
            params = self.default_params
        self.validate_actions(action, params)
        step_keys, reset_keys = jax.vmap(self.split_step_key)(keys)
        stepped = jax.vmap(self.step_env, in_axes=(0, 0, 0, None))(step_keys, state, action, params)
        truncated = jax.vmap(self.is_truncated, in_axes=(0, None))(stepped[1], params)
        done = jnp.logical_or(stepped[3], truncated)
        num_envs = done.shape[0]
        reset = draw_where(
            lambda key: self.reset_env(key, params), reset_keys, done,
            resets_per_pass or max(1, num_envs // 16),
        )
        return jax.vmap(self._auto_reset, in_axes=(0, None, 0))(stepped, params, reset)


def draw_where(
    draw: Callable[[jax.Array], Any], keys: jax.Array, where: jax.Array, per_pass: int
) -> Any:
    """`jax.vmap(draw)(keys)` at the entries where `where` is True, zeros elsewhere.

    `keys` [N], `where` bool[N]; returns `draw`'s pytree with leaves [N, ...]. Only the selected
    keys are drawn from: the k-th selected entry (in index order) in pass k // per_pass of a
    `lax.while_loop`, each pass gathering `per_pass` keys, drawing, and scattering the draws
    back. The draws are the ones `vmap(draw)` gives for those keys.
    """
    num = keys.shape[0]
    selected = where.astype(jnp.int32)
    rank = jnp.cumsum(selected) - 1  # the index of each selected entry among the selected
    count = rank[-1] + 1
    shapes = jax.eval_shape(jax.vmap(draw), keys)
    zeros = jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), shapes)

    def one_pass(carry):
        pass_index, drawn = carry
        slot = rank - pass_index * per_pass
        in_pass = where & (slot >= 0) & (slot < per_pass)
        # which entry each of the pass' slots holds (slots past the last selected: entry 0)
        entries = jnp.zeros((per_pass,), jnp.int32).at[jnp.where(in_pass, slot, per_pass)].set(
            jnp.arange(num, dtype=jnp.int32), mode="drop")
        pass_draws = jax.vmap(draw)(keys[entries])
        from_slot = jnp.clip(slot, 0, per_pass - 1)

        def put_back(full, part):
            mask = in_pass.reshape((num,) + (1,) * (full.ndim - 1))
            return jnp.where(mask, part[from_slot], full)

        return pass_index + 1, jax.tree.map(put_back, drawn, pass_draws)

    _, drawn = jax.lax.while_loop(
        lambda carry: carry[0] * per_pass < count, one_pass, (jnp.int32(0), zeros))
    return drawn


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

    def validate_actions(self, actions: Any, params: Any) -> None:
        """ValueError for a concrete batch with an action outside `range(num_actions)`."""
        check_action(actions, self.num_actions, self.name)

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
