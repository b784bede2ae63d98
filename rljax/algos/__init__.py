"""Layer 2: the algorithms, one module each filling one contract (see `rljax.algos.registry`)."""

from __future__ import annotations

from rljax.algos.registry import algorithm_names, get, name_of

__all__ = ["algorithm_names", "get", "name_of"]
