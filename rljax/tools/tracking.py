"""Experiment tracking: metrics to TensorBoard and Weights & Biases while a run trains.

`rljax train/resume/sweep/eval/render --log tensorboard,wandb` open a `Logger` here (`open_logger`)
and hand it each chunk's metrics at the chunk boundaries the engine already has
(`log_metrics`): one scalar series per metric per seed (`seed_0/episode_return`) plus the mean
over seeds (`mean/episode_return`), env steps as the step axis. Python users pass a
`ProgressLogger` as `progress=` to an algorithm's `train`/`run` (the existing host hook).

The backends' packages are imported only when a backend is opened, never by importing this
module: without `--log` neither tensorboardX nor wandb is loaded. `parse_log` names a missing
package and the extra that installs it before anything compiles.

TensorBoard's events are written with tensorboardX (its event protos and `RecordWriter`) rather
than TensorBoard's own writer: tensorboardX is a small pure-Python package over protobuf and numpy,
which rljax already has, while TensorBoard's writer comes with the whole TensorBoard server and
its data server and is no public API without TensorFlow or PyTorch (sizes and import times:
docs/cli.md, from benchmarks/tracking_cost.py).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import secrets
from pathlib import Path
from typing import Any, Iterable, Mapping, Protocol, Sequence

BACKENDS = {"tensorboard": ("tensorboardX", "tensorboard"), "wandb": ("wandb", "wandb")}
"""--log name -> (the package it imports, the rljax extra that installs it)"""

TENSORBOARD_DIR = "tensorboard"
"""the event folder inside a run folder (`tensorboard --logdir runs/` finds every run's)"""

WANDB_ID_FILE = "wandb_run_id.txt"
"""where a run folder keeps its W&B run id, so resume, eval and render continue that run"""


class Logger(Protocol):
    """Where tracked values go: a TensorBoard event folder, a W&B run, or several (`MultiLogger`)."""

    def log_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """Scalars `{tag: value}` at env step `step` (steps of one tag only ever increase)."""

    def log_config(self, config: Mapping[str, Any]) -> None:
        """The run's configuration (a JSON-able dict)."""

    def log_file(self, name: str, path: Path) -> None:
        """A file the run made (a GIF of an episode) under `name`."""

    def flush(self) -> None:
        """Write what is buffered."""

    def close(self) -> None:
        """Flush and release the backend; the logger is not used after this."""


class MissingPackage(ValueError):
    """`--log` names a backend whose package is not installed (one line, naming the extra)."""


def parse_log(text: str | None) -> tuple[str, ...]:
    """The backends named by `--log` ("tensorboard", "wandb" or "tensorboard,wandb"; None or ""
    for none), checked before anything compiles: ValueError naming the allowed values for an
    unknown name, `MissingPackage` naming the extra to install for a missing package. Finds
    the package without importing it."""
    if not text:
        return ()
    names = tuple(dict.fromkeys(part.strip() for part in text.split(",")))
    unknown = [n for n in names if n not in BACKENDS]
    if unknown or not names:
        raise ValueError(f"--log {text!r}: allowed values are {', '.join(BACKENDS)} "
                         "(several separated by commas: tensorboard,wandb)")
    for name in names:
        package, extra = BACKENDS[name]
        if importlib.util.find_spec(package) is None:
            raise MissingPackage(f"--log {name} needs the {package} package: "
                                 f"pip install 'rljax[{extra}]'")
    return names


# --------------------------------------------------------------------------------------------
# backends


class TensorBoardLogger:
    """TensorBoard event files in `logdir`. With `purge_step`, TensorBoard drops the events an
    earlier writer left in the folder at steps >= `purge_step` (a resumed run writes those
    steps again), so a series never holds a step twice. One event per step carries every tag.

    Events are written in the caller's thread through tensorboardX's `RecordWriter` (its
    `FileWriter` hands each event to a writer thread through a multiprocessing queue, whose lock
    cost more than the event on a loaded machine) and reach the disk at least every
    `flush_secs` (checked as events come: an fsync each time, so not after every chunk) and on
    `flush`/`close`."""

    def __init__(self, logdir: Path | str, purge_step: int | None = None, flush_secs: float = 10.0):
        import socket
        import time

        from tensorboardX.proto.event_pb2 import Event, SessionLog
        from tensorboardX.record_writer import RecordWriter

        logdir = Path(logdir)
        logdir.mkdir(parents=True, exist_ok=True)
        # TensorBoard's file name, with a suffix that is unique and sorts in the order the
        # writers opened: TensorBoard reads a folder's files in name order, and a writer opened
        # in the same second (a quick resume) must neither replace the earlier file nor be read
        # before it (a pid or a random suffix would order them by chance)
        name = (f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}"
                f".{time.time_ns():020d}.{os.getpid()}")
        self.path = logdir / name
        self._writer = RecordWriter(str(self.path))
        self._flush_secs = flush_secs
        self._clock = time.monotonic
        self._flushed = self._clock()
        self._event = Event
        self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
        if purge_step is not None:
            # what TensorBoard's own writers write on restart: a START at the purge step
            self._write(Event(wall_time=time.time(), step=purge_step,
                              session_log=SessionLog(status=SessionLog.START)))
        self.flush()

    def _write(self, event: Any) -> None:
        self._writer.write(event.SerializeToString())
        if self._clock() - self._flushed >= self._flush_secs:
            self.flush()

    def _add(self, summary: Any, step: int) -> None:
        import time

        self._write(self._event(wall_time=time.time(), step=int(step), summary=summary))

    def log_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """One event at `step` holding every scalar."""
        from tensorboardX.proto.summary_pb2 import Summary

        values = [Summary.Value(tag=tag, simple_value=float(value)) for tag, value in scalars.items()]
        self._add(Summary(value=values), step)

    def log_config(self, config: Mapping[str, Any]) -> None:
        """The config as JSON text (TensorBoard's Text tab, tag "config")."""
        from tensorboardX.summary import text

        self._add(text("config", "```\n" + json.dumps(config, indent=2, default=str) + "\n```"), 0)

    def log_file(self, name: str, path: Path) -> None:
        """A GIF (or PNG) as an image summary; TensorBoard's Images tab plays an animated GIF."""
        from PIL import Image
        from tensorboardX.proto.summary_pb2 import Summary

        data = Path(path).read_bytes()
        with Image.open(path) as image:
            width, height = image.size
        picture = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=data)
        self._add(Summary(value=[Summary.Value(tag=name, image=picture)]), 0)

    def flush(self) -> None:
        """Write the buffered events to disk (fsync)."""
        self._writer.flush()
        self._flushed = self._clock()

    def close(self) -> None:
        """Flush and close the event file."""
        self.flush()
        self._writer.close()


