"""Pendulum-v1 as a pure JAX function, step for step Gymnasium's `classic_control/pendulum.py`."""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import BoxEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces


@struct.dataclass
class EnvState(environment.EnvState):
    """Angle (0 upright, not wrapped), angular velocity, the last clipped torque; `time` int32."""

    theta: jax.Array
    theta_dot: jax.Array
    last_u: jax.Array  # the torque of the last step, for rendering
    time: jax.Array


@struct.dataclass
class EnvParams(environment.EnvParams):
    """Gymnasium's constants (field names as gymnax's)."""

    max_speed: float = 8.0
    max_torque: float = 2.0
    dt: float = 0.05
    g: float = 10.0
    m: float = 1.0
    l: float = 1.0  # noqa: E741 (gymnax's and Gymnasium's name)
    max_steps_in_episode: int = 200


def angle_normalize(x: jax.Array) -> jax.Array:
    """The angle shifted into [-pi, pi) (Gymnasium's `angle_normalize`, the same operations)."""
    return ((x + math.pi) % (2 * math.pi)) - math.pi


class Pendulum(BoxEnvironment):
    """Pendulum-v1: a torque in [-2, 2] (action float[1]) swings a pendulum up and holds it.

    Explicit Euler with dt = 0.05 s, angular velocity clipped to [-8, 8] before the angle is
    advanced; reward -(angle_normalize(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2) from the
    pre-step state and the clipped torque u; never terminated; truncated at step 200.
    Actions outside [-max_torque, max_torque] are clipped (as Gymnasium does).
    Observations are `float[3]` = (cos theta, sin theta, theta_dot).
    """

    step_uses_key = False  # deterministic dynamics: the step's key is the auto-reset's
    _supports_transition_gradients = True  # as gymnax's: `with_transition_gradients()` works

    def __init__(self) -> None:
        super().__init__()
        self.obs_shape = (3,)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def action_bounds(self, params: EnvParams) -> tuple[Any, Any]:
        return -params.max_torque, params.max_torque

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One Euler step; returns (obs, state, reward, terminated, info) before auto-reset."""
        dtype = float_dtype()
        u = self.clip_action(action, params)
        th, thdot = state.theta, state.theta_dot
        # Same operation order as Gymnasium, so that float64 agrees to the last few ulp.
        costs = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * (u**2)
        newthdot = thdot + (
            3 * params.g / (2 * params.l) * jnp.sin(th) + 3.0 / (params.m * params.l**2) * u
        ) * params.dt
        newthdot = jnp.clip(newthdot, -params.max_speed, params.max_speed)
        newth = th + newthdot * params.dt
        new_state = EnvState(
            theta=newth.astype(dtype),
            theta_dot=newthdot.astype(dtype),
            last_u=u.astype(dtype),
            time=state.time + 1,
        )
        obs = self.get_obs(new_state)
        obs, new_state = self._apply_transition_gradient_policy(obs, new_state)
        return obs, new_state, (-costs).astype(dtype), jnp.array(False), {}

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """theta uniform in [-pi, pi], theta_dot uniform in [-1, 1], as Gymnasium."""
        dtype = float_dtype()
        high = jnp.array([math.pi, 1.0], dtype)
        init = jax.random.uniform(key, (2,), dtype=dtype, minval=-high, maxval=high)
        state = EnvState(
            theta=init[0], theta_dot=init[1], last_u=jnp.zeros((), dtype),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params: Any = None, key: Any = None) -> jax.Array:
        """(cos theta, sin theta, theta_dot) as float[3]."""
        return jnp.stack([jnp.cos(state.theta), jnp.sin(state.theta), state.theta_dot])

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """Never: Pendulum episodes only end at the time limit."""
        return jnp.array(False)

    @property
    def name(self) -> str:
        return "Pendulum-v1"

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = params or self.default_params
        high = jnp.array([1.0, 1.0, params.max_speed], jnp.float32)
        return spaces.Box(-high, high, (3,), jnp.float32)

    def state_space(self, params: EnvParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        inf = jnp.finfo(jnp.float32).max
        return spaces.Dict(
            {
                "theta": spaces.Box(-inf, inf, (), jnp.float32),
                "theta_dot": spaces.Box(-params.max_speed, params.max_speed, (), jnp.float32),
                "last_u": spaces.Box(-params.max_torque, params.max_torque, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
