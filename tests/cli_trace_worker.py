"""`python -m rljax ARGS` for tests/test_cache.py, counting how many times the algorithm's
`run` (the training chunk's body) is traced; its last stderr line says the count.

    python -m tests.cli_trace_worker train ALGO ...

With RLJAX_TEST_CACHE_FAULT=full, every write of file contents under RLJAX_CACHE_DIR fails
with ENOSPC, as on a full disk (creating an empty file still works, so the folder passes the
writability probe); with =read-only, creating any file there fails with EACCES, as in a
read-only folder (root ignores permission bits, so a chmod cannot make one for root).
"""

import builtins
import errno
import io
import os
import sys
import tempfile

from rljax.runtime import cache

# What `rljax` does before anything imports jax (cli.main, through quiet_xla_cpu_cache_logs): this
# worker imports jax first (to count traces), which would otherwise let XLA:CPU's per-load log
# lines through on a host whose CPU features the AOT loader reports (jax issue 38445).
cache.quiet_xla_cpu_cache_logs()

from rljax import algos, cli  # noqa: E402
from tests import stored_program_worker as worker  # noqa: E402


def _inject_cache_faults(mode: str, folder: str) -> None:
    """Make writes under `folder` fail as `mode` ('full' or 'read-only') says."""
    root = os.path.realpath(folder)
    code = {"full": errno.ENOSPC, "read-only": errno.EACCES}[mode]

    def inside(path) -> bool:
        return os.path.realpath(os.fspath(path)).startswith(root)

    def fail(path):
        raise OSError(code, os.strerror(code), os.fspath(path))

    opened, mkstemp, named = builtins.open, tempfile.mkstemp, tempfile.NamedTemporaryFile

    def guarded_open(file, mode="r", *args, **kwargs):
        # jax writes its entries through open() (pathlib's or etils.epath's local backend);
        # NamedTemporaryFile opens its folder with an opener that creates the (empty) file
        if (isinstance(file, (str, os.PathLike)) and set(mode) & set("wax+") and inside(file)
                and not os.path.isdir(file)):
            fail(file)
        return opened(file, mode, *args, **kwargs)

    def guarded_mkstemp(*args, dir=None, **kwargs):
        if dir is not None and inside(dir):
            if mode == "read-only":
                fail(dir)
            descriptor, name = mkstemp(*args, dir=dir, **kwargs)
            os.close(descriptor)  # the empty file exists; its contents cannot be written
            os.unlink(name)
            fail(name)
        return mkstemp(*args, dir=dir, **kwargs)

    def guarded_named(*args, dir=None, **kwargs):
        if mode == "read-only" and dir is not None and inside(dir):
            fail(dir)
        return named(*args, dir=dir, **kwargs)

    builtins.open = io.open = guarded_open
    tempfile.mkstemp = guarded_mkstemp
    tempfile.NamedTemporaryFile = guarded_named


if __name__ == "__main__":
    argv = sys.argv[1:]
    fault = os.environ.get("RLJAX_TEST_CACHE_FAULT")
    if fault:
        _inject_cache_faults(fault, os.environ["RLJAX_CACHE_DIR"])
    if "train" in argv:
        worker.count_traces(algos.get(argv[argv.index("train") + 1]), "run")
    status = cli.main(argv)
    print(f"rljax-test: run traced {worker.traces}", file=sys.stderr)
    sys.exit(status)
