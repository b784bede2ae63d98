"""Using every core of a CPU: split the host into several XLA devices before jax starts.

XLA runs one program on one CPU device with a thread pool, but the vmapped members of a sweep
only scale across cores when they are sharded over several devices. Call `use_cpu_cores()`
before anything imports jax (or set the flag in the shell:
`XLA_FLAGS=--xla_force_host_platform_device_count=2`).
"""

from __future__ import annotations

import os
import re
import sys

_FLAG = "--xla_force_host_platform_device_count"


def use_cpu_cores(count: int | None = None) -> int:
    """Ask XLA for `count` CPU devices (default: every core). Returns the count set.

    Raises RuntimeError if jax's backend has already started, since the flag is read once.
    """
    count = count or os.cpu_count() or 1
    if count < 1:
        raise ValueError(f"count must be a positive integer, got {count}")
    jax = sys.modules.get("jax")
    if jax is not None:
        try:
            from jax._src import xla_bridge

            started = bool(xla_bridge._backends)  # noqa: SLF001 - no public query exists
        except Exception:
            started = True
        if started:
            raise RuntimeError(
                "jax has already started its backend; call rljax.runtime.devices.use_cpu_cores() "
                "before any jax computation, or set XLA_FLAGS in the shell"
            )
    flags = re.sub(rf"{_FLAG}=\d+", "", os.environ.get("XLA_FLAGS", "")).strip()
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={count}".strip()
    return count
