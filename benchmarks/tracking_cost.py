"""What `--log tensorboard` costs a run, and what each TensorBoard writer costs to install and import.

1. The run: `rljax train ppo --env CartPole-v1 --seeds 4` with and without `--log tensorboard`,
   alternating (plain, logged, plain, logged, ...) in fresh processes sharing one warm
   compilation cache, so both load the same programs. A run's training time is its
   summary.json's `wall_s - compile_s`: the chunks running, the host work between them (the
   progress bar, checkpoints and, with --log, the events) and nothing of evaluation. The
   progress bar is on (its default), so the run has 50 chunks and writes events 50 times.
2. The logging alone, in this process: the logged run's metrics.csv cut into the same chunks,
   each written with `tracking.log_metrics` into a fresh event folder, then closed (what the
   run did between its chunks and at its end), median of `--rounds`: the cost without the noise of the runs'
   machine (a loaded machine moves a whole run's time by more than the logging takes).
3. The writers: the installed size of each package's own files (`importlib.metadata`), and the
   time `import` takes in a fresh process after jax and numpy (what `rljax train` has loaded by
   then), median of `--rounds`: tensorboardX's `FileWriter` against TensorBoard's own
   `EventFileWriter` (TensorBoard's only writer that needs neither TensorFlow nor PyTorch).

    python -m benchmarks.tracking_cost [--rounds 7] [--timesteps 131072]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

IMPORTS = {
    "tensorboardX": "from tensorboardX.writer import FileWriter",
    # tensorboardX imports google-cloud-storage when it is installed (for gs:// logdirs)
    "tensorboardX_without_gcs": "import sys; sys.modules['google.cloud.storage'] = None; "
                                "from tensorboardX.writer import FileWriter",
    "tensorboard": "from tensorboard.summary.writer.event_file_writer import EventFileWriter",
}
_IMPORT_CHILD = """
import json, time
import jax, numpy, google.protobuf
start = time.perf_counter()
exec({statement!r})
print(json.dumps(time.perf_counter() - start))
"""
SIZES = {"tensorboardX": ["tensorboardX"], "tensorboard": ["tensorboard", "tensorboard-data-server"],
         "wandb": ["wandb"]}


def installed_mb(distributions: list[str]) -> float:
    """MB of the files the distributions installed (their RECORD)."""
    total = 0
    for name in distributions:
        for file in importlib.metadata.distribution(name).files or ():
            path = Path(file.locate())
            if path.is_file():
                total += path.stat().st_size
    return total / 1e6


def import_s(statement: str) -> float:
    """Seconds `statement` takes in a fresh process that has imported jax and numpy."""
    done = subprocess.run([sys.executable, "-c", _IMPORT_CHILD.format(statement=statement)],
                          capture_output=True, text=True, timeout=300, check=True, env=_env())
    return json.loads(done.stdout.strip().splitlines()[-1])


def _env(**extra: str) -> dict:
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, **extra}


def train(folder: Path, flags: list[str], cache: Path) -> dict:
    """One fresh `rljax train` process; its summary.json."""
    command = [sys.executable, "-m", "rljax", "train", *flags, "--out", str(folder), "--overwrite"]
    subprocess.run(command, capture_output=True, text=True, timeout=1800, check=True,
                   env=_env(RLJAX_CACHE_DIR=str(cache)))
    return json.loads((folder / "summary.json").read_text())


def log_alone(run: Path, logdir: Path, native_crc: bool = True) -> float:
    """Seconds to write `run`'s metrics.csv as `rljax train --log tensorboard` writes it: in the
    engine's chunks (`chunk_sizes(iterations, PROGRESS_CHUNKS)`), then closed (flushed). With
    `native_crc` False, tensorboardX's pure-Python CRC-32C of each record instead of the
    `crc32c` package's (what a tensorboardX without that package does)."""
    import time

    import numpy as np
    from tensorboardX import crc32c, record_writer

    from rljax.cli.run_folder import read_metrics_csv
    from rljax.core.training import chunk_sizes
    from rljax.runtime.engine import PROGRESS_CHUNKS
    from rljax.tools import tracking

    metrics = read_metrics_csv(run / "metrics.csv")
    num_iterations = metrics["env_steps"].shape[1]
    bounds = np.cumsum([0, *chunk_sizes(num_iterations, PROGRESS_CHUNKS)])
    chunks = [{k: v[:, a:b] for k, v in metrics.items()} for a, b in zip(bounds[:-1], bounds[1:])]
    native = record_writer.crc32c
    if not native_crc:
        record_writer.crc32c = crc32c._crc32c
    try:
        start = time.perf_counter()
        logger = tracking.TensorBoardLogger(logdir)
        for chunk in chunks:
            tracking.log_metrics(logger, chunk)
        logger.close()
        return time.perf_counter() - start
    finally:
        record_writer.crc32c = native


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.tracking_cost", description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--timesteps", type=int, default=131072)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "tracking_cost.json")
    args = parser.parse_args()

    from benchmarks import _provenance

    provenance = _provenance.provenance()
    flags = ["ppo", "--env", "CartPole-v1", "--seeds", "4", "--total-timesteps", str(args.timesteps),
             "--eval-episodes", "1"]
    work = Path(tempfile.mkdtemp(prefix="tracking_cost_"))
    try:
        cache = work / "cache"
        train(work / "warm", flags, cache)  # fills the cache: every timed run loads the same programs
        samples = {"plain": [], "tensorboard": []}
        for _ in range(args.rounds):
            for case, extra in (("plain", []), ("tensorboard", ["--log", "tensorboard"])):
                summary = train(work / case, flags + extra, cache)
                samples[case].append({"train_s": summary["wall_s"] - summary["compile_s"],
                                      "run_s": summary["run_s"], "compile_s": summary["compile_s"]})
        events = sum(p.stat().st_size for p in (work / "tensorboard" / "tensorboard").iterdir())
        log_alone(work / "tensorboard", work / "alone_warm")  # imports tensorboardX's modules
        logging = [log_alone(work / "tensorboard", work / f"alone_{i}") for i in range(args.rounds)]
        logging_py = [log_alone(work / "tensorboard", work / f"alone_py_{i}", native_crc=False)
                      for i in range(args.rounds)]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    writers = {name: {"installed_mb": installed_mb(SIZES[name]),
                      "version": importlib.metadata.version(SIZES[name][0])} for name in SIZES}
    imports = {name: statistics.median(import_s(statement) for _ in range(args.rounds))
               for name, statement in IMPORTS.items()}
    gcs = importlib.util.find_spec("google.cloud.storage") is not None
    _provenance.finish(provenance)
    medians = {case: statistics.median(s["train_s"] for s in runs) for case, runs in samples.items()}
    result = {
        "command": "rljax train " + " ".join(flags),
        "rounds": args.rounds,
        "train_s_median": medians,
        "overhead": medians["tensorboard"] / medians["plain"] - 1,
        "logging_alone_s_median": statistics.median(logging),
        "logging_alone_over_plain": statistics.median(logging) / medians["plain"],
        "logging_alone_s": logging,
        "logging_alone_pure_python_crc_s_median": statistics.median(logging_py),
        "logging_alone_pure_python_crc_s": logging_py,
        "crc32c_native": importlib.util.find_spec("crc32c") is not None,
        "event_bytes": events,
        "samples": samples,
        "writers": writers,
        "import_s_after_jax_median": imports,
        "google_cloud_storage_installed": gcs,
        "provenance": provenance,
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"train s, median of {args.rounds}: plain {medians['plain']:.2f}, --log tensorboard "
          f"{medians['tensorboard']:.2f} ({100 * result['overhead']:+.1f}%); the logging alone "
          f"{result['logging_alone_s_median']:.3f} s ({100 * result['logging_alone_over_plain']:.2f}%)")
    for name, row in writers.items():
        print(f"{name}: {row['installed_mb']:.2f} MB installed")
    for name, seconds in imports.items():
        print(f"import {name}: {seconds:.3f} s after jax")


if __name__ == "__main__":
    main()
