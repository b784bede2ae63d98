"""JAX's persistent compilation cache for rljax: every program compiled once per machine.

The `rljax` command line turns it on by default in `default_cache_dir()`; the library leaves it
off unless `enable_compilation_cache()` is called. XLA:CPU caches whole executables, so a second
process that builds the same program (same code, config structure, shapes, devices, flags and
jax version) loads it instead of compiling it. Results are bitwise the same either way.

Two details of jax 0.9 decide what is cached:
- jax's thresholds skip programs that compile in under a second or are small; rljax sets both
  to zero so every program is cached (an entry is a few hundred kB to a few MB).
- a program that contains a host callback (`jax.debug.callback`, e.g. the `progress` hook of
  `algo.run`) is never written to the cache. The command line therefore drives its progress bar
  from the host between chunks of iterations instead (`rljax.runtime.engine.train_seeds`).

The XLA cache only skips XLA's compile: jax still traces and lowers the program to find its
entry, which for a vmapped grid of training runs is most of a warm start (about 1-6 s a grid).
`compile_stored` keeps the lowered program too (`jax.export`'s StableHLO, about 0.1 MB), keyed
on rljax's own source and the versions of everything it traces through, so a later process
skips tracing as well.

rljax compiles its own programs (all of them in `rljax.runtime.engine`: train's chunks, sweeps,
the lecture's grids) with `compiler_options()`: LLVM at -O2 rather than XLA's default -O3, which
on a CPU fully unrolls the loops of jax's random-number kernels and so spends much of a compile
on them.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any, Callable

from rljax.runtime.atomic import atomic_write

ENV_VAR = "RLJAX_CACHE_DIR"

OPTIMIZATION_LEVEL = 2
"""XLA's LLVM optimisation level for rljax's own programs (XLA's default is 3)."""
_LEVEL_FLAG = "--xla_backend_optimization_level"

_CACHE_WARNING = r"Error (reading|writing) persistent compilation cache"
_warned = False


def default_cache_dir() -> str | None:
    """Where the command line caches programs: `$RLJAX_CACHE_DIR`, else `$XDG_CACHE_HOME/rljax`,
    else `~/.cache/rljax`. `RLJAX_CACHE_DIR=` (set, empty) means no cache: returns None."""
    if ENV_VAR in os.environ:
        return os.environ[ENV_VAR] or None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "rljax")


def compiler_options() -> dict[str, Any]:
    """The XLA compile options rljax compiles its own programs with; pass them on to compile
    yours the same way: `jax.jit(ppo.train, compiler_options=rljax.runtime.cache.compiler_options())`.

    `{"xla_backend_optimization_level": 2}`: LLVM -O2 instead of -O3. On XLA:CPU -O3 fully
    unrolls the small loops of jax's threefry kernels, which takes much of a training program's
    compile (`python -m benchmarks.probes.opt_level --ir-sizes`); at -O2 compiles are shorter
    (`python -m benchmarks.compile_time`). PPO and REINFORCE run as fast, within the host's
    round-to-round spread, and 1-seed DQN faster; whether 8 vmapped DQN seeds run slower is
    not settled on the development host (`python -m benchmarks.probes.opt_level`, and the same with
    `--algos dqn --seeds 8 --repeats 5`, gave 1.14x and 0.94x). The HLO is the same; PPO's,
    REINFORCE's and 1-seed DQN's results were the same bits at both levels there, 8 vmapped DQN
    seeds' were not (LLVM's code differs, not the program). Empty when `XLA_FLAGS` sets the
    level itself: the user's choice is kept.
    """
    if _LEVEL_FLAG in os.environ.get("XLA_FLAGS", ""):
        return {}
    return {"xla_backend_optimization_level": OPTIMIZATION_LEVEL}


def _warn_once(message: str) -> None:
    global _warned
    if not _warned:
        _warned = True
        print(f"rljax: warning: {message}", file=sys.stderr)


def _writable(path: Path) -> str | None:
    """None if `path` can hold cache entries, else the reason it cannot."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".rljax-probe-"):
            pass
    except OSError as error:
        return f"{type(error).__name__}: {error}"
    return None


def enable_compilation_cache(path: str | os.PathLike | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache in `path` (default `default_cache_dir()`).

    Returns the folder in use, or None when the cache stays off (path None and
    `RLJAX_CACHE_DIR=` set, or the folder unwritable: one warning line on stderr, then programs
    compile as usual). The folder grows with every new program (an rljax program is 0.1-5 MB;
    jax's size limit would need the `filelock` package) and can be deleted at any time. An
    entry that cannot be read (corrupted, truncated) or written (disk
    full) never fails a run either: jax recompiles, and rljax prints one warning line for all
    such errors in the process. Call it before the first compilation.
    """
    import jax

    folder = default_cache_dir() if path is None else os.fspath(path)
    if not folder:
        return None
    reason = _writable(Path(folder))
    if reason is not None:
        _warn_once(f"compilation cache {folder} is not usable ({reason}); compiling without it")
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_raise_persistent_cache_errors", False)
    _route_cache_warnings()
    return folder


def disable_compilation_cache() -> None:
    """Turn the persistent cache off again (later compilations are neither read nor written)."""
    import jax
    from jax._src import compilation_cache

    jax.config.update("jax_compilation_cache_dir", None)
    compilation_cache.reset_cache()


def _route_cache_warnings() -> None:
    """jax warns once per failing entry; collapse them into one rljax line per process."""
    previous = warnings.showwarning
    if getattr(previous, "_rljax_cache_router", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):
        import re

        text = str(message)
        if re.search(_CACHE_WARNING, text):
            _warn_once(f"compilation cache error ({text.split(': ', 1)[-1][:200]}); "
                       "compiling anew where an entry cannot be used")
            return
        previous(message, category, filename, lineno, file, line)

    show._rljax_cache_router = True  # type: ignore[attr-defined]
    warnings.showwarning = show
    # "default" would show each distinct message once; rljax's router decides instead.
    warnings.filterwarnings("always", message=_CACHE_WARNING)


