"""The experiment's grids: its learning rates, environments and budgets, each (environment,
algorithm) cell's configs, and running the cells' grids (one program each, through
`rljax.runtime.engine.compile_grid`), side by side over devices, their results stored for reuse.
"""

from __future__ import annotations

import functools
import json
import os
import time
from typing import Any

import jax
import numpy as np

from rljax.core.config import to_dict
from rljax.runtime import engine

LEARNING_RATES = (0.01, 0.1, 1.0)
ALGORITHMS = ("reinforce", "reinforce_baseline", "ppo")
LABELS = {"reinforce": "REINFORCE", "reinforce_baseline": "REINFORCE + baseline", "ppo": "PPO"}
ENVS = {
    "CartPole-v1": {"threshold": 475.0, "ppo_clip_eps": 0.2},
    "Acrobot-v1": {"threshold": -100.0, "ppo_clip_eps": 0.03},
}

# Step budgets per run (env-step slots for REINFORCE, env steps for PPO).
FULL_BUDGETS = {
    ("CartPole-v1", "reinforce"): 400_000,
    ("CartPole-v1", "ppo"): 200_000,
    ("Acrobot-v1", "reinforce"): 500_000,
    ("Acrobot-v1", "ppo"): 200_000,
}
# The quick run's budgets and seeds: the smallest at which every claim gets a verdict on most
# seeds (each side reaches its threshold in more than half the seeds at its best lr);
# benchmarks/quick_verdicts.py measures how often over many base seeds.
QUICK_BUDGETS = {
    ("CartPole-v1", "reinforce"): 150_000,
    ("CartPole-v1", "ppo"): 100_000,
    ("Acrobot-v1", "reinforce"): 200_000,
    ("Acrobot-v1", "ppo"): 200_000,
}
QUICK_SEEDS = 3


def make_config(algorithm: str, env_id: str, learning_rate: float, budget: int,
                reinforce_optimizer: str) -> tuple[Any, Any]:
    """(algorithm module, Config) for one cell of the grid; `reinforce_optimizer` is the
    REINFORCE cells' 'adam' or 'sgd'."""
    if algorithm == "ppo":
        from rljax.algos import ppo

        return ppo, ppo.Config(
            env_id=env_id, total_timesteps=budget, learning_rate=learning_rate,
            clip_eps=ENVS[env_id]["ppo_clip_eps"],
        )
    from rljax.algos import reinforce

    # The notes' REINFORCE, whatever rljax's defaults (which add an entropy bonus and
    # bootstrap the cut) are.
    return reinforce, reinforce.Config(
        env_id=env_id, total_timesteps=budget, learning_rate=learning_rate,
        optimizer=reinforce_optimizer,
        baseline="value" if algorithm == "reinforce_baseline" else "none",
        **reinforce.EARLIER_DEFAULTS,
    )


def grid_cells(envs: tuple[str, ...], algorithms: tuple[str, ...], budgets: dict,
               reinforce_optimizer: str = "adam") -> list[tuple]:
    """(env_id, algorithm, module, configs over LEARNING_RATES) for each grid of the experiment;
    `budgets` maps (env_id, "reinforce" | "ppo") to steps per run."""
    cells = []
    for env_id in envs:
        for algorithm in algorithms:
            budget = budgets[(env_id, "ppo" if algorithm == "ppo" else "reinforce")]
            made = [make_config(algorithm, env_id, lr, budget, reinforce_optimizer)
                    for lr in LEARNING_RATES]
            cells.append((env_id, algorithm, made[0][0], [c for _, c in made]))
    return cells


def run_grid(module: Any, configs: list, key: jax.Array, num_seeds: int) -> tuple[dict, float, float]:
    """Train configs x seeds as ONE program; metrics [lrs, seeds, iterations, ...] as numpy,
    compile seconds, run seconds. Every learning rate sees the same seed keys."""
    (metrics, compile_s, run_s, _), = run_grids([(module, configs)], key, num_seeds)
    return metrics, compile_s, run_s


def _grid_store(module, configs, num_seeds, seed, cache_dir) -> tuple[str, str] | None:
    """(file stem, spec JSON) of a grid's stored result under `cache_dir`, or None without one."""
    if cache_dir is None:
        return None
    import hashlib

    spec = json.dumps({"module": module.__name__, "configs": [to_dict(c) for c in configs],
                       "num_seeds": num_seeds, "seed": seed}, sort_keys=True)
    return os.path.join(cache_dir, hashlib.sha256(spec.encode()).hexdigest()[:16]), spec


def _load_grid(store, log):
    """(metrics, compile_s, run_s) stored under `store`, or None if it is not there."""
    if store is None:
        return None
    name = store[0]
    if not (os.path.exists(name + ".npz") and os.path.exists(name + ".json")):
        return None
    with open(name + ".json") as f:
        info = json.load(f)
    with np.load(name + ".npz", allow_pickle=False) as data:
        metrics = {k: data[k] for k in data.files}
    log(f"reusing {name}.npz")
    return metrics, info["compile_s"], info["run_s"]


def _save_grid(store, metrics, compile_s, run_s) -> None:
    if store is None:
        return
    name, spec = store
    os.makedirs(os.path.dirname(name), exist_ok=True)
    np.savez(name + ".npz", **metrics)
    with open(name + ".json", "w") as f:
        json.dump({"spec": json.loads(spec), "compile_s": compile_s, "run_s": run_s}, f)


def run_grids(cells: list, key: jax.Array, num_seeds: int, seed: int = 0,
              cache_dir: str | None = None, log: Any = print, overlap: bool = False) -> list:
    """`run_grid` for every (module, configs) of `cells`, in order: (metrics, compile seconds,
    run seconds, whether it came from `cache_dir`) each. With `cache_dir` a grid's result is
    stored there and reused when the same configs, seeds and seed come again.

    With `overlap`, each program is dispatched as soon as it is compiled and not waited for:
    jax runs it asynchronously, so it runs on one core while the next one is traced and compiled
    on the other. Run seconds are from dispatch to results either way; overlapped, they overlap
    (and share the cores with) the next grids' compiles. Results do not depend on `overlap`.

    With several jax devices (a CPU split into one per core: `rljax.runtime.devices.use_cpu_cores`),
    each grid goes to the device with the fewest env steps queued so far, so grids run side by
    side, one per core; a grid's results do not depend on its device.
    """

    def finish(store, metrics, compile_s, start):
        metrics = jax.tree.map(np.asarray, jax.block_until_ready(metrics))
        result = (metrics, compile_s, time.perf_counter() - start)
        _save_grid(store, *result)
        return (*result, False)

    results: list = []
    devices = jax.local_devices()
    queued = [0] * len(devices)  # env steps per device, the grids' cost estimate
    for module, configs in cells:
        store = _grid_store(module, configs, num_seeds, seed, cache_dir)
        stored = _load_grid(store, log)
        if stored is not None:
            results.append((*stored, True))
            continue
        index = min(range(len(devices)), key=queued.__getitem__)
        queued[index] += sum(c.total_timesteps for c in configs)
        compiled, args, compile_s = engine.compile_grid(module, configs, key, num_seeds,
                                                        devices[index])
        start = time.perf_counter()
        metrics = compiled(*args)  # asynchronous: returns before the run ends
        pending = functools.partial(finish, store, metrics, compile_s, start)
        results.append(pending if overlap else pending())
    return [r() if callable(r) else r for r in results]
