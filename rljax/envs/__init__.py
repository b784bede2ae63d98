"""Pure-JAX environments (gymnax 1.0 API) and `make`, which falls back to gymnax's registry;
"brax/<name>" ids are Brax's environments (`rljax.envs.brax`, the extra `rljax[brax]`)."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from rljax.envs import brax as _brax_ids  # imports brax itself only when a Brax env is made
from rljax.envs.acrobot import Acrobot
from rljax.envs.cartpole import CartPole
from rljax.envs.continuous_mountain_car import ContinuousMountainCar
from rljax.envs.frozen_lake import FrozenLake
from rljax.envs.mountain_car import MountainCar
from rljax.envs.pendulum import Pendulum

_REGISTRY: dict[str, Callable[[], Any]] = {
    "CartPole-v1": CartPole,
    "Acrobot-v1": Acrobot,
    "FrozenLake-v1": FrozenLake,
    "Pendulum-v1": Pendulum,
    "MountainCar-v0": MountainCar,
    "MountainCarContinuous-v0": ContinuousMountainCar,
}


def register(env_id: str, factory: Callable[[], Any]) -> None:
    """Add an environment factory (returning a gymnax Environment) under `env_id`."""
    _REGISTRY[env_id] = factory


def known_ids() -> tuple[str, ...]:
    """The environment ids rljax implements itself."""
    return tuple(_REGISTRY)


def brax_ids() -> tuple[str, ...]:
    """The "brax/<name>" ids `make` knows (Brax's environments, with the extra `rljax[brax]`)."""
    return _brax_ids.IDS


def make(env_id: str, **env_kwargs: Any) -> tuple[Any, Any]:
    """`(env, default_params)` for `env_id`; ids rljax does not own go to `gymnax.make`.

    "brax/<name>" ids make a Brax env (`rljax.envs.brax.make`; ImportError naming the extra
    where brax is not installed). Raises ValueError naming rljax's and the Brax ids when
    neither rljax, Brax nor gymnax knows `env_id`.
    """
    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a string, got {type(env_id).__name__}")
    if env_id in _REGISTRY:
        env = _REGISTRY[env_id](**env_kwargs)
        return env, env.default_params
    if env_id.startswith(_brax_ids.PREFIX):
        return _brax_ids.make(env_id, **env_kwargs)
    import gymnax

    try:
        return gymnax.make(env_id, **env_kwargs)
    except ValueError:
        raise ValueError(
            f"unknown environment id {env_id!r}: rljax provides "
            + ", ".join(repr(i) for i in _REGISTRY)
            + "; with the brax extra, "
            + ", ".join(repr(i) for i in _brax_ids.IDS)
            + "; other ids must be registered in gymnax"
        ) from None


class EnvInfo(NamedTuple):
    """An environment with its default params and its spaces (gymnax `spaces.Discrete`/`Box`)."""

    env: Any
    params: Any
    observation_space: Any
    action_space: Any


def make_env_info(env_id: str, **env_kwargs: Any) -> EnvInfo:
    """`EnvInfo(env, params, observation_space, action_space)` for `env_id`, as `make` builds it.

    The spaces are the env's own, read with the default params: `action_space` is
    `spaces.Discrete(n)` (actions int32 in [0, n)) or `spaces.Box(low, high, shape)` (actions
    float[shape], clipped to [low, high] by rljax's envs); `observation_space.shape` is one
    observation's shape. Errors as `make`.
    """
    env, params = make(env_id, **env_kwargs)
    return EnvInfo(env, params, env.observation_space(params), env.action_space(params))


def is_known(env_id: str) -> bool:
    """Whether `make(env_id)` would succeed (rljax's ids or gymnax's registry)."""
    if env_id in _REGISTRY or env_id in _brax_ids.IDS:
        return True
    import gymnax

    return env_id in gymnax.registered_envs


__all__ = [
    "Acrobot",
    "CartPole",
    "ContinuousMountainCar",
    "EnvInfo",
    "FrozenLake",
    "MountainCar",
    "Pendulum",
    "make",
    "make_env_info",
    "register",
    "known_ids",
    "brax_ids",
    "is_known",
]
