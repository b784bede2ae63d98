"""MountainCarContinuous-v0 as a pure JAX function, step for step Gymnasium's
`classic_control/continuous_mountain_car.py`."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import BoxEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces
from rljax.envs.mountain_car import hill_dynamics


@struct.dataclass
class EnvState(environment.EnvState):
    """The car's position and velocity; `time` counts steps (int32)."""

    position: jax.Array
    velocity: jax.Array
    time: jax.Array


@struct.dataclass
class EnvParams(environment.EnvParams):
    """Gymnasium's constants (field names as gymnax's)."""

    min_action: float = -1.0
    max_action: float = 1.0
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.45
    goal_velocity: float = 0.0
    power: float = 0.0015
    gravity: float = 0.0025
    max_steps_in_episode: int = 999


class ContinuousMountainCar(BoxEnvironment):
    """MountainCarContinuous-v0: a force in [-1, 1] (action float[1]) drives the car uphill.

    velocity += force * 0.0015 - 0.0025 cos(3 position), clipped to [-0.07, 0.07];
    position += velocity, clipped to [-1.2, 0.6] (the left wall stops the car); reward
    -0.1 force^2 per step plus 100 on the step that reaches the goal; terminated when
    position >= 0.45 (and velocity >= 0); truncated at step 999.

    Actions outside [min_action, max_action] are clipped before the dynamics AND the reward
    see them, as under `gymnasium.wrappers.ClipAction` (bare Gymnasium clips only the force
    and charges the unclipped action). Observations are `float[2]` = (position, velocity).
    """

    step_uses_key = False  # deterministic dynamics: the step's key is the auto-reset's
    _supports_transition_gradients = True  # as gymnax's: `with_transition_gradients()` works

    def __init__(self) -> None:
        super().__init__()
        self.obs_shape = (2,)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def action_bounds(self, params: EnvParams) -> tuple[Any, Any]:
        return params.min_action, params.max_action

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One step; returns (obs, state, reward, terminated, info) before auto-reset."""
        dtype = float_dtype()
        force = self.clip_action(action, params)
        dv = force * params.power - params.gravity * jnp.cos(3 * state.position)
        position, velocity = hill_dynamics(state.position, state.velocity, dv, params)
        new_state = EnvState(
            position=position.astype(dtype), velocity=velocity.astype(dtype), time=state.time + 1
        )
        terminated = self.is_terminated(new_state, params)
        reward = jnp.where(terminated, 100.0, 0.0) - force**2 * 0.1
        obs = self.get_obs(new_state)
        obs, new_state = self._apply_transition_gradient_policy(obs, new_state)
        return obs, new_state, reward.astype(dtype), terminated, {}

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Position uniform in [-0.6, -0.4], velocity 0, as Gymnasium."""
        dtype = float_dtype()
        state = EnvState(
            position=jax.random.uniform(key, (), dtype=dtype, minval=-0.6, maxval=-0.4),
            velocity=jnp.zeros((), dtype),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params: Any = None, key: Any = None) -> jax.Array:
        """(position, velocity) as float[2]."""
        return jnp.stack([state.position, state.velocity])

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The car reached the goal: position >= goal_position and velocity >= goal_velocity."""
        return (state.position >= params.goal_position) & (state.velocity >= params.goal_velocity)

    @property
    def name(self) -> str:
        return "MountainCarContinuous-v0"

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = params or self.default_params
        low = jnp.array([params.min_position, -params.max_speed], jnp.float32)
        high = jnp.array([params.max_position, params.max_speed], jnp.float32)
        return spaces.Box(low, high, (2,), jnp.float32)

    def state_space(self, params: EnvParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        return spaces.Dict(
            {
                "position": spaces.Box(params.min_position, params.max_position, (), jnp.float32),
                "velocity": spaces.Box(-params.max_speed, params.max_speed, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