LOWERED_FOLDER = "rljax-lowered"
# What a traced program can depend on besides its own arguments.
_TRACED_DISTRIBUTIONS = ("jax", "jaxlib", "flax", "optax", "chex", "gymnax", "numpy")
_TRACING_FLAGS = ("jax_enable_x64", "jax_default_prng_impl", "jax_threefry_partitionable",
                  "jax_default_matmul_precision", "jax_numpy_rank_promotion")


@functools.cache
def _source_fingerprint() -> str:
    """sha256 of rljax's own source files and of the versions of the libraries it traces
    (read once per process)."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the rljax package, every subpackage
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes())
    for name in _TRACED_DISTRIBUTIONS:
        try:
            version = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            version = "absent"
        digest.update(f"{name}={version}\0".encode())
    return digest.hexdigest()


def _avals(args) -> list:
    """[shape, dtype] of each argument, dtypes as jax sees them (numpy float64 -> float32)."""
    import jax

    return [[list(a.shape), str(jax.dtypes.canonicalize_dtype(a.dtype))] for a in args]


def stored_program_path(spec: Any, args: tuple) -> Path | None:
    """Where `compile_stored` keeps the lowered program for `spec` and `args`; None when the
    persistent compilation cache is off."""
    import jax

    folder = jax.config.jax_compilation_cache_dir
    if not folder:
        return None
    key = json.dumps({
        "spec": spec,
        "code": _source_fingerprint(),
        "flags": {name: str(getattr(jax.config, name, None)) for name in _TRACING_FLAGS},
        "args": _avals(args),
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
    }, sort_keys=True, default=str)
    return Path(folder) / LOWERED_FOLDER / (hashlib.sha256(key.encode()).hexdigest()[:32]
                                            + ".jaxexport")


def compile_stored(fn: Callable, args: tuple, spec: Any, donate_argnums: tuple[int, ...] = ()) -> Callable:
    """`jax.jit(fn, donate_argnums=donate_argnums)` compiled for `args` (a tuple of arrays);
    `fn` returns dicts, lists or tuples of arrays. `spec` (JSON-able) names the program:
    everything `fn` closes over that changes what it traces, and the arguments' layout over
    devices where it varies. Only for programs built from rljax's own code: the key covers
    rljax's source files, not a caller's, so a caller's edited function would be served stale.

    With the persistent compilation cache off this is `jax.jit(fn).lower(*args).compile()`
    (with `compiler_options()`, as every path here).
    With it on, the lowered program is stored beside the cache (`jax.export`, keyed on `spec`,
    the arguments' shapes and dtypes, rljax's source files, library versions and jax's tracing
    flags) and a later process compiles the stored program without tracing `fn`; the XLA cache
    then serves the compile itself. Both go through the stored program, so they run the same
    executable. A stored program that cannot be read or written only costs one warning line and
    a normal trace.
    """
    import jax

    def compile_now(function: Callable) -> Callable:
        return jax.jit(function, donate_argnums=donate_argnums).lower(*args).compile(compiler_options())

    path = stored_program_path(spec, args)
    if path is None:
        return compile_now(fn)
    exported = None
    if path.exists():
        try:
            exported = jax.export.deserialize(bytearray(path.read_bytes()))
            if _avals(exported.in_avals) != _avals(args):
                raise ValueError("its arguments do not match")
        except Exception as error:  # corrupted or truncated: trace again, rewrite it
            _warn_once(f"stored program {path} is not usable ({type(error).__name__}: "
                       f"{str(error)[:120]}); tracing anew")
            exported = None
    if exported is None:
        try:
            blob = jax.export.export(jax.jit(fn))(*args).serialize()
        except Exception as error:  # e.g. a custom call jax.export does not accept
            _warn_once(f"cannot store a lowered program ({type(error).__name__}: "
                       f"{str(error)[:120]}); compiling without it")
            return compile_now(fn)
        try:
            atomic_write(path, lambda file: file.write(blob))
        except OSError as error:
            _warn_once(f"cannot write {path} ({error}); the next run traces again")
        # The program a later process reads back, so both run the same executable.
        exported = jax.export.deserialize(blob)
    _load_lapack_kernels()
    return compile_now(exported.call)


@functools.cache
def _load_lapack_kernels() -> None:
    """Make XLA:CPU's LAPACK kernels callable, as lowering a linear-algebra op would.

    jaxlib binds its LAPACK kernels (the QR of flax's orthogonal init) to scipy's routines when
    it first lowers such an op. A stored program is not lowered op by op, so without this its
    QR calls an unbound kernel and the process crashes (a segmentation fault, seen with jaxlib
    0.9.2). Lowering one tiny QR binds them all; it is not compiled. Runs once per process."""
    import jax

    if jax.default_backend() != "cpu":
        return
    import numpy as np

    jax.jit(jax.numpy.linalg.qr).lower(np.eye(2, dtype=np.float32))


def quiet_xla_cpu_cache_logs() -> None:
    """Hide XLA:CPU's C++ log lines on every cache load, before jax is imported.

    jaxlib 0.9 logs two E-level lines per loaded executable ("Target machine feature
    +prefer-no-gather is not supported on the host machine", jax issue 38445): LLVM tuning hints
    checked as if they were ISA features. The executable loads and runs correctly, so the
    command line hides C++ logs below FATAL unless TF_CPP_MIN_LOG_LEVEL is already set.
    Has no effect once jax is imported.
    """
    if "jax" not in sys.modules:
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
