"""Names a package exports without importing their modules until first used (PEP 562's module ``__getattr__``).

A package whose modules pull in heavy libraries (torch, MuJoCo) exports its names this way, so that importing one
light submodule of it (a config, the action ids) does not load the rest.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, modules: dict[str, str]) -> tuple[list[str], Callable[[str], Any]]:
    """``__all__`` and ``__getattr__`` for ``package``: name -> the module that defines it, imported on first use."""

    def __getattr__(name: str) -> Any:
        if name not in modules:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(modules[name]), name)

    return sorted(modules), __getattr__
