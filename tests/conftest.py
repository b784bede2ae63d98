"""Suite-wide settings: in-process CLI calls never touch the user's compilation cache."""

import os

# The CLI turns the persistent compilation cache on by default; tests that want it set their own.
os.environ["RLJAX_CACHE_DIR"] = ""
