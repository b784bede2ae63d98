"""The engine: the one place that turns an algorithm into a compiled program over members (seeds,
or seeds x configs), lays the members out over devices and runs the program.

`rljax train/resume/eval` (`train_seeds`, `evaluate_members`), `rljax.runtime.sweep`
(`run_members`) and the lecture's experiment (`compile_grid`) build their programs here and
nowhere else: the vmap over members, PRNG keys to and from raw data, the compile through
`rljax.runtime.cache` (with `cache.compiler_options()`), the device layout (`member_layout`), the
chunked drive with its progress hook and `on_chunk` callback, and this process's program table.

Where the three callers differ, the difference is a parameter here, and this is why:
- Layout (`member_layout`). A run of `rljax train` carries its seeds' state from chunk to chunk,
  checkpoints it and resumes it, so its members are never padded: they are split over the most
  devices whose count divides them (`pad=False`). A sweep runs once and trims its outputs, so it
  uses every device it is given and pads its members to a multiple of them by repeating the last
  one (`pad=True`); a padded layout is always a mesh, so the program is compiled with the same
  in/out shardings from one device to many hosts. The lecture runs each grid whole on one device
  it names (`devices=[device]`), so that its grids run side by side, one per device. A one-device
  layout without padding leaves the arrays where jax put them unless a device is named.
- Mesh axis. train's is `SEED_AXIS` ("seeds"), the sweep's `MEMBER_AXIS` ("members"): the name
  is part of the compiled program, so one name for both would make every persistently cached
  program of the other miss once.
- Batching (`vmap_members`). train's seeds share one config ("shared"); the sweep's members are
  seeds x grid points flattened, each with its own config ("paired"); the lecture's grid crosses
  stacked configs with seeds, every config seeing the same seeds ("crossed"). Each traces to its
  own program (a config broadcast, batched, or batched outside the seeds), and results are the
  same bits only within one program, so each caller keeps the batching its results came from.
- Compile. Through `cache.compile_stored` (the lowered program kept too, so a later process skips
  tracing) where the program is rljax's own code taking plain arrays: train's chunks and the
  lecture's grids of rljax algorithms. Directly for the sweep, whose program carries in/out
  shardings for every host, which jax.export's stored program does not, and for a grid of
  another module's `train`, since a stored program's key covers only rljax's source.
- Donation. A chunk donates its state (the run carries the new one); a sweep's and a grid's
  arguments (keys, configs) are not donated.
- The program table. train's chunks and the sweep's programs are kept for the process (a second
  run of the same shapes neither traces nor compiles, and reports 0 s of compile); the lecture's
  grids are compiled (or loaded from the persistent cache) on every call, because each runs once
  and the experiment's report states each grid's compile time as this machine's.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Protocol, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rljax.core.config import stack, to_dict
from rljax.core.training import chunk_sizes
from rljax.runtime import cache

MEMBER_AXIS = "members"
SEED_AXIS = "seeds"

PROGRESS_CHUNKS = 50
"""Host calls per run of `train_seeds` by default (with a progress bar: one update each)."""


class Progress(Protocol):
    """What `train_seeds` reports to while it works (the CLI's progress bar is one)."""

    def compiling(self, compile_call: Callable[[], Any]) -> tuple[Any, float, bool]:
        """Run `compile_call()`; returns (its result, seconds, whether it came from a cache)."""

    def start(self) -> None:
        """The program is compiled and starts running."""

    def update(self, steps: int, episode_return: float, run_seconds: float) -> None:
        """All members together took `steps` env steps in `run_seconds`; their mean return."""


# --------------------------------------------------------------------------------------------
# layout over devices


@dataclasses.dataclass(frozen=True)
class Layout:
    """How a program's member axis (axis 0 of its member inputs and outputs) lies on devices."""

    devices: tuple
    """the devices the members are split over, one equal block each"""
    num_members: int
    """the members asked for"""
    padded: int
    """the members the program runs: `num_members` rounded up to a multiple of the devices"""
    sharding: Any
    """where the arrays go (`jax.sharding.Sharding`), or None: left where jax put them"""


def member_layout(num_members: int, devices: Sequence[Any] | None = None, *, pad: bool = False,
                  axis: str = MEMBER_AXIS) -> Layout:
    """The one layout rule for `num_members` members over `devices` (default: every device).

    pad=False: the most of the devices whose count divides `num_members`, no padding; on one
    device the arrays stay where jax puts them unless `devices` names it. pad=True: every device,
    the members padded to a multiple of their count, always as a mesh along `axis`.
    """
    given = devices is not None
    devices = list(jax.devices() if devices is None else devices)
    if not pad:
        count = max(d for d in range(1, len(devices) + 1) if num_members % d == 0)
        devices = devices[:count]
    padded = -(-num_members // len(devices)) * len(devices)
    if pad or len(devices) > 1:
        sharding = NamedSharding(Mesh(np.asarray(devices), (axis,)), PartitionSpec(axis))
    else:
        sharding = jax.sharding.SingleDeviceSharding(devices[0]) if given else None
    return Layout(tuple(devices), num_members, padded, sharding)


def seed_devices(num_seeds: int) -> list:
    """The devices `train_seeds` shards `num_seeds` seeds over: the most of jax's devices whose
    count divides `num_seeds` (so every device holds the same number of seeds)."""
    return list(member_layout(num_seeds, axis=SEED_AXIS).devices)


def pad_members(tree: Any, layout: Layout) -> Any:
    """Every leaf's leading axis [num_members] padded to [layout.padded] by repeating its last
    member (unchanged when nothing is missing)."""
    missing = layout.padded - layout.num_members
    if missing == 0:
        return tree
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], missing, axis=0)]), tree)


