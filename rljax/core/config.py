"""Frozen, validated, vmappable configuration dataclasses shared by every algorithm.

A field declared with `static(...)` fixes shapes or code paths and lives in the pytree's
metadata; every other field is a numeric leaf, so `jax.vmap` can sweep it.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any, Callable, Iterable, NamedTuple

import jax
import numpy as np

_STATIC = "rljax_static"


class Bound(NamedTuple):
    """A rule a numeric field obeys on its own: `predicate(value as numpy)`, and the words that
    say it in the ValueError ("must be > 0")."""

    predicate: Callable[[np.ndarray], Any]
    allowed: str


POSITIVE = Bound(lambda v: v > 0, "must be > 0")
NON_NEGATIVE = Bound(lambda v: v >= 0, "must be >= 0")
UNIT_INTERVAL = Bound(lambda v: (v >= 0) & (v <= 1), "must be in [0, 1]")
HALF_OPEN_UNIT = Bound(lambda v: (v > 0) & (v <= 1), "must be in (0, 1]")
FINITE = Bound(np.isfinite, "must be a finite number")
POSITIVE_INT = "positive int"
BOOL = "bool"
HIDDEN_SIZES = "hidden sizes"

# What a field's `valid=` may be: a Bound (numeric, checked where the value is concrete), a tuple
# of the allowed values, POSITIVE_INT, BOOL, HIDDEN_SIZES, or a function (config, name) -> None
# that raises. Checked in field order before the class's own __post_init__, which keeps the rules
# that tie fields together (and so can rely on each field being valid on its own).
Valid = Any


def static(default: Any, doc: str = "", valid: Valid = None) -> Any:
    """A Config field that fixes shapes or code paths (pytree metadata, never vmapped)."""
    return dataclasses.field(default=default, metadata={_STATIC: True, "doc": doc, "valid": valid})


def leaf(default: Any, doc: str = "", valid: Valid = None) -> Any:
    """A numeric Config field that is a pytree leaf (vmappable, e.g. a learning rate)."""
    return dataclasses.field(default=default, metadata={_STATIC: False, "doc": doc, "valid": valid})


def python_number(minimum: float, inclusive: bool, note: str = "") -> Callable[[Any, str], None]:
    """A static number field's rule (a `valid=` function): a Python int or float (not a bool)
    above `minimum`, or equal to it with `inclusive`; `note` follows the rule in the message."""
    relation = ">=" if inclusive else ">"
    allowed = f"must be a number {relation} {minimum:g}" + (f" ({note})" if note else "")

    def rule(config: Any, name: str) -> None:
        value = getattr(config, name)
        if isinstance(value, bool) or not (
            isinstance(value, (int, float)) and (value >= minimum if inclusive else value > minimum)
        ):
            raise ValueError(f"{type(config).__name__}.{name} = {value!r} is invalid: {allowed}")

    return rule


positive_number = python_number(0, inclusive=False)


def check_declared(config: Any) -> None:
    """Raise ValueError naming the first field whose value breaks its declared `valid=` rule."""
    for f in dataclasses.fields(config):
        valid = f.metadata.get("valid")
        if valid is None:
            continue
        if isinstance(valid, Bound):
            check(config, f.name, valid.predicate, valid.allowed)
        elif isinstance(valid, tuple):
            check_choice(config, f.name, valid)
        elif valid == POSITIVE_INT:
            check_positive_int(config, f.name)
        elif valid == BOOL:
            check_bool(config, f.name)
        elif valid == HIDDEN_SIZES:
            check_hidden_sizes(config, f.name)
        else:
            valid(config, f.name)


def config_dataclass(cls: type) -> type:
    """Make `cls` a frozen dataclass registered as a pytree with static and leaf fields, whose
    construction checks each field's declared rule (`check_declared`), then runs the class's own
    `__post_init__`."""
    own_post_init = cls.__dict__.get("__post_init__")

    def __post_init__(self) -> None:
        check_declared(self)
        if own_post_init is not None:
            own_post_init(self)

    cls.__post_init__ = __post_init__
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    meta = [f.name for f in fields if f.metadata.get(_STATIC, False)]
    data = [f.name for f in fields if not f.metadata.get(_STATIC, False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.static_fields = tuple(meta)
    cls.leaf_fields = tuple(data)
    return cls


def concrete_values(value: Any) -> np.ndarray | None:
    """The value as a numpy array if it is a concrete number or array, else None.

    Leaves of a Config are sometimes tracers (inside jit/vmap) or placeholders that JAX
    puts there while it walks a pytree; those are not validated.
    """
    if isinstance(value, bool):
        return np.asarray(value)
    if isinstance(value, numbers.Number):
        return np.asarray(value)
    if isinstance(value, np.ndarray) or isinstance(value, np.generic):
        return np.asarray(value)
    if isinstance(value, jax.Array) and not isinstance(value, jax.core.Tracer):
        try:
            return np.asarray(value)
        except Exception:  # a deleted or non-addressable array
            return None
    return None


def check(config: Any, name: str, predicate: Callable[[np.ndarray], Any], allowed: str) -> None:
    """Raise ValueError naming `name` if a concrete value of the field fails `predicate`."""
    value = getattr(config, name)
    array = concrete_values(value)
    if array is None:
        return
    try:
        ok = bool(np.all(predicate(array)))
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(f"{type(config).__name__}.{name} = {value!r} is invalid: {allowed}")


def check_choice(config: Any, name: str, choices: Iterable[Any]) -> None:
    """Raise ValueError if the static field `name` is not one of `choices`."""
    value = getattr(config, name)
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(
            f"{type(config).__name__}.{name} = {value!r} is invalid: allowed values are "
            + ", ".join(repr(c) for c in choices)
        )


def check_positive_int(config: Any, *names: str) -> None:
    """Raise ValueError unless each named field is a positive Python int."""
    for name in names:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(
                f"{type(config).__name__}.{name} = {value!r} is invalid: must be a positive integer"
            )


def check_bool(config: Any, *names: str) -> None:
    """Raise ValueError unless each named field is True or False (not 0, 1 or "yes")."""
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, bool):
            raise ValueError(
                f"{type(config).__name__}.{name} = {value!r} is invalid: must be True or False"
            )


def check_hidden_sizes(config: Any, name: str) -> None:
    """Raise ValueError unless the field is a non-empty tuple of positive ints."""
    value = getattr(config, name)
    if (
        not isinstance(value, tuple)
        or not value
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        raise ValueError(
            f"{type(config).__name__}.{name} = {value!r} is invalid: "
            "must be a non-empty tuple of positive integers, e.g. (64, 64)"
        )


def to_dict(config: Any) -> dict[str, Any]:
    """The config as a JSON-friendly dict (arrays become lists, tuples lists)."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, (jax.Array, np.ndarray, np.generic)):
            value = np.asarray(value).tolist()
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out


