"""Acrobot-v1 as a pure JAX function, step for step Gymnasium's `classic_control/acrobot.py`."""

from __future__ import annotations

import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import DiscreteEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces


@struct.dataclass
class EnvState(environment.EnvState):
    """Both joint angles (wrapped to [-pi, pi]) and angular velocities; `time` is int32."""

    joint_angle1: jax.Array
    joint_angle2: jax.Array
    velocity_1: jax.Array
    velocity_2: jax.Array
    time: jax.Array


@struct.dataclass
class EnvParams(environment.EnvParams):
    """Gymnasium's constants (field names as gymnax's)."""

    available_torque: jax.Array = struct.field(
        default_factory=lambda: jnp.array([-1.0, 0.0, 1.0])
    )
    dt: float = 0.2
    link_length_1: float = 1.0
    link_length_2: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    max_vel_1: float = 4 * math.pi
    max_vel_2: float = 9 * math.pi
    # Half-width of the uniform noise added to the torque every step (Gymnasium's class
    # attribute, gymnax's field); 0 turns it off. Static (part of the tree structure, not a
    # leaf), so the default pays for no random draw; a new value compiles a new program.
    torque_noise_max: float = struct.field(pytree_node=False, default=0.0)
    max_steps_in_episode: int = 500


# (a1, a2, v1, v2): joint angles and angular velocities, one array each.
State4 = tuple[jax.Array, jax.Array, jax.Array, jax.Array]


def wrap(x: jax.Array, low: float, high: float) -> jax.Array:
    """Gymnasium's `wrap`: shift x by whole multiples of (high - low) into [low, high]."""
    diff = high - low
    above = jnp.ceil((x - high) / diff)
    below = jnp.ceil((low - x) / diff)
    # Gymnasium subtracts `diff` once per loop turn; for one turn (the only case reachable
    # from a valid state) `x - 1 * diff` is the same float operation.
    return jnp.where(x > high, x - above * diff, jnp.where(x < low, x + below * diff, x))