def place(tree: Any, layout: Layout) -> Any:
    """Host arrays (the same on every process) as arrays laid out by `layout.sharding`
    (global arrays across hosts under `jax.distributed`); unchanged when it is None."""
    if layout.sharding is None:
        return tree
    if jax.process_count() == 1:
        return jax.device_put(tree, layout.sharding)
    return jax.tree.map(
        lambda x: jax.make_array_from_callback(x.shape, layout.sharding,
                                               lambda index: np.asarray(x)[index]),
        tree,
    )


def gather(tree: Any, layout: Layout) -> Any:
    """A program's outputs (leaves [layout.padded, ...], possibly across hosts) as numpy on
    every process, trimmed to [layout.num_members, ...]; typed PRNG keys stay keys."""
    if jax.process_count() == 1:
        tree = jax.device_get(tree)
    else:
        from jax.experimental import multihost_utils

        leaves, treedef = jax.tree.flatten(tree)
        impls = key_impls(leaves)
        gathered = multihost_utils.process_allgather(to_raw(leaves), tiled=True)
        tree = jax.tree.unflatten(treedef, to_keys(gathered, impls))
    return jax.tree.map(lambda x: x[:layout.num_members], tree)


# --------------------------------------------------------------------------------------------
# members: vmap, and PRNG keys as raw data


def vmap_members(fn: Callable, configs: str = "shared") -> Callable:
    """`fn(member, config)` over members: "shared" (members [M], one config), "paired"
    (members [M], configs [M]) or "crossed" (members [S], configs [P]: outputs [P, S, ...],
    every config with the same members)."""
    if configs == "shared":
        return jax.vmap(fn, in_axes=(0, None))
    if configs == "paired":
        return jax.vmap(fn)
    if configs == "crossed":
        return jax.vmap(jax.vmap(fn, in_axes=(0, None)), in_axes=(None, 0))
    raise ValueError(f"configs must be 'shared', 'paired' or 'crossed', got {configs!r}")


def _is_key(leaf: Any) -> bool:
    return jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def key_impls(leaves: Sequence[Any]) -> list:
    """Each leaf's PRNG implementation if it is a typed key, else None."""
    return [jax.random.key_impl(leaf) if _is_key(leaf) else None for leaf in leaves]


def to_raw(leaves: Sequence[Any]) -> list:
    """`leaves` with typed keys [..] as their raw data [.., key size] (jax.export stores no
    typed keys, and a host gather takes plain arrays)."""
    return [jax.random.key_data(leaf) if _is_key(leaf) else leaf for leaf in leaves]


def to_keys(leaves: Sequence[Any], impls: Sequence[Any]) -> list:
    """The inverse of `to_raw`: raw data back as typed keys where `impls` names an impl."""
    return [leaf if impl is None else jax.random.wrap_key_data(leaf, impl=impl)
            for leaf, impl in zip(leaves, impls)]


