"""The algorithms. Each module has `Config`, `TrainState`, `init`, `run`, `train` and `evaluate`.

The contract (what the CLI, checkpoints, resume and sweeps rely on):
- `init(rng, config) -> TrainState`: everything needed to continue a run, rng included.
- `run(state, config, num_iterations, progress=None) -> (state, metrics)`: `num_iterations`
  iterations as one `lax.scan`; two chunks give bitwise the result of one call.
- `train(rng, config, progress=None)` = `run(init(rng, config), config, config.num_iterations)`.
- `metrics`: dict of arrays [iterations], at least env_steps, episode_return, episode_length,
  diverged.
- `evaluate(key, config, state, num_episodes=100, greedy=True) -> float[num_episodes]`.
- `act(config, state, obs [N, ...], key, greedy=True) -> int32[N]` (Discrete) or float[N, d]
  (Box, clipped to the bounds): the trained agent's actions, as the env receives them.
- `Config` class attributes `ALGORITHM`, `ACTION_SPACES`, `OBSERVATION_SPACES` (and optionally
  `ENV_IDS`) say what it can run; `config.check_env_id` refuses the rest, naming who can.
"""

from __future__ import annotations

import importlib
from types import ModuleType

ALGORITHMS = {
    "ppo": "rljax.algos.ppo",
    "reinforce": "rljax.algos.reinforce",
    "dqn": "rljax.algos.dqn",
    "q_learning": "rljax.algos.q_learning",
}


def get(name: str) -> ModuleType:
    """The algorithm module called `name`; ValueError lists the known names."""
    if name not in ALGORITHMS:
        raise ValueError(
            f"unknown algorithm {name!r}: allowed are {', '.join(ALGORITHMS)}"
        )
    return importlib.import_module(ALGORITHMS[name])


def name_of(module: ModuleType) -> str:
    """The registry name of an algorithm module (e.g. 'ppo' for rljax.algos.ppo)."""
    for name, path in ALGORITHMS.items():
        if module.__name__ == path:
            return name
    raise ValueError(f"{module.__name__} is not a registered rljax algorithm")
