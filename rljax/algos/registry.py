"""The algorithm registry: every public module of `rljax.algos` (but `presets`) is an algorithm,
found by its file, so a new algorithm is one file; and the check that refuses an env an algorithm
cannot run, naming those that can.

The contract each algorithm module fills (what the CLI, checkpoints, resume, sweeps and the engine
rely on), in this order in its file:
- `Config`: frozen, validated, static fields vs vmappable leaves; class attributes `ALGORITHM`,
  `ACTION_SPACES`, `OBSERVATION_SPACES` (and optionally `ENV_IDS`) say what it can run.
- the typed `TrainState`, with `iteration`, `rng`, `diverged` and the episode statistics
  `last_return` and `last_length`; pure loss functions; `Parts` and `make_parts(config)`.
- `init(rng, config) -> TrainState`; `iterate(state, config, parts) -> (state, metrics)`.
- `run(state, config, num_iterations, progress=None)`, `train(rng, config, progress=None)`,
  `act(config, state, obs, key, greedy=True)`, `evaluate(key, config, state, num_episodes=100,
  greedy=True)`, `tuned(env_id, **overrides)`: the shared ones come from `rljax.core.algorithm`.
- `metrics`: dict of arrays [iterations], at least env_steps, episode_return, episode_length,
  diverged.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
from types import ModuleType
from typing import Any

_NOT_ALGORITHMS = frozenset({"registry", "presets"})


@functools.cache
def algorithm_names() -> tuple[str, ...]:
    """The algorithms' names: the public modules of `rljax.algos`, sorted (no import needed)."""
    import rljax.algos as package

    return tuple(sorted(
        info.name for info in pkgutil.iter_modules(package.__path__)
        if not info.name.startswith("_") and info.name not in _NOT_ALGORITHMS
    ))


def get(name: str) -> ModuleType:
    """The algorithm module called `name`; ValueError lists the known names."""
    if name not in algorithm_names():
        raise ValueError(
            f"unknown algorithm {name!r}: allowed are {', '.join(algorithm_names())}"
        )
    return importlib.import_module(f"rljax.algos.{name}")


def name_of(module: ModuleType) -> str:
    """The registry name of an algorithm module (e.g. 'ppo' for rljax.algos.ppo)."""
    package, _, name = module.__name__.rpartition(".")
    if package != "rljax.algos" or name not in algorithm_names():
        raise ValueError(f"{module.__name__} is not a registered rljax algorithm")
    return name


def config_classes() -> list[type]:
    """Every registered algorithm's Config class, in registry order."""
    return [get(name).Config for name in algorithm_names()]


def check_env_id(config: Any) -> None:
    """Raise ValueError unless `config.env_id` names an env that `rljax.make` knows and the
    algorithm can run.

    The algorithm's Config class says what it can run in class attributes: `ALGORITHM` (its
    name in messages), `ACTION_SPACES` and `OBSERVATION_SPACES` (kinds from
    `rljax.core.action_kind` / `observation_kind`: "Discrete", "Box"). A space it cannot
    act in or read is refused here, before anything is compiled, with the env, the space and the
    algorithms that can run that env.
    """
    from rljax import envs

    name = type(config).__name__
    if not isinstance(config.env_id, str) or not envs.is_known(config.env_id):
        raise ValueError(
            f"{name}.env_id = {config.env_id!r} is invalid: not a known "
            "environment id; rljax provides " + ", ".join(repr(i) for i in envs.known_ids())
            + ", with the brax extra " + ", ".join(repr(i) for i in envs.brax_ids())
            + " and gymnax's registry the rest"
        )
    if not hasattr(type(config), "ACTION_SPACES"):
        return
    kinds = env_space_kinds(config.env_id)
    algorithm = type(config).ALGORITHM
    for role, allowed, verb in (
        ("action", type(config).ACTION_SPACES, "acts only in"),
        ("observation", type(config).OBSERVATION_SPACES, "reads only"),
    ):
        kind, description = kinds[role]
        if kind in allowed:
            continue
        able = [
            other.ALGORITHM
            for other in config_classes()
            if kinds["action"][0] in other.ACTION_SPACES
            and kinds["observation"][0] in other.OBSERVATION_SPACES
            and config.env_id in getattr(other, "ENV_IDS", (config.env_id,))
        ]
        raise ValueError(
            f"{name}.env_id = {config.env_id!r} is invalid for {algorithm}: its {role} space is "
            f"{description} and {algorithm} {verb} {' or '.join(allowed)} {role} spaces; "
            + (
                f"algorithms that can run {config.env_id!r}: {', '.join(able)}"
                if able
                else f"no rljax algorithm can run {config.env_id!r}"
            )
        )


@functools.lru_cache(maxsize=None)
def env_space_kinds(env_id: str) -> dict[str, tuple[str, str]]:
    """{"action": (kind, description), "observation": (kind, description)} of an env's spaces.

    Cached: a Config is rebuilt (and so re-validated) every time JAX unflattens it.
    """
    from rljax import envs
    from rljax.core.policies import action_kind, describe_space, observation_kind

    try:
        env, env_params = envs.make(env_id)
    except Exception as error:  # e.g. gymnax's MNIST bandit, which downloads its data
        raise ValueError(f"env_id = {env_id!r} is invalid: making it failed ({error})") from None
    action_space = env.action_space(env_params)
    observation_space = env.observation_space(env_params)
    return {
        "action": (action_kind(action_space), describe_space(action_space)),
        "observation": (
            observation_kind(observation_space),
            describe_space(observation_space),
        ),
    }
