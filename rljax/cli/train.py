"""`rljax train ALGO`: vmapped seeds into a run folder, checkpointed about every tenth of the
run; Ctrl-C or SIGTERM stops it after the running chunk's checkpoint (`rljax resume`).
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from pathlib import Path
from typing import Any

from rljax.cli.eval import evaluate_seeds
from rljax.cli.options import (RunOptions, UsageError, log_backends, options_class, parse, split_options,
                               take_algorithm)
from rljax.cli.progress import Progress
from rljax.cli.run_folder import prepare_run_folder, write_json, write_metrics_csv, write_status
from rljax.tools.machine import machine_info


class Interrupted(Exception):
    """Training stopped on SIGINT/SIGTERM after checkpointing: one line, exit status 128 + signal."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


def command_train(args: list[str]) -> int:
    """`rljax train ALGO [--<Config field> VALUE ...]`: a new run folder, trained; the exit status."""
    from rljax import algos

    if args and args[0] in ("-h", "--help"):
        print("usage: rljax train {" + ",".join(algos.algorithm_names()) + "} [--<Config field> VALUE ...]")
        return 0
    algo_name, algo, rest = take_algorithm(args, "train")
    values = parse(options_class(algo_name, algo.Config), rest, f"rljax train {algo_name}")
    options, config = split_options(values, algo, rest)
    for name in ("seeds", "eval_episodes", "chunks"):
        value = getattr(options, name)
        if value is not None and value < 1:
            raise UsageError(f"rljax train: --{name.replace('_', '-')} must be a positive integer")
    if options.chunks is None:
        options = dataclasses.replace(options, chunks=auto_chunks(config.num_iterations))
    log_backends(options.log, f"rljax train {algo_name}")
    folder = prepare_run_folder(options.out, algo_name, config.env_id, options.overwrite)
    return train_into(folder, algo_name, algo, config, options)


# The default periodic checkpoint: about every tenth of the run.
DEFAULT_CHUNKS = 10