# --------------------------------------------------------------------------------------------
# compiling, and the program table


# Compiled programs of this process, keyed on everything that changes one: its kind and what
# it closes over, the arguments' structure, shapes, dtypes and layouts, and the compile options.
_PROGRAMS: dict[tuple, Any] = {}


def _signature(args: Any) -> tuple:
    leaves, treedef = jax.tree.flatten(args)
    return treedef, tuple((tuple(np.shape(x)), str(x.dtype), str(getattr(x, "sharding", None)))
                          for x in leaves)


def _compile(identity: tuple, fn: Callable, args: tuple, *, spec: Any = None,
             donate_argnums: tuple[int, ...] = (), shardings: tuple | None = None,
             progress: Progress | None = None, remember: bool = True) -> tuple[Any, float]:
    """(`fn` compiled for `args`, compile seconds; 0.0 when the table held it).

    `identity` names what `fn` closes over that changes its trace; `spec` (the stored program's
    name) sends it through `cache.compile_stored`, otherwise it is jitted (with `shardings` =
    (in_shardings, out_shardings) if given) and compiled with `cache.compiler_options()`.
    """
    options = cache.compiler_options()
    key = None
    if remember:
        key = (identity, _signature(args), donate_argnums,
               None if shardings is None else tuple(str(s) for s in jax.tree.leaves(shardings)),
               tuple(sorted(options.items())))
        if key in _PROGRAMS:
            return _PROGRAMS[key], 0.0

    def compile_call():
        if spec is not None:
            return cache.compile_stored(fn, args, spec, donate_argnums=donate_argnums)
        jit_options = {} if shardings is None else {"in_shardings": shardings[0],
                                                    "out_shardings": shardings[1]}
        return jax.jit(fn, donate_argnums=donate_argnums, **jit_options).lower(*args).compile(options)

    if progress is None:
        start = time.perf_counter()
        program = compile_call()
        seconds = time.perf_counter() - start
    else:
        program, seconds, _ = progress.compiling(compile_call)
    if key is not None:
        _PROGRAMS[key] = program
    return program, seconds


# --------------------------------------------------------------------------------------------
# train: seeds sharing one config, driven in chunks


def init_members(algo: Any, keys: jax.Array, config: Any) -> Any:
    """`algo.init` of every seed key [S] with one config: the state, leaves [S, ...]."""
    return jax.jit(vmap_members(algo.init, "shared"))(keys, config)


def chunk_program(algo: Any, config: Any, state: Any, size: int,
                  progress: Progress | None = None) -> tuple[Callable, float]:
    """(`(state [S, ...], config) -> (state, metrics [S, size])`, compile seconds): `algo.run`
    of `size` iterations vmapped over seeds, compiled for these shapes and this layout, the
    state donated; kept for the process (0 s when it was already there).

    It goes through `cache.compile_stored`, so with the persistent cache on a later process
    loads the lowered program instead of tracing `run` again (most of a warm start). The stored
    program takes flat arrays, the PRNG keys as their raw data: jax.export stores neither
    optax's nor flax's state classes, nor typed keys. No host callback is in it, so the
    persistent cache keeps it.
    """
    state_leaves, state_tree = jax.tree.flatten(state)
    config_tree = jax.tree.structure(config)
    impls = key_impls(state_leaves)
    num_state = len(state_leaves)
    layout = str(getattr(state_leaves[0], "sharding", None))

    def flat_chunk(*leaves):
        chunk_state = jax.tree.unflatten(state_tree, to_keys(leaves[:num_state], impls))
        chunk_config = jax.tree.unflatten(config_tree, leaves[num_state:])
        chunk_state, metrics = vmap_members(lambda s, c: algo.run(s, c, size), "shared")(
            chunk_state, chunk_config)
        return to_raw(jax.tree.leaves(chunk_state)), metrics

    def flat_args(state, config):
        # jnp.asarray keeps a Python number weakly typed, as jit traces the config itself
        return (*to_raw(jax.tree.leaves(state)), *(jnp.asarray(x) for x in jax.tree.leaves(config)))

    # "rljax.cli.chunk": the program's name in stored programs' keys since before the engine
    spec = {"program": "rljax.cli.chunk", "algo": algo.__name__, "iterations": size,
            "config": to_dict(config), "state": str(state_tree), "layout": layout,
            "key_impls": [None if impl is None else str(impl) for impl in impls]}
    compiled, seconds = _compile(("chunk", algo.__name__, size, config_tree), flat_chunk,
                                 flat_args(state, config), spec=spec,
                                 donate_argnums=tuple(range(num_state)), progress=progress)

    def chunk(state, config):
        state_leaves, metrics = compiled(*flat_args(state, config))
        return jax.tree.unflatten(state_tree, to_keys(state_leaves, impls)), metrics

    return chunk, seconds


