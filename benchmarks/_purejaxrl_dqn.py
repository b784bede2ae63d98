"""Run PureJaxRL's `purejaxrl/dqn.py` (from a checkout the user points at) on rljax's environments.

Nothing of PureJaxRL is copied here: its file is loaded from `path` and its module globals that
name gymnax are pointed at a small adapter of our own, because PureJaxRL speaks the old gymnax
step API (obs, state, reward, done, info) and reads episode returns from gymnax's LogWrapper
info keys, while rljax's environments speak gymnax 1.0's six-value API. Needs `flashbax`
importable (PureJaxRL's buffer), so run this from an environment that has it.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

import rljax


@flax.struct.dataclass
class _EpisodeStatsState:
    env_state: Any
    running_return: jax.Array
    running_length: jax.Array
    last_return: jax.Array
    last_length: jax.Array


class FiveValueEnv:
    """An rljax env seen through the old gymnax API with LogWrapper-style episode info.

    step -> (obs, state, reward, done = terminated or truncated, info) where info has
    `returned_episode_returns` / `returned_episode_lengths` (the last finished episode's) and
    `returned_episode` (an episode ended at this step), the keys PureJaxRL reads.
    """

    def __init__(self, env: Any):
        self._env = env

    def reset(self, key: jax.Array, params: Any = None):
        obs, env_state = self._env.reset(key, params)
        zero = jnp.zeros((), jnp.float32)
        zero_int = jnp.zeros((), jnp.int32)
        return obs, _EpisodeStatsState(env_state, zero, zero_int, zero, zero_int)

    def step(self, key: jax.Array, state: _EpisodeStatsState, action: Any, params: Any = None):
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            key, state.env_state, action, params
        )
        done = jnp.logical_or(terminated, truncated)
        episode_return = state.running_return + reward
        episode_length = state.running_length + 1
        new_state = _EpisodeStatsState(
            env_state=env_state,
            running_return=jnp.where(done, 0.0, episode_return),
            running_length=jnp.where(done, 0, episode_length),
            last_return=jnp.where(done, episode_return, state.last_return),
            last_length=jnp.where(done, episode_length, state.last_length),
        )
        info = dict(info)
        info["returned_episode_returns"] = new_state.last_return
        info["returned_episode_lengths"] = new_state.last_length
        info["returned_episode"] = done
        return obs, new_state, reward, done, info

    def action_space(self, params: Any = None):
        return self._env.action_space(params)

    def observation_space(self, params: Any = None):
        return self._env.observation_space(params)

    @property
    def num_actions(self) -> int:
        return self._env.num_actions


def _make(env_id: str, **kwargs: Any):
    env, params = rljax.make(env_id, **kwargs)
    return FiveValueEnv(env), params


def load(path: str | Path) -> types.ModuleType:
    """PureJaxRL's dqn module from `path` (the repository root or its `purejaxrl/` folder),
    wired to rljax's environments."""
    path = Path(path)
    candidates = [path / "purejaxrl" / "dqn.py", path / "dqn.py", path]
    source = next((p for p in candidates if p.is_file()), None)
    if source is None:
        raise FileNotFoundError(f"no purejaxrl dqn.py under {path}")
    if "wandb" not in sys.modules:  # imported at module level, used only by its main()
        sys.modules["wandb"] = types.ModuleType("wandb")
    if not hasattr(jax, "tree_map"):  # removed from jax in 0.6; PureJaxRL still calls it
        jax.tree_map = jax.tree.map
    spec = importlib.util.spec_from_file_location("purejaxrl_dqn", source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.gymnax = types.SimpleNamespace(make=_make)
    module.FlattenObservationWrapper = lambda env: env  # our observations are flat already
    module.LogWrapper = lambda env: env  # FiveValueEnv already reports episode stats
    return module


def config_from(config: Any) -> dict[str, Any]:
    """PureJaxRL's config dict for an `rljax.algos.dqn.Config` (the fields it has)."""
    return {
        "NUM_ENVS": config.num_envs,
        "BUFFER_SIZE": config.buffer_size,
        "BUFFER_BATCH_SIZE": config.batch_size,
        "TOTAL_TIMESTEPS": config.total_timesteps,
        "EPSILON_START": float(config.epsilon_start),
        "EPSILON_FINISH": float(config.epsilon_end),
        "EPSILON_ANNEAL_TIME": float(config.epsilon_decay_steps),
        "TARGET_UPDATE_INTERVAL": config.target_update_interval,
        "LR": float(config.learning_rate),
        "LEARNING_STARTS": config.learning_starts,
        "TRAINING_INTERVAL": config.train_frequency,
        "LR_LINEAR_DECAY": bool(config.anneal_lr),
        "GAMMA": float(config.gamma),
        "TAU": float(config.tau),
        "ENV_NAME": config.env_id,
        "WANDB_MODE": "disabled",
    }
