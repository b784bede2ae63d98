"""gymnax's `environment` and `spaces` modules, imported without its plotting libraries.

gymnax's package `__init__` imports every gymnax environment, and a few of them (Pong, Catch,
the mazes) import seaborn and matplotlib.pyplot at module level for their `render` only. seaborn
brings scipy.stats and pandas: `python -m benchmarks.import_time` measured `import rljax.envs`
after jax at 0.44 s this way and 1.85 s with gymnax imported whole (2-core AMD EPYC,
results/import_time.json), paid by every process that imports rljax's environments, for modules
they never use. So while gymnax is first imported, those two names are stand-ins that import the
real module on first use: gymnax's renderers still work (their first drawing imports seaborn),
and the stand-ins leave `sys.modules` when gymnax is in, so `import seaborn` anywhere else is
the ordinary import.
"""

from __future__ import annotations

import importlib
import sys
import types

_PLOTTING = ("seaborn", "matplotlib.pyplot")


class _ImportedOnFirstUse(types.ModuleType):
    """Stands for a module until an attribute is read, then forwards to the real one.

    (The import system reads `__spec__` of what it finds in sys.modules: a module object has
    that attribute, None, so the read does not reach `__getattr__`.)
    """

    def __getattr__(self, attribute: str):
        name = self.__name__
        if sys.modules.get(name) is self:  # read while gymnax is still importing
            del sys.modules[name]
        return getattr(importlib.import_module(name), attribute)


def _import_gymnax() -> None:
    if "gymnax" in sys.modules:
        return
    stand_ins = {name: _ImportedOnFirstUse(name) for name in _PLOTTING if name not in sys.modules}
    sys.modules.update(stand_ins)
    try:
        importlib.import_module("gymnax")
    finally:
        for name, stand_in in stand_ins.items():
            if sys.modules.get(name) is stand_in:
                del sys.modules[name]


_import_gymnax()

from gymnax.environments import environment, spaces  # noqa: E402

__all__ = ["environment", "spaces"]