def train_seeds(algo: Any, config: Any, keys: jax.Array, state: Any = None,
                num_iterations: int | None = None, progress: Progress | None = None,
                start_iteration: int = 0, on_chunk: Callable[[Any, list, int], None] | None = None,
                target_chunks: int = PROGRESS_CHUNKS) -> tuple[Any, dict, float, float]:
    """vmapped `init` (unless `state` is given) and `run` over seed keys [S], driven from the host.

    The seeds are laid out by `member_layout(S, axis=SEED_AXIS)`; they are independent, so the
    sharded program is the vmapped one cut into slices and each seed's results are bitwise a
    one-device run's. The iterations (`config.num_iterations - start_iteration` unless
    `num_iterations`) run in chunks (`rljax.core.training.chunk_sizes`): after each, `progress`
    is updated and `on_chunk(state, metrics so far, iterations done)` may save a checkpoint.
    Chunked runs are bitwise the same as one call of `run`.
    Returns (state [S, ...], metrics [S, iterations], compile seconds, run seconds).
    """
    n = config.num_iterations - start_iteration if num_iterations is None else num_iterations
    if state is None:
        state = init_members(algo, keys, config)
    else:
        state = jax.tree.map(jnp.array, state)  # own buffers: chunks donate them
    num_seeds = keys.shape[0]
    state = place(state, member_layout(num_seeds, axis=SEED_AXIS))
    compile_s = run_s = 0.0
    metrics_parts: list[dict] = []
    done = start_iteration
    for size in chunk_sizes(n, target_chunks):
        compiled, seconds = chunk_program(algo, config, state, size, progress)
        compile_s += seconds
        if progress is not None:
            progress.start()
        start = time.perf_counter()
        state, metrics = compiled(state, config)
        metrics = jax.device_get(metrics)
        run_s += time.perf_counter() - start
        metrics_parts.append(metrics)
        done += size
        if progress is not None:
            progress.update(done * config.steps_per_iteration * num_seeds,
                            float(np.nanmean(np.asarray(metrics["episode_return"])[:, -1])), run_s)
        if on_chunk is not None:
            on_chunk(state, metrics_parts, done)
    merged = {k: np.concatenate([m[k] for m in metrics_parts], axis=1) for k in metrics_parts[0]}
    return state, merged, compile_s, run_s


def evaluate_members(algo: Any, config: Any, keys: jax.Array, state: Any,
                     num_episodes: int) -> np.ndarray:
    """Greedy returns float[S, num_episodes] of every member's state (leaves [S, ...]), one key
    [S] each, under one config."""
    evaluate = jax.jit(vmap_members(
        lambda k, s: algo.evaluate(k, config, s, num_episodes=num_episodes), "paired"))
    return np.asarray(evaluate(keys, state))


# --------------------------------------------------------------------------------------------
# sweep: members with a config each, trained and evaluated in one program


def train_and_evaluate(algo: Any, key: jax.Array, config: Any, num_eval_episodes: int) -> tuple:
    """One member of a sweep: (final state, metrics [iterations], greedy returns
    [num_eval_episodes]) of `algo.train` from `key`, evaluated on a key split from it."""
    train_key, eval_key = jax.random.split(key)
    state, metrics = algo.train(train_key, config)
    returns = algo.evaluate(eval_key, config, state, num_episodes=num_eval_episodes)
    return state, metrics, returns


