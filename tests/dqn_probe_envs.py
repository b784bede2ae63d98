"""Probe environments a correct DQN solves in seconds, each with a known Q-function.

- `dqn-probe-one-step`: one observation, every step ends the episode (terminated) with reward 1:
  Q(s, a) = 1.
- `dqn-probe-two-step`: observation [0] then [1]; reward 0 then 1, terminated after the second
  step: Q([1], a) = 1 and Q([0], a) = gamma.
- `dqn-probe-truncated`: one observation, reward 1 every step, never terminated but truncated
  after every step: Q(s, a) = 1 / (1 - gamma); a learner that stops bootstrapping at truncations
  would find 1 instead.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
from gymnax.environments import environment, spaces

import rljax.envs


@flax.struct.dataclass
class ProbeState(environment.EnvState):
    phase: jax.Array  # int32[]: steps taken in this episode


@flax.struct.dataclass
class ProbeParams(environment.EnvParams):
    max_steps_in_episode: int = 1_000_000


class Probe(environment.Environment):
    """A two-action probe; `kind` is "one-step", "two-step" or "truncated"."""

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    @property
    def default_params(self) -> ProbeParams:
        return ProbeParams()

    def step_env(self, key: jax.Array, state: ProbeState, action: Any, params: ProbeParams):
        phase = state.phase + 1
        new_state = ProbeState(time=state.time + 1, phase=phase)
        if self.kind == "two-step":
            reward = jnp.where(state.phase == 1, 1.0, 0.0)
            terminated = state.phase == 1
        elif self.kind == "one-step":
            reward = jnp.ones(())
            terminated = jnp.array(True)
        else:
            reward = jnp.ones(())
            terminated = jnp.array(False)
        return self.get_obs(new_state), new_state, reward, terminated, {}

    def is_truncated(self, state: ProbeState, params: ProbeParams) -> jax.Array:
        if self.kind == "truncated":
            return state.time >= 1
        return jnp.array(False)

    def reset_env(self, key: jax.Array, params: ProbeParams):
        state = ProbeState(time=jnp.zeros((), jnp.int32), phase=jnp.zeros((), jnp.int32))
        return self.get_obs(state), state

    def get_obs(self, state: ProbeState, params: Any = None, key: Any = None) -> jax.Array:
        if self.kind == "two-step":
            return jnp.minimum(state.phase, 1).astype(jnp.float32)[None]
        return jnp.ones((1,), jnp.float32)

    @property
    def name(self) -> str:
        return f"dqn-probe-{self.kind}"

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params: Any = None) -> spaces.Discrete:
        return spaces.Discrete(2)

    def observation_space(self, params: Any = None) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (1,), jnp.float32)


for _kind in ("one-step", "two-step", "truncated"):
    rljax.envs.register(f"dqn-probe-{_kind}", lambda kind=_kind: Probe(kind))
