"""MountainCar-v0 as a pure JAX function, step for step Gymnasium's `classic_control/mountain_car.py`."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import DiscreteEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces


@struct.dataclass
class EnvState(environment.EnvState):
    """The car's position and velocity; `time` counts steps (int32)."""

    position: jax.Array
    velocity: jax.Array
    time: jax.Array


@struct.dataclass
class EnvParams(environment.EnvParams):
    """Gymnasium's constants (field names as gymnax's)."""

    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    goal_position: float = 0.5
    goal_velocity: float = 0.0
    force: float = 0.001
    gravity: float = 0.0025
    max_steps_in_episode: int = 200


def hill_dynamics(
    position: jax.Array, velocity: jax.Array, dv: jax.Array, params: Any
) -> tuple[jax.Array, jax.Array]:
    """Gymnasium's update after the velocity change `dv`: clip the velocity, move, clip the
    position, and stop a car that hits the left wall while moving left."""
    velocity = jnp.clip(velocity + dv, -params.max_speed, params.max_speed)
    position = jnp.clip(position + velocity, params.min_position, params.max_position)
    at_wall = (position == params.min_position) & (velocity < 0)
    return position, jnp.where(at_wall, jnp.zeros_like(velocity), velocity)


class MountainCar(DiscreteEnvironment):
    """MountainCar-v0: push left (0), nothing (1) or right (2) to drive up the right hill.

    velocity += (action - 1) * 0.001 - 0.0025 cos(3 position), clipped to [-0.07, 0.07];
    position += velocity, clipped to [-1.2, 0.6] (the left wall stops the car); reward -1 on
    every step; terminated when position >= 0.5 (and velocity >= 0); truncated at step 200.
    Out-of-range actions follow `DiscreteEnvironment`'s rule (concrete: ValueError; traced:
    clipped). Observations are `float[2]` = (position, velocity).
    """

    step_uses_key = False  # deterministic dynamics: the step's key is the auto-reset's

    def __init__(self) -> None:
        super().__init__()
        self.obs_shape = (2,)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One step; returns (obs, state, reward, terminated, info) before auto-reset."""
        dtype = float_dtype()
        push = (self.clip_action(action) - 1).astype(dtype)
        # Gymnasium's grouping: velocity + ((action - 1) * force + cos(3 p) * (-gravity)).
        dv = push * params.force + jnp.cos(3 * state.position) * (-params.gravity)
        position, velocity = hill_dynamics(state.position, state.velocity, dv, params)
        new_state = EnvState(
            position=position.astype(dtype), velocity=velocity.astype(dtype), time=state.time + 1
        )
        terminated = self.is_terminated(new_state, params)
        obs = self.get_obs(new_state)
        obs, new_state = self._apply_transition_gradient_policy(obs, new_state)
        return obs, new_state, -jnp.ones((), dtype), terminated, {}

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
        return "MountainCar-v0"

    @property
    def num_actions(self) -> int:
        return 3

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(3)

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