def compile_members(algo: Any, keys: jax.Array, configs: Any, num_eval_episodes: int,
                    devices: Sequence[Any] | None = None) -> tuple[Any, tuple, Layout, float]:
    """The sweep's program for M members (keys [M], stacked configs [M]) over `devices`:
    (compiled `(key data, configs) -> (states, metrics, returns)` of [padded, ...], its
    arguments padded and placed, the layout (`pad=True`), compile seconds; 0.0 when this process
    had compiled it already)."""
    layout = member_layout(keys.shape[0], devices, pad=True)
    impl = jax.random.key_impl(keys)
    key_data = pad_members(jnp.asarray(jax.random.key_data(keys)), layout)
    configs = pad_members(jax.tree.map(jnp.asarray, configs), layout)

    def member(key_data, config):
        key = jax.random.wrap_key_data(key_data, impl=impl)
        return train_and_evaluate(algo, key, config, num_eval_episodes)

    args = (key_data, configs)
    sharding = layout.sharding
    compiled, seconds = _compile(("members", algo.__name__, num_eval_episodes, str(impl)),
                                 vmap_members(member, "paired"), args,
                                 shardings=((sharding, sharding), sharding))
    return compiled, place(args, layout), layout, seconds


def run_members(algo: Any, keys: jax.Array, configs: Any, num_eval_episodes: int,
                devices: Sequence[Any] | None = None) -> tuple[Any, dict, np.ndarray, dict]:
    """Train and evaluate M members (keys [M], stacked configs [M]) sharded over `devices`.

    Returns (final states [M, ...], metrics [M, iterations], eval returns [M, episodes], timing:
    compile_s, run_s, num_devices, padded_members, temp_bytes, output_bytes).
    """
    compiled, args, layout, compile_s = compile_members(algo, keys, configs, num_eval_episodes,
                                                        devices)
    start = time.perf_counter()
    outputs = jax.block_until_ready(compiled(*args))
    run_s = time.perf_counter() - start
    states, metrics, returns = gather(outputs, layout)
    memory = compiled.memory_analysis()
    timing = {
        "compile_s": compile_s,
        "run_s": run_s,
        "num_devices": len(layout.devices),
        "padded_members": layout.padded,
        "temp_bytes": getattr(memory, "temp_size_in_bytes", None) if memory else None,
        "output_bytes": getattr(memory, "output_size_in_bytes", None) if memory else None,
    }
    return states, metrics, returns, timing


# --------------------------------------------------------------------------------------------
# the lecture's grid: configs x seeds, every config with the same seeds


def compile_grid(module: Any, configs: list, key: jax.Array, num_seeds: int,
                 device: Any = None) -> tuple[Callable, tuple, float]:
    """(compiled grid program, its arguments, compile seconds): configs x seeds as ONE program,
    every config seeing the same seed keys. The program takes the seed keys' raw data
    [num_seeds, 2] and the stacked configs' leaves and returns the metrics
    [len(configs), num_seeds, iterations, ...]. Compiled for `device` (default: jax's first),
    on every call; an rljax algorithm's grid goes through `cache.compile_stored`, so with the
    persistent cache on a later process does not trace it again (another module's is traced
    every time, since the stored program's key covers only rljax's own source)."""
    impl = jax.random.key_impl(key)
    seed_data = jax.random.key_data(jax.random.split(key, num_seeds))
    config_leaves, config_tree = jax.tree.flatten(stack(configs))

    def grid(seed_data, *config_leaves):
        seeds = jax.random.wrap_key_data(seed_data, impl=impl)
        _, metrics = vmap_members(module.train, "crossed")(
            seeds, jax.tree.unflatten(config_tree, config_leaves))
        return metrics

    layout = member_layout(num_seeds, [jax.devices()[0] if device is None else device])
    args = place((seed_data, *config_leaves), layout)
    stored = module.__name__.startswith("rljax.")  # the stored key covers rljax's source only
    # "rljax.tools.lecture.grid": the program's name in stored programs' keys since before the engine
    spec = {"program": "rljax.tools.lecture.grid", "module": module.__name__,
            "configs": [to_dict(c) for c in configs], "key_impl": str(impl)}
    compiled, seconds = _compile(("grid", module.__name__, config_tree, str(impl)), grid, args,
                                 spec=spec if stored else None, remember=False)
    return compiled, args, seconds
