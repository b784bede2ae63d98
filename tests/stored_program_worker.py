"""Runs in a fresh process for tests/test_cache.py: compiles a program through
`rljax.runtime.cache.compile_stored` (or a tiny experiment grid), then prints one JSON line with how
many times the Python function was traced and a digest of the result's bytes.

    python -m tests.stored_program_worker unit|grid CACHE_DIR   (CACHE_DIR "" : no cache)
"""

from __future__ import annotations

import hashlib
import json
import sys

import jax
import numpy as np

from rljax.runtime import cache

traces = 0


def count_traces(module, name: str) -> None:
    """Replace `module.name` by a wrapper that adds one to `traces` per call: under jit, per trace."""
    original = getattr(module, name)

    def counted(*args, **kwargs):
        global traces
        traces += 1
        return original(*args, **kwargs)

    setattr(module, name, counted)


def digest(tree) -> str:
    hasher = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        hasher.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return hasher.hexdigest()


def unit() -> dict:
    """A flax network with orthogonal (QR) init, trained by SGD for 20 steps in a scan."""
    import flax.linen as nn
    import jax.numpy as jnp

    network = nn.Dense(8, kernel_init=nn.initializers.orthogonal())

    def train(key_data, inputs):
        global traces
        traces += 1
        params = network.init(jax.random.wrap_key_data(key_data), inputs)

        def step(params, _):
            loss, grads = jax.value_and_grad(lambda p: jnp.mean(network.apply(p, inputs) ** 2))(params)
            return jax.tree.map(lambda p, g: p - 0.1 * g, params, grads), loss

        params, losses = jax.lax.scan(step, params, None, length=20)
        return {"losses": losses, "kernel": params["params"]["kernel"]}

    args = (jax.random.key_data(jax.random.key(3)), np.linspace(-1, 1, 32, dtype=np.float32).reshape(4, 8))
    compiled = cache.compile_stored(train, args, {"program": "tests.stored_program_worker.unit"})
    return compiled(*args)


def grid() -> dict:
    """experiment.run_grids on a tiny grid (tabular Q-learning, the cheapest program to build:
    the path is the same for every algorithm) of two learning rates x two seeds."""
    from rljax.tools import lecture as experiment
    from rljax.algos import q_learning
    from tests.tiny import tiny_config

    count_traces(q_learning, "train")
    configs = [tiny_config("q_learning", learning_rate=lr) for lr in (0.1, 0.5)]
    (metrics, _, _, _), = experiment.run_grids([(q_learning, configs)], jax.random.key(0), 2)
    return metrics


if __name__ == "__main__":
    mode, folder = sys.argv[1], sys.argv[2]
    if folder:
        cache.enable_compilation_cache(folder)
    result = unit() if mode == "unit" else grid()
    print(json.dumps({"traces": traces, "digest": digest(result)}))
