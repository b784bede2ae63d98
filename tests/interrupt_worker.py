"""`python -m rljax ARGS` that stops itself with SIGINT right after its first checkpoint, as a
user's Ctrl-C would, but at a known point: for tests/test_resume_devices.py.

    python -m tests.interrupt_worker [--whole FOLDER] train ALGO ... --out CUT

With `--whole FOLDER` it first runs the same command uninterrupted into FOLDER, in this same
process and device layout (its programs are then compiled once for both runs).
"""

import os
import signal
import sys

from rljax import cli
from rljax.runtime import checkpoint

_save = checkpoint.save


def _save_then_interrupt(*args, **kwargs):
    """The first checkpoint, then SIGINT to this process (the handler train installed)."""
    checkpoint.save = _save
    result = _save(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGINT)
    return result


def _with_out(argv: list[str], folder: str) -> list[str]:
    """`argv` with the value of its `--out` replaced by `folder`."""
    index = argv.index("--out")
    return [*argv[:index + 1], folder, *argv[index + 2:]]


if __name__ == "__main__":
    argv = sys.argv[1:]
    if argv[:1] == ["--whole"]:
        whole, argv = argv[1], argv[2:]
        if cli.main(_with_out(argv, whole)) != 0:
            sys.exit("the uninterrupted run failed")
    checkpoint.save = _save_then_interrupt
    sys.exit(cli.main(argv))
