"""The `rljax` command line: train, eval, render, plot, plot-objective, reproduce, sweep, resume.

Flags come from the dataclasses through tyro: every field of an algorithm's `Config` is a flag
of `rljax train ALGO` (`--learning-rate 3e-4`, `--num-envs 8`, `--env` for `--env-id`). Bad input
prints one line naming the problem and exits 2.

`rljax train` checkpoints about every tenth of the run (`--chunks`); Ctrl-C or SIGTERM stops it
after the running chunk's checkpoint (exit 130 or 143), `rljax resume FOLDER` continues it to
the same numbers, and the folder's status.json says whether the run is complete.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Annotated, Any, Callable, Optional

from rljax.tools.machine import machine_info

COMMANDS = {
    "train": "train ALGO (ppo, reinforce, dqn, q_learning) with vmapped seeds into a run folder",
    "resume": "continue an interrupted run folder from its last periodic checkpoint",
    "eval": "evaluate a run folder's final agents greedily",
    "render": "draw one episode of a run's agent as a GIF",
    "plot": "learning curves (mean and 95% bootstrap CI over seeds) of one or more runs",
    "plot-objective": "the lecture's figure of L^CLIP against the probability ratio r",
    "reproduce": "the lecture's REINFORCE-vs-PPO experiment (Appendix B) with figures and a report",
    "sweep": "seeds x a hyperparameter grid as one sharded program per static combination",
}


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


class Interrupted(Exception):
    """Training stopped on SIGINT/SIGTERM after checkpointing: one line, exit status 128 + signal."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


# --------------------------------------------------------------------------------------------
# option dataclasses built from the algorithms' Configs


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """Options of `rljax train` that are not the algorithm's Config."""

    seeds: int = 1
    """number of seeds, trained as one vmapped program"""
    seed: int = 0
    """base random seed; seed keys are split from it"""
    out: Optional[str] = None
    """run folder (default runs/ALGO-ENV-TIMESTAMP); never overwritten without --overwrite"""
    overwrite: bool = False
    """replace an existing run folder"""
    eval_episodes: int = 100
    """greedy evaluation episodes per seed after training"""
    chunks: Optional[int] = None
    """checkpoints per run: one about every 1/chunks of the iterations and one at the end
    (default: about 10, see `auto_chunks`; 1: only at the end), so an interrupted run
    (Ctrl-C, SIGTERM) continues with `rljax resume`"""
    progress: bool = True
    """show the compiling phase and a progress bar (updated between chunks of iterations)"""
    tuned: bool = False
    """start from the algorithm's tuned preset for --env (rljax.ALGO.tuned: its budget
    included); the other Config flags given override the preset's fields"""


def _flag_type(default: Any) -> Any:
    if isinstance(default, bool):
        return bool
    if isinstance(default, int):
        return int
    if isinstance(default, float):
        return float
    if isinstance(default, str):
        return str
    if isinstance(default, tuple):
        return tuple[int, ...] if all(isinstance(v, int) for v in default) else tuple[float, ...]
    return type(default)


def options_class(algo_name: str, config_cls: type) -> type:
    """A plain dataclass with RunOptions' fields and every Config field, for tyro."""
    import tyro

    fields = []
    for f in dataclasses.fields(RunOptions):
        fields.append((f.name, f.type if not isinstance(f.type, str) else eval(f.type), f.default))
    for f in dataclasses.fields(config_cls):
        doc = f.metadata.get("doc", "")
        aliases = ("--env",) if f.name == "env_id" else ()
        annotation = Annotated[_flag_type(f.default), tyro.conf.arg(help=doc, aliases=aliases)]
        fields.append((f.name, annotation, dataclasses.field(default=f.default)))
    cls = dataclasses.make_dataclass(f"Train{algo_name.title()}", fields, frozen=True)
    cls.__doc__ = f"Train {algo_name} on an environment (all Config fields are flags)."
    return cls


