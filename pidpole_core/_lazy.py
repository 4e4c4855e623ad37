"""Public names imported on first use: a package's ``__init__`` lists where each name lives,
and importing the package (or a light module inside it) loads nothing else, so that
``pidpole --help`` does not wait for scipy, scikit-learn and python-control."""

from __future__ import annotations

import sys
import types
from importlib import import_module
from typing import Any


def install_lazy_exports(package: str, exports: dict[str, str]) -> None:
    """Make ``package`` import each name of ``exports`` (name -> relative module, e.g.
    ``".plant"``) on first use.

    No module of the core shares a name with a function any more, but the deprecated module
    paths do (``pidpole_core.responses`` was the module of :func:`responses`): importing one
    must not store the module over the function, so the import system's binding of a
    submodule to an exported name is dropped.
    """

    class LazyModule(types.ModuleType):
        def __getattr__(self, name: str) -> Any:
            where = exports.get(name)
            if where is None:
                raise AttributeError(f"module {package!r} has no attribute {name!r}")
            value = getattr(import_module(where, package), name)
            types.ModuleType.__setattr__(self, name, value)  # later look-ups are plain
            return value

        def __setattr__(self, name: str, value: Any) -> None:
            if name in exports and isinstance(value, types.ModuleType):
                return  # a submodule of the same name: the exported object keeps the name
            types.ModuleType.__setattr__(self, name, value)

        def __dir__(self) -> list[str]:
            return sorted(set(self.__dict__) | set(exports))

    sys.modules[package].__class__ = LazyModule
