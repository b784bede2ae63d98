"""The `rljax` command line: train, eval, render, plot, plot-objective, reproduce, sweep, resume.

Flags come from the dataclasses through tyro: every field of an algorithm's `Config` is a flag
of `rljax train ALGO` (`--learning-rate 3e-4`, `--num-envs 8`, `--env` for `--env-id`). Bad input
prints one line naming the problem and exits 2.

`rljax train` checkpoints about every tenth of the run (`--chunks`); Ctrl-C or SIGTERM stops it
after the running chunk's checkpoint (exit 130 or 143), `rljax resume FOLDER` continues it to
the same numbers, and the folder's status.json says whether the run is complete.

One module per command (train, resume, eval, render, plot with plot-objective, reproduce, sweep)
beside `options` (flags), `run_folder` (files) and `progress` (the bar); this one is `main`.
No module imports jax at import time: `main` may still split the CPU into devices first.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

from rljax.cli.eval import command_eval, evaluate_seeds
from rljax.cli.options import RunOptions, UsageError, options_class, parse, split_options
from rljax.cli.plot import command_plot, command_plot_objective, learning_curve
from rljax.cli.progress import Progress
from rljax.cli.render import command_render
from rljax.cli.reproduce import command_reproduce
from rljax.cli.resume import command_resume
from rljax.cli.run_folder import load_run, read_metrics_csv, run_is_complete, write_metrics_csv
from rljax.cli.sweep import command_sweep
from rljax.cli.train import Interrupted, auto_chunks, command_train

__all__ = [
    "main", "UsageError", "Interrupted", "RunOptions", "Progress", "options_class", "parse",
    "split_options", "auto_chunks", "learning_curve", "read_metrics_csv", "write_metrics_csv",
    "load_run", "run_is_complete", "evaluate_seeds",
]

COMMANDS = {
    "train": "train ALGO ({algorithms}) with vmapped seeds into a run folder",
    "resume": "continue an interrupted run folder from its last periodic checkpoint",
    "eval": "evaluate a run folder's final agents greedily",
    "render": "draw one episode of a run's agent as a GIF",
    "plot": "learning curves (mean and 95% bootstrap CI over seeds) of one or more runs",
    "plot-objective": "the lecture's figure of L^CLIP against the probability ratio r",
    "reproduce": "the lecture's REINFORCE-vs-PPO experiment (Appendix B) with figures and a report",
    "sweep": "seeds x a hyperparameter grid as one sharded program per static combination",
}


COMMAND_FUNCTIONS: dict[str, Callable[[list[str]], int]] = {
    "train": command_train,
    "resume": command_resume,
    "eval": command_eval,
    "render": command_render,
    "plot": command_plot,
    "plot-objective": command_plot_objective,
    "reproduce": command_reproduce,
    "sweep": command_sweep,
}


def _print_help() -> None:
    print("usage: rljax COMMAND [options]   (rljax COMMAND --help for a command's flags)\n")
    print("commands:")
    from rljax.algos.registry import algorithm_names  # the files in rljax/algos, no jax import

    for name, doc in COMMANDS.items():
        print(f"  {name:<15} {doc.format(algorithms=', '.join(algorithm_names()))}")


def _runs_several_members(argv: list[str]) -> bool:
    """Whether the command runs several vmapped members: `sweep`, `reproduce` (its grids run
    side by side, one per device), `--seeds N` with N > 1, or the resume of such a run."""
    if argv and argv[0] in ("sweep", "reproduce"):
        return True
    if argv[:1] == ["resume"]:
        seeds = _resumed_run(argv).get("seeds", 1)
        return isinstance(seeds, int) and seeds > 1
    if "--seeds" in argv[:-1]:
        value = argv[argv.index("--seeds") + 1]
    else:
        value = next((a.split("=", 1)[1] for a in argv if a.startswith("--seeds=")), "1")
    return value.isdigit() and int(value) > 1


def _resumed_run(argv: list[str]) -> dict:
    """For `rljax resume FOLDER`: the run's config.json ({} for another command, or no folder)."""
    import json
    from pathlib import Path

    folders = [a for a in argv[1:] if not a.startswith("-")] if argv[:1] == ["resume"] else []
    try:
        return json.loads((Path(folders[0]) / "config.json").read_text())
    except (IndexError, OSError, ValueError):
        return {}


def _recorded_devices(argv: list[str]) -> int | None:
    """For `rljax resume FOLDER`: the device count the run's seeds were laid out over, as its
    config.json records it (None: not a resume, or a folder written before it was recorded)."""
    devices = _resumed_run(argv).get("devices")
    return devices if isinstance(devices, int) and devices > 0 else None


def _apply_cpu_devices(argv: list[str]) -> list[str]:
    """`--cpu-devices N` (any command) splits the CPU into N XLA devices before jax starts.

    Without it, a command that runs several members (`sweep`, `reproduce`, `--seeds N` > 1) gets
    one CPU device per core, so its seeds (or grids) run on every core, and `rljax resume` gets
    the device count its run was trained on (recorded in config.json), so a resumed run continues
    in the same layout and gives the uninterrupted run's bytes. The user's own XLA_FLAGS device
    count, or a jax that has already started (rljax called from Python), is kept.
    """
    if "--cpu-devices" not in argv:
        recorded = _recorded_devices(argv)
        if (recorded is not None or _runs_several_members(argv)) and (
            "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", "")
        ):
            from rljax.runtime.devices import use_cpu_cores

            try:
                use_cpu_cores(recorded)
            except RuntimeError:  # jax already running in this process: leave it as it is
                pass
        return argv
    index = argv.index("--cpu-devices")
    try:
        count = int(argv[index + 1])
    except (IndexError, ValueError):
        raise UsageError("--cpu-devices needs a positive integer") from None
    from rljax.runtime.devices import use_cpu_cores

    use_cpu_cores(count)
    return argv[:index] + argv[index + 2:]


def _apply_cache(argv: list[str]) -> list[str]:
    """The persistent compilation cache, on unless `--no-cache` (any command) or `RLJAX_CACHE_DIR=`."""
    from rljax.runtime import cache

    if "--no-cache" in argv:
        return [a for a in argv if a != "--no-cache"]
    if cache.default_cache_dir() is not None:
        cache.quiet_xla_cpu_cache_logs()
        cache.enable_compilation_cache()
    return argv


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `rljax` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        argv = _apply_cpu_devices(argv)
        if argv and argv[0] not in ("-h", "--help"):
            argv = _apply_cache(argv)
        if not argv or argv[0] in ("-h", "--help"):
            _print_help()
            return 0 if argv else 2
        command, rest = argv[0], argv[1:]
        if command not in COMMAND_FUNCTIONS:
            raise UsageError(f"unknown command {command!r}: allowed are {', '.join(COMMANDS)}")
        return COMMAND_FUNCTIONS[command](rest)
    except UsageError as error:
        print(f"rljax: error: {error}", file=sys.stderr)
        return 2
    except Interrupted as stopped:
        print(f"rljax: {stopped}", file=sys.stderr)
        return 128 + stopped.signum
    except KeyboardInterrupt:
        print("rljax: interrupted; a run folder keeps its last checkpoint (rljax resume FOLDER)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