class WandbLogger:
    """A W&B run (online, or offline with WANDB_MODE=offline) kept under `folder`/wandb, with
    `config` as its W&B config, `group` grouping a sweep's members. Its id is kept in
    `folder`/wandb_run_id.txt, so a resume, an eval or a render of the folder continues the same
    run. Env steps are the x axis through a logged "env_step" (W&B's own step counter cannot go
    back, which a resumed run's first steps would)."""

    def __init__(self, folder: Path | str, config: Mapping[str, Any] | None = None,
                 name: str | None = None, group: str | None = None, project: str = "rljax"):
        import wandb

        folder = Path(folder)
        id_file = folder / WANDB_ID_FILE
        run_id = id_file.read_text().strip() if id_file.is_file() else secrets.token_hex(4)
        id_file.write_text(run_id + "\n")
        self._wandb = wandb
        self.run = wandb.init(project=project, dir=str(folder), id=run_id, resume="allow",
                              name=name or folder.name, group=group,
                              config=None if config is None else dict(config))
        self.run.define_metric("env_step")
        self.run.define_metric("*", step_metric="env_step")

    def log_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """One history row: the scalars and `env_step`."""
        self.run.log({**{k: float(v) for k, v in scalars.items()}, "env_step": int(step)})

    def log_config(self, config: Mapping[str, Any]) -> None:
        """Merge `config` into the run's W&B config."""
        self.run.config.update(dict(config), allow_val_change=True)

    def log_file(self, name: str, path: Path) -> None:
        """A GIF as a W&B video (played in the run's media panel)."""
        self.run.log({name: self._wandb.Video(str(path), format="gif")})

    def flush(self) -> None:
        """W&B writes in its own process; nothing to do here."""

    def close(self) -> None:
        """Finish the run (syncs it, or closes its offline file)."""
        self.run.finish()


class MultiLogger:
    """Several loggers as one (`--log tensorboard,wandb`): each call goes to every one."""

    def __init__(self, loggers: Sequence[Logger]):
        self.loggers = list(loggers)

    def log_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """To every logger."""
        for logger in self.loggers:
            logger.log_scalars(step, scalars)

    def log_config(self, config: Mapping[str, Any]) -> None:
        """To every logger."""
        for logger in self.loggers:
            logger.log_config(config)

    def log_file(self, name: str, path: Path) -> None:
        """To every logger."""
        for logger in self.loggers:
            logger.log_file(name, path)

    def flush(self) -> None:
        """Every logger."""
        for logger in self.loggers:
            logger.flush()

    def close(self) -> None:
        """Every logger, each even if one before it fails."""
        errors = []
        for logger in self.loggers:
            try:
                logger.close()
            except Exception as error:  # noqa: BLE001 - the others still get closed
                errors.append(error)
        if errors:
            raise errors[0]


