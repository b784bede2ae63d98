"""`rljax resume FOLDER`: continue an interrupted run from its last periodic checkpoint, to the
numbers the uninterrupted run would have given.
"""

from __future__ import annotations

from pathlib import Path

from rljax.cli.options import RunOptions, UsageError, log_backends, parse, positional_class
from rljax.cli.run_folder import STATUS_FILE, load_run, run_is_complete
from rljax.cli.train import train_into


def command_resume(args: list[str]) -> int:
    """`rljax resume FOLDER`: train an interrupted run from its checkpoint to the end; the exit status."""
    from rljax import algos

    values = parse(positional_class("Resume", "run", {
        "progress": (bool, True, "show a progress bar"),
        "log": (str, "", "tracking backends (tensorboard, wandb); default: those the run was trained with"),
    }), args, "rljax resume")
    path = Path(values.run)
    if (path / "config.json").is_file() and run_is_complete(path):
        raise UsageError(f"{path} is a complete run ({STATUS_FILE}); there is nothing to resume")
    path, info, ckpt = load_run(values.run)
    log = values.log or info.get("log")
    log_backends(log, "rljax resume")
    iterations = int(ckpt.extra.get("iterations", 0))
    options = RunOptions(seeds=info["seeds"], seed=info["seed"], out=str(path),
                         eval_episodes=info["eval_episodes"], chunks=info["chunks"],
                         progress=values.progress, tuned=info.get("tuned", False), log=log)
    resume = {"iterations": iterations, "state": ckpt.state, "metrics": ckpt.metrics}
    return train_into(path, info["algo"], algos.get(info["algo"]), ckpt.config, options, resume)
