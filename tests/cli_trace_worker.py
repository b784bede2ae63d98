"""`python -m rljax ARGS` for tests/test_cache.py, counting how many times the algorithm's
`run` (the training chunk's body) is traced; its last stderr line says the count.

    python -m tests.cli_trace_worker train ALGO ...
"""

import sys

from rljax.runtime import cache

# What `rljax` does before anything imports jax (cli.main, through quiet_xla_cpu_cache_logs): this
# worker imports jax first (to count traces), which would otherwise let XLA:CPU's per-load log
# lines through on a host whose CPU features the AOT loader reports (jax issue 38445).
cache.quiet_xla_cpu_cache_logs()

from rljax import algos, cli  # noqa: E402
from tests import stored_program_worker as worker  # noqa: E402

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "train" in argv:
        worker.count_traces(algos.get(argv[argv.index("train") + 1]), "run")
    status = cli.main(argv)
    print(f"rljax-test: run traced {worker.traces}", file=sys.stderr)
    sys.exit(status)
