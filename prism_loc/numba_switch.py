"""The switch between a numba kernel module and its numpy reference, one per module that has kernels.

A kernel module is imported on first use, so a process that never reaches it never pays numba's import; where
numba is not installed (or the import fails) the numpy reference runs. `use(False)` forces the reference, for the
tests that check the two agree and for a platform where a kernel misbehaves.
"""

from __future__ import annotations

import importlib
from functools import cache
from types import ModuleType


class NumbaSwitch:
    """`kernels()`: the module named at construction, or None when switched off or it cannot be imported."""

    def __init__(self, module: str) -> None:
        self.module = module
        self.enabled = True

    def use(self, enabled: bool) -> bool:
        """Use the kernels (True, the default) or the numpy reference (False); returns the previous setting, so a
        caller can restore it."""
        previous, self.enabled = self.enabled, bool(enabled)
        return previous

    def kernels(self) -> ModuleType | None:
        return _import(self.module) if self.enabled else None


@cache
def _import(module: str) -> ModuleType | None:
    try:
        return importlib.import_module(module)
    except ImportError:
        return None
