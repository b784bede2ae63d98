"""`python -m rljax ARGS` for tests/test_cache.py, counting how many times the algorithm's
`run` (the training chunk's body) is traced; its last stderr line says the count.

    python -m tests.cli_trace_worker train ALGO ...
"""

import sys

from rljax import algos, cli

traces = 0


def _counting(module) -> None:
    original = module.run

    def run(*args, **kwargs):
        global traces
        traces += 1
        return original(*args, **kwargs)

    module.run = run


if __name__ == "__main__":
    argv = sys.argv[1:]
    if "train" in argv:
        _counting(algos.get(argv[argv.index("train") + 1]))
    status = cli.main(argv)
    print(f"rljax-test: run traced {traces}", file=sys.stderr)
    sys.exit(status)
