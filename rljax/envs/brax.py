"""Brax's environments behind the gymnax API: `rljax.make("brax/<name>")` (extra `rljax[brax]`).

`BraxEnv` wraps a `brax.envs.Env` as rljax's own environments are: gymnax 1.0's
`step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)`, auto-reset
in the same step from a fresh random reset (`info["final_observation"]` is the observation the
step reached), Box spaces (actions in [-1, 1]^d, clipped; observations unbounded), the env's own
`done` (a fall, an unhealthy hopper) as `terminated` and the episode-length cut
(`max_steps_in_episode`, Brax's training default 1000) as `truncated`, never as terminated.
Observations and rewards are float32, or float64 under `jax_enable_x64`. Brax itself is imported
only when a Brax env is made, so rljax installs and imports without it.

The class has no `draw_resets`: a Brax reset costs a physics initialisation, so a rollout draws
the auto-reset states only where an episode ended (`step_batch`), never one per step ahead.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs._common import AutoResetEnvironment, float_dtype
from rljax.envs._gymnax import spaces

PREFIX = "brax/"
# brax 0.14's registry (brax.envs._envs), less 'fast' (a test stub without physics); listed here
# so that rljax can name them without importing brax. tests/test_brax.py checks it against brax.
NAMES = (
    "ant",
    "halfcheetah",
    "hopper",
    "humanoid",
    "humanoidstandup",
    "inverted_double_pendulum",
    "inverted_pendulum",
    "pusher",
    "reacher",
    "swimmer",
    "walker2d",
)
IDS = tuple(PREFIX + name for name in NAMES)
INSTALL_HINT = "pip install 'rljax[brax]'"
DEFAULT_BACKEND = "positional"  # the cheapest of Brax's pipelines on a CPU (PureJaxRL's choice too)


def _import_brax_envs() -> Any:
    try:
        from brax import envs
    except ImportError:
        raise ImportError(f"Brax environments need the brax extra: {INSTALL_HINT}") from None
    return envs


@struct.dataclass
class EnvParams:
    """The time limit (gymnax's field name); the physics is the Brax env's own."""

    max_steps_in_episode: int = 1000


@struct.dataclass
class EnvState:
    """Brax's own state (physics, obs, reward, done, info) and the steps taken this episode."""

    brax_state: Any
    time: jax.Array  # int32[]


class BraxEnv(AutoResetEnvironment):
    """A Brax environment with the gymnax 1.0 API (see the module docstring)."""

    draw_resets = None  # no resets drawn ahead (module docstring); `step_batch` draws where done
    step_uses_key = False  # Brax's step is deterministic: the whole key goes to the auto-reset

    def __init__(self, name: str, backend: str = DEFAULT_BACKEND, **brax_kwargs: Any) -> None:
        envs = _import_brax_envs()
        self.brax_name = name
        self.backend = backend
        self._env = envs.get_environment(name, backend=backend, **brax_kwargs)

    @property
    def name(self) -> str:
        return PREFIX + self.brax_name

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    @property
    def num_actions(self) -> int:
        return int(self._env.action_size)

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """A fresh episode from Brax's random reset: (obs float[obs_size], state)."""
        brax_state = self._env.reset(key)
        return brax_state.obs.astype(float_dtype()), EnvState(brax_state, jnp.zeros((), jnp.int32))

    def step_env(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """One Brax step with the action clipped to [-1, 1]: (obs, state, reward, terminated,
        info); the time-limit cut is `is_truncated`'s."""
        action = jnp.clip(action, -1.0, 1.0).astype(state.brax_state.obs.dtype)
        brax_state = self._env.step(state.brax_state, action)
        dtype = float_dtype()
        terminated = jnp.asarray(brax_state.done) > 0.5
        reward = jnp.asarray(brax_state.reward, dtype)  # some envs give a Python float
        new_state = EnvState(brax_state, state.time + 1)
        return brax_state.obs.astype(dtype), new_state, reward, terminated, {}

    def is_truncated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """bool[]: the episode reached the time limit."""
        return state.time >= params.max_steps_in_episode

    def is_terminal(self, state: EnvState, params: EnvParams) -> jax.Array:
        """bool[]: the episode ended (the env's own end or the time limit)."""
        return jnp.logical_or(jnp.asarray(state.brax_state.done) > 0.5, self.is_truncated(state, params))

    def get_obs(self, state: EnvState, params: EnvParams = None, key: Any = None) -> jax.Array:
        """The observation of `state`."""
        return state.brax_state.obs.astype(float_dtype())

    def action_space(self, params: EnvParams | None = None) -> spaces.Box:
        """Box(-1, 1, (action_size,)), Brax's actuator range."""
        return spaces.Box(-1.0, 1.0, (self.num_actions,), float_dtype())

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        """Box(-inf, inf, (observation_size,))."""
        size = int(self._env.observation_size)
        return spaces.Box(-jnp.inf, jnp.inf, (size,), float_dtype())


def make(env_id: str, **kwargs: Any) -> tuple[BraxEnv, EnvParams]:
    """`(env, default params)` for a "brax/<name>" id; `kwargs` go to `brax.envs.get_environment`
    (e.g. `backend=`). ValueError naming the known ids for another name; ImportError naming the
    extra where brax is not installed."""
    name = env_id[len(PREFIX):]
    if name not in NAMES:
        raise ValueError(f"unknown Brax environment id {env_id!r}: known are " + ", ".join(IDS))
    env = BraxEnv(name, **kwargs)
    return env, env.default_params
