"""Suite-wide settings.

- In-process CLI calls never touch the user's compilation cache.
- XLA's LLVM backend compiles at -O0. The suite compiles several hundred small programs and
  spends most of its time in XLA; -O0 halves each compile (PPO's tiny config on a 2-core EPYC:
  6.1 s -> 3.3 s) and leaves the HLO (what is computed) as it is. Floats can differ from a default
  build in their last bits (vectorised reductions), so every test compares runs made under the
  same flags: subprocesses inherit XLA_FLAGS. `RLJAX_TEST_XLA_OPT=default pytest` runs the suite
  with XLA's default optimisation instead.
- Tried and not kept: `--xla_cpu_use_fusion_emitters=false` as well halves each compile again
  (the suite: 7 min 12 s -> 4 min 37 s on the 2-core EPYC), but at -O0 the legacy emitters make
  floats depend on a program's structure: a DQN run with and without a progress callback ended
  one parameter apart by 1 ulp, and six bitwise tests (chunked = whole, callback = none,
  sharded = one device) failed. Under the flags users run, they hold.
"""

import os
import shutil
import tempfile

# The CLI turns the persistent compilation cache on by default; tests that want it set their own.
os.environ["RLJAX_CACHE_DIR"] = ""

_OPT_FLAG = "--xla_backend_optimization_level"
if os.environ.get("RLJAX_TEST_XLA_OPT") != "default" and _OPT_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_OPT_FLAG}=0".strip()

# One compilation cache for the whole run, shared by the xdist workers: many tests build the
# same small programs (the same tiny config in several modules, and on both workers), and a
# program compiled once is loaded from then on. The process that starts the run makes the folder
# (workers inherit the variable) and deletes it at the end; `RLJAX_TEST_SUITE_CACHE=` turns it
# off. Results are bitwise the same with and without the cache (tests/test_cache.py).
_SUITE_CACHE_VAR = "RLJAX_TEST_SUITE_CACHE"
_OWNED_CACHE = None
if _SUITE_CACHE_VAR not in os.environ:
    _OWNED_CACHE = os.environ[_SUITE_CACHE_VAR] = tempfile.mkdtemp(prefix="rljax-suite-cache-")
if os.environ[_SUITE_CACHE_VAR]:
    from rljax.cache import enable_compilation_cache

    enable_compilation_cache(os.environ[_SUITE_CACHE_VAR])


def pytest_unconfigure(config):
    if _OWNED_CACHE is not None:
        shutil.rmtree(_OWNED_CACHE, ignore_errors=True)
