"""rljax: reinforcement learning as pure JAX functions.

Environments (`make`), algorithms (`ppo`, `reinforce`, `dqn`, `q_learning`, `pqn`, `sac`, `td3`), sweeps (`sweep`)
and the tools around them. Submodules load on first use, so `import rljax` stays cheap and does not import jax
(which lets `rljax.runtime.devices.use_cpu_cores()` set XLA flags before jax starts).
"""

from __future__ import annotations

import importlib
from typing import Any

from rljax._version import __version__

_SUBMODULES = {
    "envs": "rljax.envs",
    "rollout": "rljax.core.rollout",
    "returns": "rljax.core.returns",
    "networks": "rljax.core.networks",
    "replay": "rljax.core.replay",
    "ppo": "rljax.algos.ppo",
    "reinforce": "rljax.algos.reinforce",
    "dqn": "rljax.algos.dqn",
    "q_learning": "rljax.algos.q_learning",
    "pqn": "rljax.algos.pqn",
    "sac": "rljax.algos.sac",
    "td3": "rljax.algos.td3",
    "sweep": "rljax.runtime.sweep",
    "evaluate": "rljax.core.evaluate",
    "checkpoint": "rljax.runtime.checkpoint",
    "plotting": "rljax.tools.plotting",
    "render": "rljax.tools.render",
    "devices": "rljax.runtime.devices",
    "cache": "rljax.runtime.cache",
}


def make(env_id: str, **env_kwargs: Any) -> tuple[Any, Any]:
    """`(env, default_params)` for an environment id (see `rljax.envs.make`)."""
    from rljax.envs import make as make_env

    return make_env(env_id, **env_kwargs)


def enable_compilation_cache(path: Any = None) -> str | None:
    """Turn on JAX's persistent compilation cache (see `rljax.runtime.cache.enable_compilation_cache`).

    Off unless called; the `rljax` command line turns it on by default. Returns the folder.
    """
    from rljax.runtime.cache import enable_compilation_cache as enable

    return enable(path)


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        module = importlib.import_module(_SUBMODULES[name])
        globals()[name] = module
        return module
    raise AttributeError(f"module 'rljax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_SUBMODULES])


__all__ = ["make", "enable_compilation_cache", "__version__", *_SUBMODULES]
