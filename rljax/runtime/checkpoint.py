"""Save and load a run (parameters, optimizer state, rng, config, metrics) without pickle.

One msgpack file (flax.serialization): a header (format, algorithm, config, leaf paths and
shapes), the leaves as arrays, and a SHA-256 of the payload. Writes are atomic (temporary file,
fsync, rename), so a crash never leaves half a checkpoint; loading verifies the checksum, the
algorithm, the config and every leaf's shape and dtype, and fails with a clear message.

Float width: a checkpoint holds the floats of the process that wrote it, float32, or float64
under `jax_enable_x64` (the header records which). Loading it in a process with the other
setting is refused with a message naming `jax_enable_x64`, never converted: float64 -> float32
loses bits, and a float32 run resumed in float64 would no longer continue the run it was.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from rljax import algos
from rljax.runtime.atomic import atomic_write
from rljax.core.config import from_dict, to_dict

FORMAT = "rljax-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupted, truncated or does not match what was asked."""


@dataclass(frozen=True)
class Checkpoint:
    """What `load` returns: the run's algorithm name, config, state and metrics."""

    algo: str
    config: Any
    state: Any
    metrics: dict[str, np.ndarray]
    num_seeds: int | None
    extra: dict[str, Any]


def _is_key(leaf: Any) -> bool:
    return hasattr(leaf, "dtype") and jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def _leaf_paths(tree: Any) -> list[str]:
    return [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def save(
    path: str | os.PathLike,
    algo: str,
    config: Any,
    state: Any,
    metrics: dict[str, Any] | None = None,
    num_seeds: int | None = None,
    extra: dict[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a checkpoint of `state` (leading axis [num_seeds] if seeds were vmapped).

    Refuses to replace an existing file unless `overwrite=True`. Returns the path.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    algos.get(algo)  # validates the name
    state = jax.device_get(state)
    leaves = jax.tree.leaves(state)
    stored = [np.asarray(jax.random.key_data(x)) if _is_key(x) else np.asarray(x) for x in leaves]
    header = {
        "format": FORMAT,
        "version": VERSION,
        "algo": algo,
        "config": to_dict(config),
        "num_seeds": num_seeds,
        "leaf_paths": _leaf_paths(state),
        "leaf_shapes": [list(np.shape(x)) for x in leaves],
        "leaf_dtypes": [str(x.dtype) for x in leaves],
        "x64": bool(jax.config.jax_enable_x64),
        "extra": extra or {},
    }
    body = {
        "header": json.dumps(header, sort_keys=True),
        "leaves": {str(i): leaf for i, leaf in enumerate(stored)},
        "metrics": {k: np.asarray(v) for k, v in (metrics or {}).items()},
    }
    payload = serialization.msgpack_serialize(body)
    wrapper = {"sha256": hashlib.sha256(payload).hexdigest(), "payload": payload}
    data = serialization.msgpack_serialize(wrapper)
    atomic_write(path, lambda handle: handle.write(data))
    return path


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    raw = path.read_bytes()
    try:
        wrapper = serialization.msgpack_restore(raw)
        payload, digest = wrapper["payload"], wrapper["sha256"]
    except Exception as error:
        raise CheckpointError(f"{path} is not a readable rljax checkpoint (truncated or corrupted: {error})") from None
    if hashlib.sha256(payload).hexdigest() != digest:
        raise CheckpointError(f"{path} is corrupted: its checksum does not match its contents")
    try:
        body = serialization.msgpack_restore(payload)
        header = json.loads(body["header"])
        format_, version = header.get("format"), header.get("version")
    except Exception as error:
        raise CheckpointError(f"{path} is not a readable rljax checkpoint (its contents: {error})") from None
    if format_ != FORMAT or version != VERSION:
        raise CheckpointError(
            f"{path} is not an rljax checkpoint of version {VERSION} "
            f"(format {format_!r}, version {version!r})"
        )
    for key in ("algo", "config", "num_seeds"):
        if key not in header:
            raise CheckpointError(f"{path}: its header has no {key!r}")
    if not isinstance(body.get("leaves"), dict) or not isinstance(body.get("metrics"), dict):
        raise CheckpointError(f"{path}: it holds no arrays or no metrics")
    body["header"] = header
    return body


def _width_message(path: Path, leaf_path: str, stored: np.dtype, wanted: np.dtype) -> str:
    written, here = ("on", "off") if stored.itemsize > wanted.itemsize else ("off", "on")
    return (
        f"{path}: written with jax_enable_x64 {written} ({leaf_path} is {stored}) but this process "
        f"has it {here} (expects {wanted}); load it in a process with jax_enable_x64 {written} "
        "(checkpoints are not converted between float widths)"
    )


def template(algo_module: Any, config: Any, num_seeds: int | None) -> Any:
    """The abstract state (shapes and dtypes) that `init` gives for `config` and seeds."""
    if num_seeds is None:
        return jax.eval_shape(algo_module.init, jax.random.key(0), config)
    keys = jax.random.split(jax.random.key(0), num_seeds)
    return jax.eval_shape(jax.vmap(algo_module.init, in_axes=(0, None)), keys, config)


def load(path: str | os.PathLike, expected_config: Any = None) -> Checkpoint:
    """Read a checkpoint back; raises CheckpointError on any mismatch or damage.

    With `expected_config`, the stored config must equal it field for field. A checkpoint
    written with the other `jax_enable_x64` setting is refused (see the module docstring).
    """
    path = Path(path)
    body = _read(path)
    header = body["header"]
    try:
        module = algos.get(header["algo"])
    except ValueError as error:
        raise CheckpointError(f"{path}: {error}") from None
    try:
        config = from_dict(module.Config, header["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: its config does not fit {header['algo']}.Config: {error}") from None
    if expected_config is not None and to_dict(expected_config) != to_dict(config):
        theirs, ours = to_dict(config), to_dict(expected_config)
        differ = sorted(k for k in ours if ours.get(k) != theirs.get(k))
        raise CheckpointError(f"{path}: config differs from the expected one in {', '.join(differ)}")
    abstract = template(module, config, header["num_seeds"])
    abstract_leaves, treedef = jax.tree.flatten(abstract)
    if len(abstract_leaves) != len(body["leaves"]):
        raise CheckpointError(
            f"{path}: holds {len(body['leaves'])} arrays but {header['algo']} state has "
            f"{len(abstract_leaves)}: it was written by another version or algorithm"
        )
    leaves = []
    for i, (want, leaf_path) in enumerate(zip(abstract_leaves, _leaf_paths(abstract))):
        stored = np.asarray(body["leaves"][str(i)])
        if _is_key(want):
            expected_shape = tuple(want.shape) + tuple(jax.random.key_data(jax.random.key(0)).shape)
            if stored.shape != expected_shape:
                raise CheckpointError(f"{path}: rng {leaf_path} has shape {stored.shape}, expected {expected_shape}")
            leaves.append(jax.random.wrap_key_data(stored, impl=jax.random.key_impl(jax.random.key(0))))
            continue
        wanted = np.dtype(want.dtype)
        if {stored.dtype, wanted} == {np.dtype(np.float32), np.dtype(np.float64)}:
            raise CheckpointError(_width_message(path, leaf_path, stored.dtype, wanted))
        if stored.shape != tuple(want.shape) or stored.dtype != wanted:
            raise CheckpointError(
                f"{path}: {leaf_path} is {stored.dtype}{list(stored.shape)} but the config gives "
                f"{np.dtype(want.dtype)}{list(want.shape)}"
            )
        leaves.append(jnp.asarray(stored))
    state = jax.tree.unflatten(treedef, leaves)
    metrics = {k: np.asarray(v) for k, v in body["metrics"].items()}
    return Checkpoint(
        algo=header["algo"], config=config, state=state, metrics=metrics,
        num_seeds=header["num_seeds"], extra=header.get("extra", {}),
    )
