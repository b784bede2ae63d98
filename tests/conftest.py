"""Suite-wide settings.

- In-process CLI calls never touch the user's compilation cache.
- XLA's LLVM backend compiles at -O0. The suite compiles several hundred small programs and
  spends most of its time in XLA; -O0 halves each compile (PPO's tiny config on a 2-core EPYC:
  6.1 s -> 3.3 s) and leaves the HLO (what is computed) as it is. Floats can differ from a default
  build in their last bits (vectorised reductions), so every test compares runs made under the
  same flags: subprocesses inherit XLA_FLAGS. `RLJAX_TEST_XLA_OPT=default pytest` runs the suite
  with XLA's default optimisation instead.
"""

import os

# The CLI turns the persistent compilation cache on by default; tests that want it set their own.
os.environ["RLJAX_CACHE_DIR"] = ""

_OPT_FLAG = "--xla_backend_optimization_level"
if os.environ.get("RLJAX_TEST_XLA_OPT") != "default" and _OPT_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_OPT_FLAG}=0".strip()
