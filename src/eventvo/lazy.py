"""Lazily loaded package attributes (PEP 562), so that importing a package does not load torch.

A package lists its public names with the module that defines each, and sets
``__getattr__, __dir__ = lazy_exports(__name__, table, globals())``: a name is imported on its
first look-up and then stored in the package, so later look-ups are plain attribute reads.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, table: dict[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose names ``table`` maps to defining modules
    (relative to the package, e.g. ``".formats"``); ``namespace`` is the package's ``globals()``."""

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__