def auto_chunks(num_iterations: int, target: int = DEFAULT_CHUNKS) -> int:
    """The default checkpoint count: the divisor of `num_iterations` nearest `target` in
    [target/2, 2 target], so checkpoints fall at equal intervals; `target` itself if none
    divides it; `num_iterations` when that is at most `target` (a checkpoint per iteration)."""
    if num_iterations <= target:
        return num_iterations
    candidates = [k for k in range(max(1, target // 2), 2 * target + 1) if num_iterations % k == 0]
    return min(candidates, key=lambda k: (abs(k - target), k)) if candidates else target


class _StopOnSignal:
    """While training: SIGINT/SIGTERM let the running chunk finish and be checkpointed, then
    stop (a compiled chunk cannot be cut short anyway); a second signal stops at once."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __enter__(self) -> "_StopOnSignal":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def train_into(folder: Path, algo_name: str, algo: Any, config: Any, options: RunOptions,
               resume: Any = None) -> int:
    """Train `config` over `options.seeds` seeds into `folder` (from `resume`: {iterations,
    state [S, ...], metrics [S, iterations done]} when continuing), checkpointing as it goes,
    then evaluate and write metrics.csv, summary.json and status.json; the exit status."""
    import jax
    import numpy as np

    from rljax.core.config import to_dict
    from rljax.runtime import checkpoint, engine

    run_info = {
        "algo": algo_name,
        "config": to_dict(config),
        "seeds": options.seeds,
        "seed": options.seed,
        "eval_episodes": options.eval_episodes,
        "chunks": options.chunks,
        "tuned": options.tuned,
        # the seeds' device layout, which `rljax resume` restores: vmapped members give the same
        # bytes only within the same layout (a member alone on a device vs two sharing one)
        "devices": len(engine.seed_devices(options.seeds)),
        "log": options.log,
    }
    total = config.num_iterations
    if resume is None:
        write_json(folder / "config.json", run_info)
        write_status(folder, 0, total, complete=False)
    keys = jax.random.split(jax.random.key(options.seed), options.seeds)
    done_before = 0 if resume is None else int(resume["iterations"])
    earlier = [] if resume is None else [jax.device_get(resume["metrics"])]
    steps_per_iteration = config.steps_per_iteration
    progress = None
    if options.progress:
        progress = Progress(total * steps_per_iteration * options.seeds, options.seeds,
                            start_steps=done_before * steps_per_iteration * options.seeds)
    # A checkpoint at the first chunk boundary past each 1/chunks of the run (the last: its end).
    pending = [t for t in (-(-total * i // options.chunks) for i in range(1, options.chunks + 1))
               if t > done_before]

    def save(state, parts, done):
        if (stop.signum is not None and done < total) or (pending and done >= pending[0]):
            while pending and pending[0] <= done:
                pending.pop(0)
            saving = time.perf_counter()
            merged = {k: np.concatenate([m[k] for m in earlier + parts], axis=1) for k in parts[0]}
            checkpoint.save(folder / "checkpoint.msgpack", algo_name, config, state, merged,
                            num_seeds=options.seeds, extra={"iterations": done}, overwrite=True)
            write_status(folder, done, total, complete=False)
            checkpoint_s[0] += time.perf_counter() - saving
        if stop.signum is not None and done < total:  # also a signal that came while saving
            raise Interrupted(
                f"interrupted ({signal.Signals(stop.signum).name}) after {done} of {total} "
                f"iterations; continue with: rljax resume {folder}", stop.signum)

    logger = None
    backends = log_backends(options.log, f"rljax train {algo_name}")
    if backends:
        from rljax.tools import tracking

        # a resumed run writes the steps after its checkpoint again: TensorBoard drops any an
        # earlier process wrote past it (a run killed between checkpoints)
        purge = None if resume is None else done_before * steps_per_iteration + 1
        logger = tracking.open_logger(backends, folder, run_info, purge_step=purge, name=folder.name)

    def on_chunk(state, parts, done):
        if logger is not None:  # this chunk's iterations, before a signal may stop the run
            tracking.log_metrics(logger, parts[-1])
        save(state, parts, done)

    target_chunks = engine.PROGRESS_CHUNKS if options.progress else len(pending)
    checkpoint_s = [0.0]  # time spent writing checkpoints (summary.json)
    start = time.perf_counter()
    try:
        with _StopOnSignal() as stop:
            state, metrics, compile_s, run_s = engine.train_seeds(
                algo, config, keys, None if resume is None else resume["state"], progress=progress,
                start_iteration=done_before, on_chunk=on_chunk, target_chunks=target_chunks)
    except BaseException:
        if logger is not None:  # Ctrl-C, SIGTERM: what was logged stays readable
            logger.close()
        raise
    finally:
        if progress is not None:
            progress.close()
    wall_s = time.perf_counter() - start
    metrics = {k: np.concatenate([m[k] for m in earlier] + [metrics[k]], axis=1) for k in metrics}
    write_metrics_csv(folder / "metrics.csv", metrics)
    returns = evaluate_seeds(algo, config, state, options.eval_episodes, options.seed)
    per_seed = returns.mean(axis=1)
    env_steps = int(np.asarray(metrics["env_steps"])[:, -1].sum())
    steps_run = (total - done_before) * steps_per_iteration * options.seeds
    from rljax.core import stats

    score, low, high = stats.iqm_ci(per_seed)
    rate = steps_run / max(run_s, 1e-9)
    num_devices = len(engine.seed_devices(options.seeds))
    summary = {
        "algo": algo_name,
        "env_id": config.env_id,
        "seeds": options.seeds,
        "eval_episodes": options.eval_episodes,
        "eval_return_mean": float(per_seed.mean()),
        "eval_return_per_seed": per_seed.tolist(),
        "eval_return_iqm": score,
        "eval_return_iqm_ci95": [low, high],
        "diverged_seeds": int(np.asarray(metrics["diverged"])[:, -1].sum()),
        "wall_s": wall_s,
        "compile_s": compile_s,
        "env_steps_total": env_steps,
        "run_s": run_s,
        "checkpoint_s": checkpoint_s[0],
        "env_steps_per_s": rate,
        "env_steps_per_s_counts": "all seeds together, running time only (compilation excluded)",
        "devices": num_devices,
        "machine": machine_info(),
    }
    write_json(folder / "summary.json", summary)
    if logger is not None:
        tracking.log_evaluation(logger, per_seed, env_steps // options.seeds)
        logger.close()
    write_status(folder, total, total, complete=True)
    print(
        f"{algo_name} {config.env_id}: {options.seeds} seed(s), greedy return "
        f"{summary['eval_return_mean']:.1f} (IQM {summary['eval_return_iqm']:.1f}, 95% CI "
        f"[{low:.1f}, {high:.1f}]), {summary['diverged_seeds']} diverged, "
        f"{rate:,.0f} env steps/s (all seeds, {num_devices} device{'s' if num_devices > 1 else ''}), "
        f"compile {compile_s:.1f} s -> {folder}"
    )
    return 0