def _split_options(values: Any, algo: Any, args: list[str]) -> tuple[RunOptions, Any]:
    """(RunOptions, Config) from parsed flags; with --tuned the Config starts from the preset,
    and only the Config flags present in `args` override its fields."""
    run_names = {f.name for f in dataclasses.fields(RunOptions)}
    as_dict = dataclasses.asdict(values)
    options = RunOptions(**{k: as_dict[k] for k in run_names})
    config_values = {k: v for k, v in as_dict.items() if k not in run_names}
    try:
        if options.tuned and not hasattr(algo, "tuned"):
            raise UsageError(f"--tuned: {algo.Config.ALGORITHM} has no tuned presets")
        if options.tuned:
            given = _given_fields(args, config_values)
            overrides = {k: config_values[k] for k in given if k != "env_id"}
            config = algo.tuned(config_values["env_id"], **overrides)
        else:
            config = algo.Config(**config_values)
    except (ValueError, TypeError) as error:
        raise UsageError(str(error)) from None
    return options, config


def _given_fields(args: list[str], names: Any) -> set[str]:
    """The Config fields among `names` that `args` sets (--field, --no-field, --env)."""
    given = set()
    for arg in _normalise_flags(args):
        if not arg.startswith("--"):
            continue
        flag = arg[2:].split("=", 1)[0]
        field = "env_id" if flag == "env" else flag.replace("-", "_")
        if field not in names and field.startswith("no_"):
            field = field[3:]
        if field in names:
            given.add(field)
    return given


def _normalise_flags(args: list[str]) -> list[str]:
    """Accept --field_name as well as --field-name."""
    out = []
    for arg in args:
        if arg.startswith("--") and "_" in arg.split("=", 1)[0]:
            name, *rest = arg.split("=", 1)
            arg = "=".join([name.replace("_", "-"), *rest])
        out.append(arg)
    return out


def _parse(cls: type, args: list[str], prog: str) -> Any:
    """tyro.cli with a one-line error instead of a traceback or a page of help."""
    import tyro

    args = _normalise_flags(args)
    if any(a in ("-h", "--help") for a in args):
        return tyro.cli(cls, args=args, prog=prog)
    _check_flags(cls, args, prog)
    try:
        return tyro.cli(cls, args=args, prog=prog, console_outputs=False)
    except SystemExit as exit_:
        if exit_.code in (0, None):
            raise
        raise UsageError(f"{prog}: invalid arguments {' '.join(args)!r} (see {prog} --help)") from None


def _check_flags(cls: type, args: list[str], prog: str) -> None:
    """Name an unknown flag or a value of the wrong type before tyro sees it."""
    import typing

    hints = typing.get_type_hints(cls, include_extras=True)
    known = {}
    for f in dataclasses.fields(cls):
        base = hints[f.name]
        if typing.get_origin(base) is Annotated:
            base = typing.get_args(base)[0]
        if typing.get_origin(base) is typing.Union:  # Optional[int]: its value must be an int
            base = next(a for a in typing.get_args(base) if a is not type(None))
        known["--" + f.name.replace("_", "-")] = base
        if f.name == "env_id":
            known["--env"] = base
        if base is bool:
            known["--no-" + f.name.replace("_", "-")] = bool
    i = 0
    while i < len(args):
        arg = args[i]
        if not arg.startswith("--"):
            i += 1
            continue
        name, _, inline = arg.partition("=")
        if name not in known:
            allowed = ", ".join(sorted(k for k in known if not k.startswith("--no-")))
            raise UsageError(f"{prog}: unknown option {name}; allowed: {allowed}")
        kind = known[name]
        if kind is bool:
            i += 1
            continue
        value = inline if inline else (args[i + 1] if i + 1 < len(args) else None)
        if value is None:
            raise UsageError(f"{prog}: option {name} needs a value")
        if kind in (int, float):
            try:
                kind(value)
            except ValueError:
                raise UsageError(
                    f"{prog}: option {name} expects {kind.__name__}, got {value!r}"
                ) from None
        i += 1 if inline else 2


# --------------------------------------------------------------------------------------------
# run folders


