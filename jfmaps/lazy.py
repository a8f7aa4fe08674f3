"""Submodules loaded on first use: a package's ``__getattr__`` that imports the named
submodules when they are first asked for, so that their dependencies (optax, matplotlib,
worker pools) load only then."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType


def lazy_submodules(package: str, names: dict[str, str]) -> Callable[[str], ModuleType]:
    """A module-level ``__getattr__`` for ``package``: ``names`` maps an attribute to the
    module imported for it on first access.

    Example:
        >>> getattr_ = lazy_submodules("jfmaps", {"learn": "jfmaps.learn"})
        >>> getattr_("learn").__name__
        'jfmaps.learn'
    """

    def __getattr__(name: str) -> ModuleType:
        if name in names:
            return importlib.import_module(names[name])
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
