"""Runs a tiny DQN sweep in a fresh process (device count and distributed setup fixed at start).

    python tests/sweep_worker.py MODE [PROCESS_ID PORT]

MODE "devices": 2 CPU devices, prints JSON comparing 1-device and 2-device sweeps.
MODE "distributed": one of two processes (1 CPU device each) of a jax.distributed run.
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from rljax.runtime.devices import use_cpu_cores  # noqa: E402  (imports no jax)

MODE = sys.argv[1]
# the device count, kept beside the suite's own XLA flags (tests/conftest.py) that this inherits
use_cpu_cores(2 if MODE == "devices" else 1)

import jax  # noqa: E402

if MODE == "distributed":
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=f"127.0.0.1:{sys.argv[3]}", num_processes=2, process_id=int(sys.argv[2])
    )

import numpy as np  # noqa: E402

from rljax.runtime import sweep  # noqa: E402
from rljax.algos import dqn  # noqa: E402
from tests.tiny import tiny_config  # noqa: E402

# DQN: a network (sharded dots must still give the one-device bits), at half PPO's compile time.
# 3 points x 1 seed: 3 members, padded to 4 on 2 devices. A step size of 1e20 overflows float32
# in Adam's first steps.
GRID = {"learning_rate": [2.5e-4, 1e20, 2.5e-4]}


def summary(result):
    return {
        "episode_return": np.asarray(result["metrics"]["episode_return"]).tolist(),
        "q_loss": np.asarray(result["metrics"]["q_loss"]).tolist(),
        "diverged": np.asarray(result["metrics"]["diverged"]).astype(int).tolist(),
        "eval_returns": np.asarray(result["eval_returns"]).tolist(),
        "padded": [t["padded_members"] for t in result["timing"]],
        "devices": [t["num_devices"] for t in result["timing"]],
        "grid": result["grid"],
    }


config = tiny_config("dqn")
key = jax.random.key(0)
if MODE == "devices":
    one = sweep.sweep(dqn, key, config, num_seeds=1, grid=GRID, num_eval_episodes=3, devices=jax.devices()[:1])
    two = sweep.sweep(dqn, key, config, num_seeds=1, grid=GRID, num_eval_episodes=3, devices=jax.devices())
    print(json.dumps({"one": summary(one), "two": summary(two)}))
else:
    result = sweep.sweep(dqn, key, config, num_seeds=1, grid=GRID, num_eval_episodes=3)
    print("RESULT " + json.dumps(summary(result)), flush=True)
    jax.distributed.shutdown()