def from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build `cls` from `to_dict` output; unknown keys raise ValueError naming them.

    A field missing from `values` takes `cls.FIELDS_ADDED_LATER[name]` if the class lists it
    there (the value that reproduces configs saved before the field existed, where that differs
    from today's default), else the default.
    """
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
    added_later = getattr(cls, "FIELDS_ADDED_LATER", {})
    kwargs = {name: value for name, value in added_later.items() if name not in values}
    for key, value in values.items():
        default = names[key].default
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def stack(configs: list[Any]) -> Any:
    """Stack configs that share every static field into one config with [G] leaves."""
    if not configs:
        raise ValueError("stack needs at least one config")
    first = configs[0]
    for other in configs[1:]:
        for name in first.static_fields:
            if getattr(other, name) != getattr(first, name):
                raise ValueError(
                    f"cannot stack configs that differ in static field {name!r} "
                    f"({getattr(first, name)!r} vs {getattr(other, name)!r}): "
                    "static fields fix the program; run one program per value"
                )
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *configs)


class IterationCounts:
    """The run length of a Config whose run is whole iterations of `steps_per_iteration` env
    steps (every algorithm's; each defines `steps_per_iteration`): a base class beside the
    fields."""

    @property
    def num_iterations(self) -> int:
        """Iterations in a full run: total_timesteps // steps_per_iteration."""
        return self.total_timesteps // self.steps_per_iteration


class RolloutCounts(IterationCounts):
    """The counts of a Config whose iteration is `num_steps` vectorised steps of its `num_envs`
    environments (PPO, PQN, Q-learning): a base class beside the fields, with
    `check_rollout_counts` in the Config's `__post_init__`."""

    @property
    def steps_per_iteration(self) -> int:
        """Environment steps per iteration, all envs: num_envs * num_steps."""
        return self.num_envs * self.num_steps


def check_rollout_counts(config: Any, num_minibatches: int | None = None) -> None:
    """ValueError naming the field unless `num_minibatches` (when given) divides an iteration's
    num_envs * num_steps transitions and `total_timesteps` holds at least one iteration."""
    if num_minibatches is not None and config.steps_per_iteration % num_minibatches:
        raise ValueError(
            f"Config.num_minibatches = {num_minibatches!r} is invalid: must divide "
            f"num_envs * num_steps = {config.steps_per_iteration}"
        )
    if config.total_timesteps < config.steps_per_iteration:
        raise ValueError(
            f"Config.total_timesteps = {config.total_timesteps!r} is invalid: must be at least "
            f"num_envs * num_steps = {config.steps_per_iteration} (one iteration)"
        )


class Preset(NamedTuple):
    """A tuned Config for one environment: its fields (beyond env_id) and where they came from."""

    fields: dict[str, Any]
    source: str


def tuned_config(config_cls: type, presets: dict[str, Preset], env_id: str, overrides: dict) -> Any:
    """`config_cls(env_id=env_id, **presets[env_id].fields, **overrides)`, validated.

    `config_cls` is an algorithm's Config (its `ALGORITHM` names it in the messages).

    ValueError if `env_id` has no preset (listing the ids that have one); TypeError naming an
    override that is not a field of `config_cls` (listing the fields).
    """
    algorithm = config_cls.ALGORITHM
    if env_id not in presets:
        raise ValueError(
            f"env_id = {env_id!r} has no tuned {algorithm} preset; presets exist for: "
            + ", ".join(repr(i) for i in presets)
        )
    names = [f.name for f in dataclasses.fields(config_cls)]
    unknown = sorted(set(overrides) - set(names))
    if unknown or "env_id" in overrides:
        bad = unknown or ["env_id"]
        raise TypeError(
            f"tuned({env_id!r}) got override(s) {', '.join(bad)} that "
            + ("set the env twice (it is the first argument)" if not unknown else
               f"are not {algorithm} Config fields; fields: {', '.join(n for n in names if n != 'env_id')}")
        )
    return config_cls(env_id=env_id, **{**presets[env_id].fields, **overrides})