def prepare_run_folder(out: str | None, algo: str, env_id: str, overwrite: bool) -> Path:
    """Create the run folder; an existing one is an error unless `overwrite`."""
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = os.path.join("runs", f"{algo}-{env_id}-{stamp}")
    path = Path(out)
    if path.exists():
        if not overwrite:
            raise UsageError(f"run folder {path} exists; pass --overwrite to replace it")
        if not (path / "config.json").exists() and any(path.iterdir()):
            raise UsageError(f"{path} exists and is not an rljax run folder; refusing to replace it")
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


def write_json(path: Path, data: Any) -> None:
    from rljax.runtime.atomic import atomic_write

    text = (json.dumps(data, indent=2, default=_json_default) + "\n").encode()
    atomic_write(path, lambda handle: handle.write(text))


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return str(value)


def write_metrics_csv(path: Path, metrics: dict[str, Any]) -> None:
    """A row per iteration per seed: seed, iteration, then every scalar metric."""
    import numpy as np

    arrays = {k: np.asarray(v) for k, v in metrics.items()}
    scalar = {k: v for k, v in arrays.items() if v.ndim == 2}
    num_seeds, num_iterations = next(iter(scalar.values())).shape
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["seed", "iteration", *scalar])
        for s in range(num_seeds):
            for i in range(num_iterations):
                writer.writerow([s, i, *(_cell(scalar[k][s, i]) for k in scalar)])
    os.replace(tmp, path)


def _cell(value: Any) -> Any:
    if value.dtype == bool:
        return int(value)
    return value.item()


def read_metrics_csv(path: Path) -> dict[str, Any]:
    """metrics.csv back as arrays [seeds, iterations]."""
    import numpy as np

    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise UsageError(f"{path} holds no metrics")
    num_seeds = max(int(r["seed"]) for r in rows) + 1
    num_iterations = max(int(r["iteration"]) for r in rows) + 1
    out = {}
    for name in rows[0]:
        if name in ("seed", "iteration"):
            continue
        values = np.full((num_seeds, num_iterations), np.nan)
        for r in rows:
            values[int(r["seed"]), int(r["iteration"])] = float(r[name])
        out[name] = values
    return out


# --------------------------------------------------------------------------------------------
# progress


class Progress:
    """What `rljax train` shows while it works: a compiling phase, then the run.

    Steps are counted over all seeds together (aggregate), as in the summary line, and the rate
    clock starts when the program starts running, so the last rate shown is the summary's. On a
    terminal: a tqdm bar; otherwise (CI logs, pipes) a plain line about every 10%.
    """

    def __init__(self, total_steps: int, num_seeds: int, start_steps: int = 0,
                 stream: Any = None, tty: bool | None = None, refresh_s: float = 0.25):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.total = total_steps
        self.num_seeds = num_seeds
        self.steps = start_steps
        self.start_steps = start_steps
        self.refresh_s = refresh_s
        self.bar = None
        self.rate = 0.0
        self.next_line = 0.1 * (1 + int(10 * start_steps / max(total_steps, 1)))
        self.episode_return = float("nan")

    def _print(self, text: str, end: str = "\n") -> None:
        self.stream.write(text + end)
        self.stream.flush()

    def compiling(self, compile_call: Callable[[], Any]) -> tuple[Any, float, bool]:
        """Run `compile_call()` showing its elapsed time; returns (result, seconds, cached)."""
        import jax

        hits = []
        listener = lambda name, **_: hits.append(name) if name.endswith("cache_hits") else None  # noqa: E731
        jax.monitoring.register_event_listener(listener)
        done = threading.Event()
        start = time.perf_counter()
        if self.tty:
            def tick():
                while not done.wait(self.refresh_s):
                    self._print(f"\rcompiling... {time.perf_counter() - start:.1f} s", end="")
            thread = threading.Thread(target=tick, daemon=True)
            thread.start()
        else:
            self._print("compiling...")
        try:
            result = compile_call()
        finally:
            done.set()
            jax.monitoring.unregister_event_listener(listener)
        seconds = time.perf_counter() - start
        cached = bool(hits)
        word = "loaded from the compilation cache" if cached else "compiled"
        self._print(("\r" if self.tty else "") + f"{word} in {seconds:.1f} s" + " " * 10)
        return result, seconds, cached

    def start(self) -> None:
        """The program is compiled and starts running."""
        if self.tty and self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, initial=self.steps, file=self.stream, dynamic_ncols=True,
                            unit="step", unit_scale=True, mininterval=self.refresh_s,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} env steps "
                                       "(all seeds) [{elapsed}<{remaining}{postfix}]")

    def update(self, steps: int, episode_return: float, run_seconds: float) -> None:
        """All seeds together have taken `steps` env steps in `run_seconds` of running
        (compilation and checkpoints excluded: the summary line's clock); their mean return."""
        self.steps = steps
        self.episode_return = episode_return
        self.rate = (steps - self.start_steps) / max(run_seconds, 1e-9)
        postfix = f"{self.rate:,.0f} steps/s, return {episode_return:.1f}"
        if self.bar is not None:
            self.bar.n = min(steps, self.total)
            self.bar.set_postfix_str(postfix, refresh=False)
            self.bar.refresh()
        elif not self.tty:
            while self.next_line <= 1.0 + 1e-9 and steps >= self.next_line * self.total - 1e-6:
                self._print(f"{100 * self.next_line:3.0f}% {steps:,}/{self.total:,} env steps "
                            f"(all {self.num_seeds} seeds), {postfix}")
                self.next_line += 0.1

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# --------------------------------------------------------------------------------------------
# commands


