"""Command-line options: `RunOptions`, the flag dataclasses built from the algorithms' Configs
(every Config field a flag, through tyro), and parsing with one-line errors (`UsageError`).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Optional


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


def log_backends(text: str | None, prog: str) -> tuple[str, ...]:
    """The tracking backends `--log` names (`rljax.tools.tracking.parse_log`), checked before
    anything compiles: a UsageError naming the allowed values or the extra to install."""
    from rljax.tools import tracking

    try:
        return tracking.parse_log(text)
    except ValueError as error:
        raise UsageError(f"{prog}: {error}") from None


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
    log: Optional[str] = None
    """experiment tracking while the run trains: tensorboard, wandb, or tensorboard,wandb
    (events in the run folder's tensorboard/, a W&B run; pip install 'rljax[tensorboard]' or
    'rljax[wandb]')"""


def flag_type(default: Any) -> Any:
    """The type tyro parses a flag with, from the field's default (tuples of ints or floats)."""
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
        annotation = Annotated[flag_type(f.default), tyro.conf.arg(help=doc, aliases=aliases)]
        fields.append((f.name, annotation, dataclasses.field(default=f.default)))
    cls = dataclasses.make_dataclass(f"Train{algo_name.title()}", fields, frozen=True)
    cls.__doc__ = f"Train {algo_name} on an environment (all Config fields are flags)."
    return cls


def take_algorithm(args: list[str], command: str) -> tuple[str, Any, list[str]]:
    """(name, module, the other arguments) of `rljax COMMAND ALGO ...`; UsageError naming the
    registered algorithms when ALGO is missing or unknown."""
    from rljax import algos

    if not args or args[0].startswith("-"):
        raise UsageError(f"rljax {command}: name an algorithm: " + ", ".join(algos.algorithm_names()))
    try:
        return args[0], algos.get(args[0]), args[1:]
    except ValueError as error:
        raise UsageError(f"rljax {command}: {error}") from None


def split_options(values: Any, algo: Any, args: list[str]) -> tuple[RunOptions, Any]:
    """(RunOptions, Config) from parsed flags; with --tuned the Config starts from the preset,
    and only the Config flags present in `args` override its fields."""
    run_names = {f.name for f in dataclasses.fields(RunOptions)}
    as_dict = dataclasses.asdict(values)
    options = RunOptions(**{k: as_dict[k] for k in run_names})
    config_values = {k: v for k, v in as_dict.items() if k not in run_names}
    try:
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


def parse(cls: type, args: list[str], prog: str) -> Any:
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


def positional_class(name: str, positional: str, extra: dict[str, tuple[type, Any, str]],
                     many: bool = False) -> type:
    """A frozen dataclass for tyro: `positional` (one run folder, or several with `many`) and
    `extra` flags, name -> (type, default, help)."""
    import tyro

    kind = tuple[str, ...] if many else str
    fields = [(positional, Annotated[kind, tyro.conf.Positional], dataclasses.field())]
    for field_name, (kind_, default, doc) in extra.items():
        fields.append((field_name, Annotated[kind_, tyro.conf.arg(help=doc)], dataclasses.field(default=default)))
    return dataclasses.make_dataclass(name, fields, frozen=True)


def options_only(name: str, extra: dict[str, tuple[type, Any, str]]) -> type:
    """A frozen dataclass for tyro with only the `extra` flags, name -> (type, default, help)."""
    import tyro

    fields = [
        (field_name, Annotated[kind, tyro.conf.arg(help=doc)], dataclasses.field(default=default))
        for field_name, (kind, default, doc) in extra.items()
    ]
    return dataclasses.make_dataclass(name, fields, frozen=True)
