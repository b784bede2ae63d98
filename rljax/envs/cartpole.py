"""CartPole-v1 as a pure JAX function, step for step Gymnasium's `classic_control/cartpole.py`."""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import DiscreteEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces


@struct.dataclass
class EnvState(environment.EnvState):
    """Cart position and velocity, pole angle and angular velocity; `time` counts steps (int32)."""

    x: jax.Array
    x_dot: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    time: jax.Array


@struct.dataclass
class EnvParams(environment.EnvParams):
    """Gymnasium's constants (field names as gymnax's)."""

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    total_mass: float = 0.1 + 1.0  # masspole + masscart, as Gymnasium sums them
    length: float = 0.5  # half the pole's length
    polemass_length: float = 0.1 * 0.5  # masspole * length
    force_mag: float = 10.0
    tau: float = 0.02
    theta_threshold_radians: float = 12 * 2 * math.pi / 360
    x_threshold: float = 2.4
    max_steps_in_episode: int = 500


class CartPole(DiscreteEnvironment):
    """CartPole-v1: push the cart left (0) or right (1) to keep the pole upright.

    Explicit Euler with tau = 0.02 s; reward +1 on every step including the terminating one;
    terminated when |x| > 2.4 or |theta| > 12 degrees; truncated at step 500 (both can be True).
    Observations are `float[4]` = (x, x_dot, theta, theta_dot), float32 unless x64 is enabled.
    """

    step_uses_key = False  # deterministic dynamics: the step's key is the auto-reset's

    def __init__(self) -> None:
        super().__init__()
        self.obs_shape = (4,)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One Euler step; returns (obs, state, reward, terminated, info) before auto-reset."""
        dtype = float_dtype()
        action = self.clip_action(action)
        force = jnp.where(action == 1, params.force_mag, -params.force_mag).astype(dtype)
        costheta = jnp.cos(state.theta)
        sintheta = jnp.sin(state.theta)
        # Same operation order as Gymnasium, so that float64 agrees to the last few ulp.
        temp = (force + params.polemass_length * jnp.square(state.theta_dot) * sintheta) / (
            params.total_mass
        )
        thetaacc = (params.gravity * sintheta - costheta * temp) / (
            params.length
            * (4.0 / 3.0 - params.masspole * jnp.square(costheta) / params.total_mass)
        )
        xacc = temp - params.polemass_length * thetaacc * costheta / params.total_mass
        new_state = EnvState(
            x=state.x + params.tau * state.x_dot,
            x_dot=state.x_dot + params.tau * xacc,
            theta=state.theta + params.tau * state.theta_dot,
            theta_dot=state.theta_dot + params.tau * thetaacc,
            time=state.time + 1,
        )
        terminated = self.is_terminated(new_state, params)
        reward = jnp.ones((), dtype)
        obs = self.get_obs(new_state)
        obs, new_state = self._apply_transition_gradient_policy(obs, new_state)
        return obs, new_state, reward, terminated, {}

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Every state variable uniform in [-0.05, 0.05], as Gymnasium."""
        init = jax.random.uniform(key, (4,), dtype=float_dtype(), minval=-0.05, maxval=0.05)
        state = EnvState(
            x=init[0], x_dot=init[1], theta=init[2], theta_dot=init[3],
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params: Any = None, key: Any = None) -> jax.Array:
        """(x, x_dot, theta, theta_dot) as float[4]."""
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot])

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The cart left [-2.4, 2.4] or the pole left [-12, 12] degrees."""
        return (
            (state.x < -params.x_threshold)
            | (state.x > params.x_threshold)
            | (state.theta < -params.theta_threshold_radians)
            | (state.theta > params.theta_threshold_radians)
        )

    @property
    def name(self) -> str:
        return "CartPole-v1"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(2)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = params or self.default_params
        inf = jnp.finfo(jnp.float32).max
        high = jnp.array(
            [params.x_threshold * 2, inf, params.theta_threshold_radians * 2, inf], jnp.float32
        )
        return spaces.Box(-high, high, (4,), dtype=jnp.float32)

    def state_space(self, params: EnvParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        inf = jnp.finfo(jnp.float32).max
        return spaces.Dict(
            {
                "x": spaces.Box(-params.x_threshold * 2, params.x_threshold * 2, (), jnp.float32),
                "x_dot": spaces.Box(-inf, inf, (), jnp.float32),
                "theta": spaces.Box(
                    -params.theta_threshold_radians * 2,
                    params.theta_threshold_radians * 2,
                    (),
                    jnp.float32,
                ),
                "theta_dot": spaces.Box(-inf, inf, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
