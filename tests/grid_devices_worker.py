"""Runs in a fresh process with 2 CPU devices for tests/test_experiment.py: where
`experiment.run_grids` puts its grids, and whether a grid's metrics depend on its device.
Prints one JSON line.

    python -m tests.grid_devices_worker
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from rljax.runtime.devices import use_cpu_cores  # noqa: E402  (imports no jax)

use_cpu_cores(2)

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rljax.runtime import engine  # noqa: E402
from rljax.tools import lecture as experiment  # noqa: E402
from rljax.algos import q_learning  # noqa: E402
from tests.tiny import tiny_config  # noqa: E402


def grid(steps: int, rates=(0.1, 0.5)) -> tuple:
    return q_learning, [tiny_config("q_learning", total_timesteps=steps, learning_rate=lr) for lr in rates]


placed = []
# run_grids compiles each grid through engine.compile_grid
compile_grid = engine.compile_grid


def recording(module, configs, key, num_seeds, device=None):
    placed.append(device.id)
    return compile_grid(module, configs, key, num_seeds, device)


engine.compile_grid = recording
key = jax.random.key(5)
# env steps per grid 2 x 600, 2 x 60, 2 x 60, 2 x 60: the first fills device 0, the next three
# go to device 1 until it has queued as much
cells = [grid(600), grid(60), grid(60, (0.2, 0.9)), grid(60, (0.3, 0.4))]
results = experiment.run_grids(cells, key, 2, overlap=True)
engine.compile_grid = compile_grid
same = []
for (module, configs), (metrics, *_) in zip(cells[:2], results[:2]):  # one grid from each device
    other = 1 - placed[len(same)]
    compiled, args, _ = compile_grid(module, configs, key, 2, jax.devices()[other])
    again = compiled(*args)
    same.append(all(np.array_equal(np.asarray(again[k]), metrics[k]) for k in metrics))
print(json.dumps({"devices": placed, "same_on_the_other_device": same}))
