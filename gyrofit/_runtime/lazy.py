"""Packages whose names load on first use (PEP 562): importing a package, or one light module of
it, does not import what its other modules need (JAX, OpenCV, matplotlib)."""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types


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


def lazy_module(name: str) -> types.ModuleType:
    """The module ``name``, imported when one of its attributes is first used.

    A run whose programs are loaded (``gyrofit._runtime.programs``) never traces them, so it
    needs diffrax, optimistix and optax only to build a program anew, and their import is a
    third of ``import jax, diffrax`` (docs/performance.md). Python's own
    :class:`importlib.util.LazyLoader` defers the import; the module is the same object
    everywhere (it sits in ``sys.modules``), so an ``import diffrax`` elsewhere gets it too. A
    module already imported is returned as it is.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None:
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