class Acrobot(DiscreteEnvironment):
    """Acrobot-v1: torque -1, 0 or +1 (actions 0, 1, 2) on the joint between two links.

    "book" dynamics, one rk4 step of dt = 0.2 s, angles wrapped and velocities clipped after
    integration; reward -1 per step and 0 on the terminating step; terminated when the tip
    rises above the bar (-cos(a1) - cos(a1 + a2) > 1); truncated at step 500. With
    `params.torque_noise_max > 0`, noise uniform in [-max, max] is added to the torque (as
    Gymnasium); the default is 0.
    Observations are `float[6]` = (cos a1, sin a1, cos a2, sin a2, v1, v2).
    """

    step_uses_key = False  # deterministic dynamics: the step's key is the auto-reset's

    def __init__(self) -> None:
        super().__init__()
        self.obs_shape = (6,)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One rk4 step; returns (obs, state, reward, terminated, info) before auto-reset."""
        dtype = float_dtype()
        action = self.clip_action(action)
        torque = jnp.asarray(params.available_torque, dtype)[action]
        if params.torque_noise_max:
            # `step` hands this key to the auto-reset too (step_uses_key is False), so the
            # noise takes a key folded from it, independent of the reset's draws.
            noise_max = params.torque_noise_max
            torque = torque + jax.random.uniform(
                jax.random.fold_in(key, 1), (), dtype, minval=-noise_max, maxval=noise_max
            )
        # A tuple of four arrays, not one stacked array: under vmap a stack becomes an
        # interleaved [N, 4] buffer that every rk4 stage writes and re-slices. The float
        # operations, and so the results, are the same bit for bit.
        s = (state.joint_angle1, state.joint_angle2, state.velocity_1, state.velocity_2)
        ns = rk4_step(lambda y: dsdt(y, torque, params), s, params.dt)
        new_state = EnvState(
            joint_angle1=wrap(ns[0], -math.pi, math.pi),
            joint_angle2=wrap(ns[1], -math.pi, math.pi),
            velocity_1=jnp.clip(ns[2], -params.max_vel_1, params.max_vel_1),
            velocity_2=jnp.clip(ns[3], -params.max_vel_2, params.max_vel_2),
            time=state.time + 1,
        )
        terminated = self.is_terminated(new_state, params)
        reward = jnp.where(terminated, 0.0, -1.0).astype(dtype)
        obs = self.get_obs(new_state)
        obs, new_state = self._apply_transition_gradient_policy(obs, new_state)
        return obs, new_state, reward, terminated, {}

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Angles and velocities uniform in [-0.1, 0.1], as Gymnasium."""
        init = jax.random.uniform(key, (4,), dtype=float_dtype(), minval=-0.1, maxval=0.1)
        state = EnvState(
            joint_angle1=init[0], joint_angle2=init[1], velocity_1=init[2], velocity_2=init[3],
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params: Any = None, key: Any = None) -> jax.Array:
        """(cos a1, sin a1, cos a2, sin a2, v1, v2) as float[6]."""
        return jnp.stack(
            [
                jnp.cos(state.joint_angle1),
                jnp.sin(state.joint_angle1),
                jnp.cos(state.joint_angle2),
                jnp.sin(state.joint_angle2),
                state.velocity_1,
                state.velocity_2,
            ]
        )

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The free end is above the bar: -cos(a1) - cos(a2 + a1) > 1."""
        return -jnp.cos(state.joint_angle1) - jnp.cos(state.joint_angle2 + state.joint_angle1) > 1.0

    @property
    def name(self) -> str:
        return "Acrobot-v1"

    @property
    def num_actions(self) -> int:
        return 3

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(3)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        params = params or self.default_params
        high = jnp.array([1.0, 1.0, 1.0, 1.0, params.max_vel_1, params.max_vel_2], jnp.float32)
        return spaces.Box(-high, high, (6,), jnp.float32)

    def state_space(self, params: EnvParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        return spaces.Dict(
            {
                "joint_angle1": spaces.Box(-math.pi, math.pi, (), jnp.float32),
                "joint_angle2": spaces.Box(-math.pi, math.pi, (), jnp.float32),
                "velocity_1": spaces.Box(-params.max_vel_1, params.max_vel_1, (), jnp.float32),
                "velocity_2": spaces.Box(-params.max_vel_2, params.max_vel_2, (), jnp.float32),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )


def dsdt(s: State4, torque: jax.Array, params: EnvParams) -> State4:
    """Time derivative of (a1, a2, v1, v2) under Gymnasium's "book" equations of motion."""
    m1, m2 = params.link_mass_1, params.link_mass_2
    l1 = params.link_length_1
    lc1, lc2 = params.link_com_pos_1, params.link_com_pos_2
    i1 = i2 = params.link_moi
    g = 9.8
    theta1, theta2, dtheta1, dtheta2 = s
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * jnp.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2**2 + l1 * lc2 * jnp.cos(theta2)) + i2
    phi2 = m2 * lc2 * g * jnp.cos(theta1 + theta2 - math.pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * jnp.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * jnp.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * jnp.cos(theta1 - math.pi / 2)
        + phi2
    )
    ddtheta2 = (
        torque + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * jnp.sin(theta2) - phi2
    ) / (m2 * lc2**2 + i2 - d2**2 / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return (dtheta1, dtheta2, ddtheta1, ddtheta2)


def rk4_step(derivs: Callable[[Any], Any], y0: Any, dt: float) -> Any:
    """One classical Runge-Kutta step from t = 0 to t = dt (Gymnasium's `rk4` with t=[0, dt]).

    `y0` is any pytree of arrays (here a `State4` tuple); `derivs` maps it to one alike.
    """
    dt2 = dt / 2.0

    def shifted(h: float, k: Any) -> Any:
        return jax.tree.map(lambda y, dy: y + h * dy, y0, k)

    k1 = derivs(y0)
    k2 = derivs(shifted(dt2, k1))
    k3 = derivs(shifted(dt2, k2))
    k4 = derivs(shifted(dt, k3))
    return jax.tree.map(
        lambda y, a, b, c, d: y + dt / 6.0 * (a + 2 * b + 2 * c + d), y0, k1, k2, k3, k4
    )
