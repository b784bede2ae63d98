"""Short runs of everything under `jax_enable_x64`, in a fresh process (x64 is process-global).

    python tests/x64_worker.py FLOAT32_RUN_FOLDER WORK_FOLDER

Prints one JSON line: for each algorithm the dtypes of its metrics and parameters, the same for
a tiny sweep and for a CLI train + eval, and what loading FLOAT32_RUN_FOLDER (written by a
float32 process) gives. tests/test_x64.py asserts on it.
"""

import io
import json
import os
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from rljax import cli
from rljax.runtime import checkpoint
from rljax.runtime import sweep  # noqa: E402
from rljax.algos import dqn, ppo, pqn, q_learning, reinforce, sac, td3  # noqa: E402
from tests.tiny import tiny_config, tiny_flags  # noqa: E402


def dtypes(tree):
    """Sorted distinct dtype names of a pytree's array leaves (typed keys left out)."""
    return sorted({str(x.dtype) for x in jax.tree.leaves(tree)
                   if not jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)})


def float_dtypes(metrics):
    return {name: str(value.dtype) for name, value in metrics.items()
            if jax.numpy.issubdtype(value.dtype, jax.numpy.floating)}


float32_run, work = Path(sys.argv[1]), Path(sys.argv[2])
report = {"x64": bool(jax.config.jax_enable_x64), "algorithms": {}}
for name, module in [("ppo", ppo), ("reinforce", reinforce), ("dqn", dqn), ("q_learning", q_learning),
                     ("pqn", pqn), ("sac", sac), ("td3", td3)]:
    state, metrics = jax.jit(module.train)(jax.random.key(0), tiny_config(name))
    params = state.q_table if name == "q_learning" else state.params
    report["algorithms"][name] = {
        "metric_dtypes": float_dtypes(metrics),
        "param_dtypes": dtypes(params),
        "episode_return": str(metrics["episode_return"].dtype),
    }

# the sweep's own machinery (vmap over members, evaluation) in float64; PPO's program was above
result = sweep.sweep(q_learning, jax.random.key(0), tiny_config("q_learning"), num_seeds=2,
                     grid={"learning_rate": [1e-3, 3e-4]}, num_eval_episodes=2)
report["sweep"] = {"metric_dtypes": float_dtypes(result["metrics"]),
                   "eval_returns": str(result["eval_returns"].dtype),
                   "shape": list(result["metrics"]["episode_return"].shape)}

out = work / "x64-run"
with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
    train_status = cli.main(["train", "q_learning", "--seeds", "2", "--no-progress", "--eval-episodes", "2",
                             "--out", str(out), *tiny_flags("q_learning")])
    eval_status = cli.main(["eval", str(out), "--episodes", "2"])
loaded = checkpoint.load(out / "checkpoint.msgpack")
report["cli"] = {"train_status": train_status, "eval_status": eval_status,
                 "state_dtypes": dtypes(loaded.state), "metric_dtypes": float_dtypes(loaded.metrics)}

try:
    checkpoint.load(float32_run / "checkpoint.msgpack")
    report["float32_load"] = "loaded"
except checkpoint.CheckpointError as error:
    report["float32_load"] = str(error)
errors = io.StringIO()
with redirect_stdout(io.StringIO()), redirect_stderr(errors):
    report["float32_eval_status"] = cli.main(["eval", str(float32_run), "--episodes", "2"])
report["float32_eval_stderr"] = errors.getvalue()
print(json.dumps(report))
