"""Fixed-seed metrics of every algorithm's default run, stored so a refactor can prove it changed
nothing: `--write` records them, a plain run compares against the stored file.

Two sets: "short" (each algorithm's default Config with a small budget, what
tests/test_behaviour_unchanged.py replays in the suite) and "default" (the default Config as
it is, the whole run). Each run is one seed (key 0), jitted `train`, then a greedy `evaluate`
of 10 episodes on key 1. Stored per run: every metric's values as float.hex (bitwise) and a
sha256 of the final parameters' bytes. A set run under XLA_FLAGS is stored under its own name
(`set_name`): the suite's -O0 flags give other last bits than XLA's defaults.

    python -m benchmarks.behaviour_digest --write          # before the change
    python -m benchmarks.behaviour_digest                  # after: exit 1 on any difference
    python -m benchmarks.behaviour_digest --set short      # only the short runs
    XLA_FLAGS="--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false" \
        python -m benchmarks.behaviour_digest --write --set short   # what the suite replays
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
from pathlib import Path

import jax
import numpy as np

STORE = Path(__file__).resolve().parents[1] / "tests" / "data" / "behaviour_digest.json"

# Small budgets, every other field each algorithm's default.
SHORT_OVERRIDES = {
    "ppo": {"total_timesteps": 4 * 128 * 6},
    "reinforce": {"total_timesteps": 2 * 500 * 6},
    "dqn": {"total_timesteps": 12_000, "learning_starts": 1_000, "buffer_size": 2_000},
    "q_learning": {"total_timesteps": 16 * 25 * 20},
}
ALGORITHMS = ("ppo", "reinforce", "dqn", "q_learning")


def algorithm(name: str):
    """The algorithm module called `name` (the registry, wherever it lives)."""
    import importlib

    return importlib.import_module(f"rljax.algos.{name}")


def run_one(name: str, overrides: dict) -> dict:
    """{"metrics": {name: [hex floats]}, "params_sha256": str, "eval_returns": [hex]} of one run."""
    module = algorithm(name)
    config = module.Config(**overrides)
    state, metrics = jax.jit(module.train)(jax.random.key(0), config)
    returns = module.evaluate(jax.random.key(1), config, state, num_episodes=10)
    params = state.params if hasattr(state, "params") else state.q_table
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(params):
        digest.update(np.asarray(leaf).tobytes())
    as_hex = lambda x: [float(v).hex() for v in np.asarray(x, np.float64).ravel()]  # noqa: E731
    return {
        "overrides": overrides,
        "metrics": {k: as_hex(v) for k, v in sorted(metrics.items())},
        "params_sha256": digest.hexdigest(),
        "eval_returns": as_hex(returns),
    }


def set_name(which: str) -> str:
    """The stored name of a set run under this process's XLA_FLAGS ("short", or
    "short@--xla_backend_optimization_level=0 ..." under the test suite's flags): XLA's options
    change the last bits, so each flag set has its own record."""
    flags = os.environ.get("XLA_FLAGS", "").strip()
    return f"{which}@{flags}" if flags else which


def compute(sets: tuple[str, ...]) -> dict:
    """{set: {algorithm: run_one(...)}} for the named sets."""
    out = {}
    for which in sets:
        out[set_name(which)] = {
            name: run_one(name, SHORT_OVERRIDES[name] if which == "short" else {})
            for name in ALGORITHMS
        }
    return out


def differences(stored: dict, fresh: dict) -> list[str]:
    """Human-readable lines for every run whose metrics, parameters or returns differ."""
    lines = []
    for which, runs in fresh.items():
        for name, run in runs.items():
            old = stored.get(which, {}).get(name)
            if old is None:
                lines.append(f"{which}/{name}: not stored")
                continue
            for key in sorted(set(old["metrics"]) | set(run["metrics"])):
                if old["metrics"].get(key) != run["metrics"].get(key):
                    lines.append(f"{which}/{name}: metric {key} differs")
            if old["params_sha256"] != run["params_sha256"]:
                lines.append(f"{which}/{name}: final parameters differ")
            if old["eval_returns"] != run["eval_returns"]:
                lines.append(f"{which}/{name}: evaluation returns differ")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.behaviour_digest",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="store the digests (before a change)")
    parser.add_argument("--set", choices=("short", "default", "both"), default="both")
    args = parser.parse_args(argv)
    sets = ("short", "default") if args.set == "both" else (args.set,)
    fresh = compute(sets)
    if args.write:
        stored = json.loads(STORE.read_text()) if STORE.exists() else {}
        stored.update(fresh)
        stored["machine"] = {"processor": platform.processor() or platform.machine(),
                             "jax": jax.__version__, "python": platform.python_version()}
        STORE.parent.mkdir(parents=True, exist_ok=True)
        STORE.write_text(json.dumps(stored, indent=1) + "\n")
        print(f"wrote {STORE}")
        return 0
    found = differences(json.loads(STORE.read_text()), fresh)
    for line in found:
        print(line)
    print("identical" if not found else f"{len(found)} difference(s)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