def open_logger(names: Iterable[str], folder: Path | str, config: Mapping[str, Any] | None = None,
                *, purge_step: int | None = None, name: str | None = None, group: str | None = None,
                subdir: str | None = None) -> MultiLogger:
    """The loggers `names` (from `parse_log`) for a run folder: TensorBoard events in
    `folder`/tensorboard[/`subdir`], a W&B run kept under `folder` (or `folder`/`subdir`); the
    config logged to each. `purge_step`: the first env step a resumed run writes again."""
    folder = Path(folder)
    loggers: list[Logger] = []
    for backend in names:
        if backend == "tensorboard":
            logdir = folder / TENSORBOARD_DIR / (subdir or "")
            fresh = not (logdir.is_dir() and any(logdir.iterdir()))
            loggers.append(TensorBoardLogger(logdir, purge_step=purge_step))
            if fresh and config is not None:  # once per event folder, not on resume or eval
                loggers[-1].log_config(config)
        elif backend == "wandb":
            home = folder / subdir if subdir else folder
            home.mkdir(parents=True, exist_ok=True)
            loggers.append(WandbLogger(home, config, name=name, group=group))
        else:
            raise ValueError(f"unknown logger {backend!r}: allowed are {', '.join(BACKENDS)}")
    return MultiLogger(loggers)


# --------------------------------------------------------------------------------------------
# metrics to tags


def log_metrics(logger: Logger, metrics: Mapping[str, Any], prefix: str = "") -> int:
    """Every iteration of a chunk's metrics (scalar leaves [S, n]: seeds x iterations) as one
    call of `logger.log_scalars` per iteration, at that iteration's env step (`env_steps` of
    seed 0; the seeds of one config step together): `{prefix}seed_{s}/{metric}` and
    `{prefix}mean/{metric}` (the mean over the seeds with a finite value). Returns the calls
    made. Python work per iteration, not per env step."""
    import numpy as np

    arrays = {k: np.asarray(v) for k, v in metrics.items()}
    scalars = {k: v.astype(float) for k, v in arrays.items() if v.ndim == 2 and k != "env_steps"}
    steps = arrays["env_steps"][0].astype(float)
    num_seeds = arrays["env_steps"].shape[0]
    means = {k: _finite_mean(v) for k, v in scalars.items()}
    logged = 0
    for i, step in enumerate(steps):
        if not math.isfinite(step):  # a sweep's grid point that ran fewer iterations: padding
            continue
        logged += 1
        row = {}
        for k, v in scalars.items():
            for s in range(num_seeds):
                row[f"{prefix}seed_{s}/{k}"] = v[s, i]
            row[f"{prefix}mean/{k}"] = means[k][i]
        logger.log_scalars(int(step), row)
    return logged


def log_evaluation(logger: Logger, per_seed: Sequence[float], step: int, prefix: str = "") -> None:
    """Greedy returns float[S] (each seed's mean over its episodes) as `{prefix}eval/seed_s/return`
    and `{prefix}eval/mean/return` at env step `step` (one seed's env steps)."""
    row = {f"{prefix}eval/seed_{s}/return": float(v) for s, v in enumerate(per_seed)}
    row[f"{prefix}eval/mean/return"] = sum(row.values()) / len(row)
    logger.log_scalars(int(step), row)


def _finite_mean(values: Any) -> Any:
    """float[n]: the mean over axis 0 of the finite entries (NaN where none is)."""
    import numpy as np

    finite = np.isfinite(values)
    count = finite.sum(axis=0)
    total = np.where(finite, values, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


class ProgressLogger:
    """A `progress=` hook for an algorithm's `train`/`run` (the host callback of
    `rljax.core.training.scan_iterations`) that logs every metrics dict it receives.

    Each call carries one member's scalar metrics at one iteration; under `jax.vmap` over
    `num_members` seeds the members' calls at one env step arrive in member order, so the k-th
    call at a step is `seed_k`, and once all `num_members` have come the step's `mean/` is
    logged too. The step axis is the metrics' `env_steps`. Nothing of this changes the program:
    it is the callback jax already makes.

        logger = tracking.ProgressLogger(tracking.TensorBoardLogger("runs/mine"), num_members=4)
        train = jax.jit(jax.vmap(lambda key: ppo.train(key, config, progress=logger)))
        train(jax.random.split(jax.random.key(0), 4))
        logger.close()
    """

    def __init__(self, logger: Logger, num_members: int = 1, prefix: str = ""):
        if not isinstance(num_members, int) or num_members < 1:
            raise ValueError(f"num_members must be a positive int, got {num_members!r}")
        self.logger = logger
        self.num_members = num_members
        self.prefix = prefix
        self._pending: dict[int, list[dict]] = {}

    def __call__(self, metrics: Mapping[str, Any]) -> None:
        """One member's scalar metrics at one iteration (called by jax on the host)."""
        step = int(metrics["env_steps"])
        values = {k: float(v) for k, v in metrics.items() if k != "env_steps"}
        seen = self._pending.setdefault(step, [])
        row = {f"{self.prefix}seed_{len(seen)}/{k}": v for k, v in values.items()}
        seen.append(values)
        if len(seen) == self.num_members:
            del self._pending[step]
            for k in values:
                finite = [m[k] for m in seen if math.isfinite(m[k])]
                row[f"{self.prefix}mean/{k}"] = sum(finite) / len(finite) if finite else math.nan
        self.logger.log_scalars(step, row)

    def flush(self) -> None:
        """Flush the logger."""
        self.logger.flush()

    def close(self) -> None:
        """Close the logger."""
        self.logger.close()
