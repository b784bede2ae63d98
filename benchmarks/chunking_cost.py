"""What `rljax train`'s default periodic checkpoints cost: the same PPO CartPole run with the
default chunks (about 10, one program) and with `--chunks 1` (a checkpoint only at the end),
alternated so both see the same machine load. Each run is its own process (no warm caches).

    PYTHONPATH=$PWD python benchmarks/chunking_cost.py [PAIRS] [TOTAL_TIMESTEPS]

Prints one JSON object: per run the training wall time (compile + run + checkpoints, from
summary.json's wall_s) and its parts, the median overhead of the default over --chunks 1, and
the part of it spent writing the extra checkpoints (summary.json's checkpoint_s).
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
total = int(sys.argv[2]) if len(sys.argv) > 2 else 100_000
base = ["train", "ppo", "--env", "CartPole-v1", "--total-timesteps", str(total), "--seeds", "1",
        "--eval-episodes", "10", "--no-progress"]
runs = {"default": [], "chunks_1": []}
with tempfile.TemporaryDirectory() as folder:
    for pair in range(pairs):
        order = ["default", "chunks_1"] if pair % 2 == 0 else ["chunks_1", "default"]
        for name in order:
            out = Path(folder) / f"{name}-{pair}"
            extra = [] if name == "default" else ["--chunks", "1"]
            load_before = os.getloadavg()[0]
            subprocess.run([sys.executable, "-m", "rljax", *base, *extra, "--out", str(out)],
                           check=True, capture_output=True)
            summary = json.loads((out / "summary.json").read_text())
            info = json.loads((out / "config.json").read_text())
            runs[name].append({"wall_s": summary["wall_s"], "compile_s": summary["compile_s"],
                               "run_s": summary["run_s"], "checkpoint_s": summary["checkpoint_s"],
                               "chunks": info["chunks"],
                               "load_before": load_before, "load_after": os.getloadavg()[0]})
median = {name: statistics.median(r["wall_s"] for r in values) for name, values in runs.items()}
median_of = lambda field: {name: statistics.median(r[field] for r in values)  # noqa: E731
                           for name, values in runs.items()}
pairwise = [d["wall_s"] / c["wall_s"] - 1 for d, c in zip(runs["default"], runs["chunks_1"])]
print(json.dumps({
    "command": "PYTHONPATH=$PWD python benchmarks/chunking_cost.py " + " ".join(sys.argv[1:]),
    "rljax_train_args": base,
    "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    "cpu_count": os.cpu_count(),
    "runs": runs,
    "median_wall_s": median,
    "median_overhead": median["default"] / median["chunks_1"] - 1,
    "median_run_s": median_of("run_s"),
    "median_compile_s": median_of("compile_s"),
    "median_checkpoint_s": median_of("checkpoint_s"),
    # the part of the overhead that is not load noise: time spent writing the extra checkpoints
    "checkpoint_overhead": (median_of("checkpoint_s")["default"] - median_of("checkpoint_s")["chunks_1"])
    / median["chunks_1"],
    "pairwise_overhead": pairwise,
}, indent=1))
