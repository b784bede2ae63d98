"""Tiny gymnax-1.0 probe environments that isolate one thing an agent must get right.

Each is a few lines of known answer (value, policy or credit assignment), so a failing probe
points at the broken part. Importing this module registers them with `rljax.make`:

    Probe-ConstantReward-v0     obs 0, reward +1, one step:        V(0) = 1
    Probe-ObservationReward-v0  obs ±1, reward = obs, one step:    V(±1) = ±1
    Probe-ActionReward-v0       obs 0, reward +1 for action 1 else -1, one step:  pi(1) -> 1
    Probe-TwoStepCredit-v0      action at step 0 decides the reward (1 or 0) at step 1
    Probe-TimeLimit-v0          obs = time / limit, reward +1, never terminates, truncated at 3
    Probe-ContinuousTarget-v0   obs 0, Box action a in [-1, 1], reward -(a - 0.7)^2, one step:
                                the greedy action -> 0.7; the final observation echoes the
                                action the env received (it does not clip it itself)
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces

from rljax.envs import register


def _float() -> jnp.dtype:
    return jnp.result_type(float)


@struct.dataclass
class ProbeState(environment.EnvState):
    """Step count, the observation being shown and the first action of the episode."""

    time: jax.Array
    obs: jax.Array
    first_action: jax.Array


@struct.dataclass
class ProbeParams(environment.EnvParams):
    """Only the time limit (episodes are shorter except in Probe-TimeLimit-v0)."""

    max_steps_in_episode: int = 3


class ProbeEnv(environment.Environment):
    """Shared plumbing; subclasses define `obs_dim`, `actions`, `initial_obs` and `transition`."""

    obs_dim = 1
    actions = 2

    @property
    def default_params(self) -> ProbeParams:
        return ProbeParams()

    def initial_obs(self, key: jax.Array) -> jax.Array:
        return jnp.zeros((self.obs_dim,), _float())

    def transition(self, state: ProbeState, action: jax.Array, params: ProbeParams):
        """(next obs, reward, terminated) after `action` in `state`."""
        raise NotImplementedError

    def reset_env(self, key: jax.Array, params: ProbeParams):
        obs = self.initial_obs(key)
        state = ProbeState(
            time=jnp.zeros((), jnp.int32), obs=obs, first_action=jnp.zeros((), jnp.int32)
        )
        return obs, state

    def step_env(self, key: jax.Array, state: ProbeState, action: Any, params: ProbeParams):
        action = jnp.asarray(action, jnp.int32)
        obs, reward, terminated = self.transition(state, action, params)
        first_action = jnp.where(state.time == 0, action, state.first_action)
        new_state = ProbeState(time=state.time + 1, obs=obs, first_action=first_action)
        return obs, new_state, jnp.asarray(reward, _float()), jnp.asarray(terminated), {}

    def get_obs(self, state: ProbeState, params: Any = None, key: Any = None) -> jax.Array:
        return state.obs

    @property
    def name(self) -> str:
        return type(self).__name__

    @property
    def num_actions(self) -> int:
        return self.actions

    def action_space(self, params: Any = None) -> spaces.Discrete:
        return spaces.Discrete(self.actions)

    def observation_space(self, params: Any = None) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self.obs_dim,), jnp.float32)


class ConstantReward(ProbeEnv):
    """obs 0, reward +1, terminates after one step: the value network must learn V = 1."""

    def transition(self, state, action, params):
        return jnp.zeros((1,), _float()), 1.0, True


class ObservationReward(ProbeEnv):
    """obs ±1 at random, reward = obs, one step: V must depend on the observation."""

    def initial_obs(self, key):
        return jnp.where(jax.random.bernoulli(key), 1.0, -1.0).astype(_float())[None]

    def transition(self, state, action, params):
        return state.obs, state.obs[0], True


class ActionReward(ProbeEnv):
    """obs 0, reward +1 for action 1 and -1 for action 0, one step: the policy must pick 1."""

    def transition(self, state, action, params):
        return jnp.zeros((1,), _float()), jnp.where(action == 1, 1.0, -1.0), True


class TwoStepCredit(ProbeEnv):
    """Two steps. obs (1, 0, 0), then (0, 1, a0); reward 0, then 1 if the first action a0 was 1.

    The reward arrives one step after the action that earned it, so it reaches that action
    only through V(second observation) and the advantage recursion.
    """

    obs_dim = 3

    def initial_obs(self, key):
        return jnp.array([1.0, 0.0, 0.0], _float())

    def transition(self, state, action, params):
        first = state.time == 0
        a0 = jnp.where(first, action, state.first_action).astype(_float())
        obs = jnp.where(first, jnp.stack([0.0, 1.0, a0]), jnp.zeros(3)).astype(_float())
        reward = jnp.where(first, 0.0, a0)
        return obs, reward, jnp.logical_not(first)


class TimeLimit(ProbeEnv):
    """obs = time / 3, reward +1, never terminates; gymnax truncates it at step 3."""

    def transition(self, state, action, params):
        time = (state.time + 1).astype(_float())
        return (time / params.max_steps_in_episode)[None], 1.0, False


class ContinuousTarget(ProbeEnv):
    """obs 0, one step, a Box action in [-1, 1]: reward -(a - 0.7)^2, so the best action is 0.7.

    The env takes the action it is given as it is (no clip of its own), so its reward and its
    final observation (the action received) show what the agent sent it.
    """

    target = 0.7

    def step_env(self, key: jax.Array, state: ProbeState, action: Any, params: ProbeParams):
        received = jnp.asarray(action, _float()).reshape((1,))
        reward = -jnp.square(received[0] - self.target)
        new_state = ProbeState(time=state.time + 1, obs=received, first_action=state.first_action)
        return received, new_state, reward, jnp.asarray(True), {}

    @property
    def num_actions(self) -> int:
        return 1

    def action_space(self, params: Any = None) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (1,), jnp.float32)


PROBES = {
    "Probe-ConstantReward-v0": ConstantReward,
    "Probe-ObservationReward-v0": ObservationReward,
    "Probe-ActionReward-v0": ActionReward,
    "Probe-TwoStepCredit-v0": TwoStepCredit,
    "Probe-TimeLimit-v0": TimeLimit,
    "Probe-ContinuousTarget-v0": ContinuousTarget,
}
for _env_id, _factory in PROBES.items():
    register(_env_id, _factory)
