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
  from the host between chunks of iterations instead (`rljax.training.run_chunked`).
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

ENV_VAR = "RLJAX_CACHE_DIR"

_CACHE_WARNING = r"Error (reading|writing) persistent compilation cache"
_warned = False


def default_cache_dir() -> str | None:
    """Where the command line caches programs: `$RLJAX_CACHE_DIR`, else `$XDG_CACHE_HOME/rljax`,
    else `~/.cache/rljax`. `RLJAX_CACHE_DIR=` (set, empty) means no cache: returns None."""
    if ENV_VAR in os.environ:
        return os.environ[ENV_VAR] or None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "rljax")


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
