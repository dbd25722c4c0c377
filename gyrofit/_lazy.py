"""Packages whose names load on first use (PEP 562): importing a package, or one light module of
it, does not import what its other modules need (JAX, OpenCV, matplotlib)."""

from __future__ import annotations

import importlib


def lazy_names(package: str, names: dict[str, str], submodules=()):
    """``(__getattr__, __dir__)`` for a package whose public ``names`` (name -> defining module,
    relative to ``package``) and ``submodules`` load when first used."""

    def __getattr__(name: str):
        if name in names:
            module = importlib.import_module(names[name], package)
            value = getattr(module, name)
            setattr(importlib.import_module(package), name, value)
            return value
        if name in submodules:
            return importlib.import_module(f".{name}", package)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(names) | set(submodules))

    return __getattr__, __dir__