def command_train(args: list[str]) -> int:
    from rljax import algos

    if not args or args[0].startswith("-"):
        if args and args[0] in ("-h", "--help"):
            print("usage: rljax train {" + ",".join(algos.algorithm_names()) + "} [--<Config field> VALUE ...]")
            return 0
        raise UsageError("rljax train: name an algorithm: " + ", ".join(algos.algorithm_names()))
    algo_name, rest = args[0], args[1:]
    try:
        algo = algos.get(algo_name)
    except ValueError as error:
        raise UsageError(f"rljax train: {error}") from None
    values = _parse(options_class(algo_name, algo.Config), rest, f"rljax train {algo_name}")
    options, config = _split_options(values, algo, rest)
    for name in ("seeds", "eval_episodes", "chunks"):
        value = getattr(options, name)
        if value is not None and value < 1:
            raise UsageError(f"rljax train: --{name.replace('_', '-')} must be a positive integer")
    if options.chunks is None:
        options = dataclasses.replace(options, chunks=auto_chunks(config.num_iterations))
    folder = prepare_run_folder(options.out, algo_name, config.env_id, options.overwrite)
    return _train_into(folder, algo_name, algo, config, options)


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


STATUS_FILE = "status.json"


def write_status(folder: Path, done_iterations: int, num_iterations: int, complete: bool) -> None:
    """status.json: whether the run is complete (summary written) and how far training got."""
    write_json(folder / STATUS_FILE, {
        "complete": complete,
        "iterations_done": done_iterations,
        "iterations_total": num_iterations,
        "updated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    })


def run_is_complete(folder: Path) -> bool:
    """True once a run folder's training, metrics.csv and summary.json are all written."""
    status = folder / STATUS_FILE
    if status.is_file():
        return bool(json.loads(status.read_text()).get("complete", False))
    return (folder / "summary.json").is_file()  # a folder from before status.json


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


def _train_into(folder: Path, algo_name: str, algo: Any, config: Any, options: RunOptions,
                resume: Any = None) -> int:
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

    target_chunks = engine.PROGRESS_CHUNKS if options.progress else len(pending)
    checkpoint_s = [0.0]  # time spent writing checkpoints (summary.json)
    start = time.perf_counter()
    try:
        with _StopOnSignal() as stop:
            state, metrics, compile_s, run_s = engine.train_seeds(
                algo, config, keys, None if resume is None else resume["state"], progress=progress,
                start_iteration=done_before, on_chunk=save, target_chunks=target_chunks)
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
    write_status(folder, total, total, complete=True)
    print(
        f"{algo_name} {config.env_id}: {options.seeds} seed(s), greedy return "
        f"{summary['eval_return_mean']:.1f} (IQM {summary['eval_return_iqm']:.1f}, 95% CI "
        f"[{low:.1f}, {high:.1f}]), {summary['diverged_seeds']} diverged, "
        f"{rate:,.0f} env steps/s (all seeds, {num_devices} device{'s' if num_devices > 1 else ''}), "
        f"compile {compile_s:.1f} s -> {folder}"
    )
    return 0


def evaluate_seeds(algo: Any, config: Any, state: Any, num_episodes: int, seed: int) -> Any:
    """Greedy returns [seeds, episodes] of every seed's final state."""
    import jax

    from rljax.runtime import engine

    num_seeds = jax.tree.leaves(state)[0].shape[0]
    keys = jax.random.split(jax.random.key(seed + 10_007), num_seeds)
    return engine.evaluate_members(algo, config, keys, state, num_episodes)


def load_run(folder: str) -> tuple[Path, dict, Any]:
    """(folder, config.json contents, Checkpoint) of a run folder, or UsageError."""
    from rljax.runtime import checkpoint

    path = Path(folder)
    if not (path / "config.json").is_file():
        raise UsageError(f"{path} is not an rljax run folder (no config.json)")
    info = json.loads((path / "config.json").read_text())
    try:
        ckpt = checkpoint.load(path / "checkpoint.msgpack")
    except checkpoint.CheckpointError as error:
        raise UsageError(str(error)) from None
    return path, info, ckpt


def command_resume(args: list[str]) -> int:
    from rljax import algos

    values = _parse(_positional_class("Resume", "run", {"progress": (bool, True, "show a progress bar")}),
                    args, "rljax resume")
    path = Path(values.run)
    if (path / "config.json").is_file() and run_is_complete(path):
        raise UsageError(f"{path} is a complete run ({STATUS_FILE}); there is nothing to resume")
    path, info, ckpt = load_run(values.run)
    iterations = int(ckpt.extra.get("iterations", 0))
    options = RunOptions(seeds=info["seeds"], seed=info["seed"], out=str(path),
                         eval_episodes=info["eval_episodes"], chunks=info["chunks"],
                         progress=values.progress, tuned=info.get("tuned", False))
    resume = {"iterations": iterations, "state": ckpt.state, "metrics": ckpt.metrics}
    return _train_into(path, info["algo"], algos.get(info["algo"]), ckpt.config, options, resume)


def _positional_class(name: str, positional: str, extra: dict[str, tuple[type, Any, str]],
                      many: bool = False) -> type:
    import tyro

    kind = tuple[str, ...] if many else str
    fields = [(positional, Annotated[kind, tyro.conf.Positional], dataclasses.field())]
    for field_name, (kind_, default, doc) in extra.items():
        fields.append((field_name, Annotated[kind_, tyro.conf.arg(help=doc)], dataclasses.field(default=default)))
    return dataclasses.make_dataclass(name, fields, frozen=True)


def command_eval(args: list[str]) -> int:
    from rljax import algos
    from rljax.core import stats

    values = _parse(
        _positional_class("Eval", "run", {
            "episodes": (int, 100, "greedy evaluation episodes per seed"),
            "seed": (int, 1, "evaluation random seed"),
        }),
        args, "rljax eval",
    )
    if values.episodes < 1:
        raise UsageError("rljax eval: --episodes must be a positive integer")
    path, info, ckpt = load_run(values.run)
    algo = algos.get(ckpt.algo)
    returns = evaluate_seeds(algo, ckpt.config, ckpt.state, values.episodes, values.seed)
    per_seed = returns.mean(axis=1)
    score, low, high = stats.iqm_ci(per_seed)
    for s, value in enumerate(per_seed):
        print(f"seed {s}: mean return {value:.2f} over {values.episodes} episodes")
    print(
        f"{ckpt.algo} {ckpt.config.env_id}: mean {per_seed.mean():.2f}, IQM {score:.2f} "
        f"(95% CI [{low:.2f}, {high:.2f}]), min {per_seed.min():.2f}, max {per_seed.max():.2f}"
    )
    return 0


def command_render(args: list[str]) -> int:
    import jax

    from rljax import algos
    from rljax.tools import render

    values = _parse(
        _positional_class("Render", "run", {
            "out": (str, "episode.gif", "GIF to write (refuses to overwrite without --overwrite)"),
            "seed_index": (int, 0, "which trained seed of the run to show"),
            "seed": (int, 0, "random seed of the episode"),
            "fps": (float, 0.0, "frames per second (default: Gymnasium's, 50 for CartPole, "
                                "15 for Acrobot, 30 for Pendulum and MountainCar)"),
            "overwrite": (bool, False, "replace an existing file"),
        }),
        args, "rljax render",
    )
    path, info, ckpt = load_run(values.run)
    if ckpt.config.env_id not in render.renderable_ids():
        raise UsageError(f"rljax render: {ckpt.config.env_id} cannot be drawn; drawable: "
                         + ", ".join(render.renderable_ids()))
    num_seeds = jax.tree.leaves(ckpt.state)[0].shape[0]
    if not 0 <= values.seed_index < num_seeds:
        raise UsageError(f"rljax render: --seed-index must be in 0..{num_seeds - 1}")
    if values.fps < 0:
        raise UsageError("rljax render: --fps must be positive (0: the environment's default)")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    algo = algos.get(ckpt.algo)
    state = jax.tree.map(lambda x: x[values.seed_index], ckpt.state)
    config = ckpt.config
    # the algorithm's greedy act: int32[N] for a Discrete space, the clipped mean float[N, d] for a Box
    act = lambda s, obs, key: algo.act(config, s, obs, key)  # noqa: E731
    frames = render.rollout_frames(jax.random.key(values.seed), config.env_id, act, state)
    fps = values.fps or render.default_fps(config.env_id)
    render.save_gif(frames, out, fps=fps)
    print(f"{out}: {len(frames)} frames ({len(frames) - 1} steps) of {ckpt.algo} on {config.env_id}")
    return 0


def learning_curve(metrics: dict[str, Any]) -> tuple[Any, Any]:
    """(env_steps, returns), float[seeds, iterations'], of a run's metrics as a learning curve
    shows them: from the first iteration by which every seed has finished an episode (before
    that, `episode_return` is a placeholder 0, which on Pendulum would read as the best possible
    score), with NaN after a seed diverged. iterations' is 0 if no such iteration exists."""
    import numpy as np

    returns = np.array(metrics["episode_return"], dtype=np.float64, ndmin=2)
    steps = np.broadcast_to(np.asarray(metrics["env_steps"], dtype=np.float64), returns.shape)
    if "diverged" in metrics:
        returns[np.asarray(metrics["diverged"]).reshape(returns.shape) > 0] = np.nan
    first = 0
    if "episode_length" in metrics:
        # a finished episode lasts at least one step, and the metric keeps its last value
        started = np.all(np.asarray(metrics["episode_length"]).reshape(returns.shape) > 0, axis=0)
        first = int(np.argmax(started)) if started.any() else returns.shape[1]
    return steps[:, first:].copy(), returns[:, first:]


def command_plot(args: list[str]) -> int:
    from rljax.tools import plotting

    values = _parse(
        _positional_class("Plot", "runs", {
            "out": (str, "curves.png", "figure to write (refuses to overwrite without --overwrite)"),
            "title": (str, "", "figure title (default: the environment)"),
            "overwrite": (bool, False, "replace an existing file"),
        }, many=True),
        args, "rljax plot",
    )
    if not values.runs:
        raise UsageError("rljax plot: name at least one run folder")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    runs, envs = [], []
    for folder in values.runs:
        path = Path(folder)
        if not (path / "metrics.csv").is_file() or not (path / "config.json").is_file():
            raise UsageError(f"{path} is not a finished rljax run folder (no metrics.csv)")
        info = json.loads((path / "config.json").read_text())
        metrics = read_metrics_csv(path / "metrics.csv")
        env_steps, returns = learning_curve(metrics)
        if returns.shape[1] == 0:
            raise UsageError(f"rljax plot: {path}: no episode ended in every seed during "
                             "training; nothing to plot")
        runs.append((f"{info['algo']} ({path.name})", env_steps, returns))
        envs.append(info["config"]["env_id"])
    title = values.title or ", ".join(sorted(set(envs)))
    plotting.learning_curves(runs, out, title=title)
    print(f"{out}: {len(runs)} run(s)")
    return 0


def command_plot_objective(args: list[str]) -> int:
    from rljax.tools import plotting

    values = _parse(
        _options_only("PlotObjective", {
            "out": (str, "clip.png", "figure to write"),
            "epsilon": (float, 0.2, "clip epsilon, in (0, 1)"),
            "overwrite": (bool, False, "replace an existing file"),
        }),
        args, "rljax plot-objective",
    )
    if not 0 < values.epsilon < 1:
        raise UsageError("rljax plot-objective: --epsilon must be in (0, 1)")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    plotting.clip_objective_figure(out, epsilon=values.epsilon)
    print(f"{out}: L^CLIP against r for A > 0 and A < 0, epsilon {values.epsilon}")
    return 0


def _options_only(name: str, extra: dict[str, tuple[type, Any, str]]) -> type:
    import tyro

    fields = [
        (field_name, Annotated[kind, tyro.conf.arg(help=doc)], dataclasses.field(default=default))
        for field_name, (kind, default, doc) in extra.items()
    ]
    return dataclasses.make_dataclass(name, fields, frozen=True)


def command_reproduce(args: list[str]) -> int:
    from rljax.tools import lecture as experiment

    values = _parse(
        _options_only("Reproduce", {
            "quick": (bool, False, "3 seeds and small budgets, chosen so that every claim gets a verdict"),
            "out": (str, "reproduce", "folder for the figures, JSON and report.md"),
            "overwrite": (bool, False, "replace an existing folder"),
        }),
        args, "rljax reproduce",
    )
    out = Path(values.out)
    if out.exists() and any(out.iterdir()) and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    if out.exists() and values.overwrite:
        shutil.rmtree(out)
    result = experiment.run_experiment(quick=values.quick, out_dir=str(out))
    report = out / "report.md"
    report.write_text(result["markdown"])
    print(result["markdown"])
    print(f"written to {out}: report.md, seed_experiment.json, " + ", ".join(
        os.path.basename(p) for p in result.get("figures", [])))
    return 0


def command_sweep(args: list[str]) -> int:
    import jax
    import numpy as np

    from rljax import algos
    from rljax.tools import plotting
    from rljax.runtime import sweep as sweep_lib

    if not args or args[0].startswith("-"):
        raise UsageError("rljax sweep: name an algorithm: " + ", ".join(algos.algorithm_names()))
    algo_name, rest = args[0], args[1:]
    try:
        algo = algos.get(algo_name)
    except ValueError as error:
        raise UsageError(f"rljax sweep: {error}") from None
    grid_args, rest = _take_grid(rest)
    values = _parse(options_class(algo_name, algo.Config), rest, f"rljax sweep {algo_name}")
    options, config = _split_options(values, algo, rest)
    for name in ("seeds", "eval_episodes"):
        if getattr(options, name) < 1:
            raise UsageError(f"rljax sweep: --{name.replace('_', '-')} must be a positive integer")
    grid = {}
    for text in grid_args:
        name, _, listed = text.partition("=")
        if not listed:
            raise UsageError(f"rljax sweep: --grid expects FIELD=V1,V2,..., got {text!r}")
        names = {f.name: f for f in dataclasses.fields(algo.Config)}
        if name not in names:
            raise UsageError(f"rljax sweep: --grid field {name!r} is not a {algo_name} Config field")
        kind = _flag_type(names[name].default)
        try:
            grid[name] = [kind(v) if kind is not bool else v.lower() in ("1", "true") for v in listed.split(",")]
        except ValueError:
            raise UsageError(f"rljax sweep: --grid {name} values must be {kind.__name__}") from None
    folder = prepare_run_folder(options.out, f"sweep-{algo_name}", config.env_id, options.overwrite)
    try:
        result = sweep_lib.sweep(algo, jax.random.key(options.seed), config, num_seeds=options.seeds,
                                 grid=grid, num_eval_episodes=options.eval_episodes)
    except (ValueError, MemoryError) as error:
        shutil.rmtree(folder)
        raise UsageError(f"rljax sweep: {error}") from None
    from rljax.core.config import to_dict

    write_json(folder / "config.json", {"algo": algo_name, "config": to_dict(config), "grid": grid,
                                        "seeds": options.seeds, "seed": options.seed,
                                        "eval_episodes": options.eval_episodes,
                                        "tuned": options.tuned})
    # per-member metrics: one csv per grid point, a row per iteration per seed
    runs = []
    for i, _ in enumerate(result["summary"]):
        point = {k: result["grid"][k][i] for k in result["grid"]}
        label = ",".join(f"{k}={v}" for k, v in point.items()) or "default"
        metrics = {k: v[i] for k, v in result["metrics"].items()}
        write_metrics_csv(folder / f"metrics_{i}.csv", metrics)
        env_steps, returns = learning_curve(metrics)
        if returns.shape[1] == 0:  # no finished episode in some seed: the raw metric, marked
            env_steps = np.asarray(metrics["env_steps"], float)
            returns = np.where(np.asarray(metrics["episode_length"]) > 0,
                               np.asarray(metrics["episode_return"], float), np.nan)
        runs.append((label, env_steps, returns))
    table = sweep_lib.format_summary(result)
    write_json(folder / "summary.json", {"summary": result["summary"], "timing": result["timing"],
                                         "machine": machine_info()})
    (folder / "summary.md").write_text(table + "\n")
    plotting.learning_curves(runs, folder / "curves.png", title=f"{algo_name} {config.env_id}")
    print(table)
    print(f"written to {folder}")
    return 0


def _take_grid(args: list[str]) -> tuple[list[str], list[str]]:
    grid, rest, i = [], [], 0
    while i < len(args):
        if args[i] == "--grid":
            if i + 1 >= len(args):
                raise UsageError("rljax sweep: --grid needs FIELD=V1,V2,...")
            grid.append(args[i + 1])
            i += 2
        elif args[i].startswith("--grid="):
            grid.append(args[i][len("--grid="):])
            i += 1
        else:
            rest.append(args[i])
            i += 1
    return grid, rest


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
    for name, doc in COMMANDS.items():
        print(f"  {name:<15} {doc}")


def _runs_several_members(argv: list[str]) -> bool:
    """Whether the command runs several vmapped members: `sweep`, `reproduce` (its grids run
    side by side, one per device), or `--seeds N` with N > 1."""
    if argv and argv[0] in ("sweep", "reproduce"):
        return True
    if "--seeds" in argv[:-1]:
        value = argv[argv.index("--seeds") + 1]
    else:
        value = next((a.split("=", 1)[1] for a in argv if a.startswith("--seeds=")), "1")
    return value.isdigit() and int(value) > 1


def _apply_cpu_devices(argv: list[str]) -> list[str]:
    """`--cpu-devices N` (any command) splits the CPU into N XLA devices before jax starts.

    Without it, a command that runs several members (`sweep`, `reproduce`, `--seeds N` > 1) gets
    one CPU device per core, so its seeds (or grids) run on every core; the user's own XLA_FLAGS
    device count, or a jax that has already started (rljax called from Python), is kept.
    """
    if "--cpu-devices" not in argv:
        if _runs_several_members(argv) and "xla_force_host_platform_device_count" not in (
            os.environ.get("XLA_FLAGS", "")
        ):
            from rljax.runtime.devices import use_cpu_cores

            try:
                use_cpu_cores()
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
