"""`python -m rljax ARGS` that stops itself with SIGINT right after its first checkpoint, as a
user's Ctrl-C would, but at a known point: for tests/test_resume_devices.py.

    python -m tests.interrupt_worker train ALGO ...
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


if __name__ == "__main__":
    checkpoint.save = _save_then_interrupt
    sys.exit(cli.main(sys.argv[1:]))
