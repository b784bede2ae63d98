"""What CartPole and Acrobot share: the float dtype rule and the out-of-range action rule."""

from __future__ import annotations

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

    def step(self, key: jax.Array, state: Any, action: Any, params: Any = None):
        """gymnax 1.0 step: `(obs, state, reward, terminated, truncated, info)`, auto-reset."""
        check_action(action, self.num_actions, self.name)
        return super().step(key, state, action, params)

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
