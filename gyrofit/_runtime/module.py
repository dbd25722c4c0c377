"""Immutable pytree modules: gyrofit's data types, as frozen dataclasses that JAX flattens.

A :class:`Module` is what ``equinox.Module`` is to gyrofit's types: a dataclass, immutable
after its ``__init__`` (the generated one or its own), checked by its ``__check_init__``, a JAX
pytree whose fields are its children, except those declared ``field(static=True)``, which are
part of its tree structure (a compiled program is specialised on them). Unflattening makes no
new call of ``__init__`` (JAX rebuilds trees of tracers and placeholders).

Why not equinox's: importing equinox takes 0.35-0.45 s (0.12x ``python -c "import jax,
diffrax"``, the floor ``experiments/bench_cli.py`` measures against), and a command whose
programs are already compiled needs nothing of it: a second ``gyrofit fit`` loads its program
and runs it. diffrax and optax bring equinox with them when a program is traced anew.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

__all__ = ["Module", "field", "is_array", "partition", "combine"]


def field(*, static: bool = False, **kwargs):
    """A :class:`Module`'s field (``dataclasses.field``'s arguments); ``static``: part of the
    tree's structure, not a leaf (a Python value a program is specialised on)."""
    metadata = dict(kwargs.pop("metadata", None) or {})
    if static:
        metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


_BUILDING = "_gyrofit_module_building"


class Module:
    """The base of gyrofit's data types (see the module docstring). Subclasses are dataclasses
    without the decorator; assign fields in ``__init__`` only."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        dataclasses.dataclass(eq=False, repr=True)(cls)
        init = getattr(cls.__init__, "__wrapped__", cls.__init__)
        checks = [
            k.__dict__["__check_init__"] for k in cls.__mro__ if "__check_init__" in k.__dict__
        ]

        @functools.wraps(init)
        def __init__(self, *args, **kw):
            object.__setattr__(self, _BUILDING, True)
            try:
                init(self, *args, **kw)
            finally:
                object.__delattr__(self, _BUILDING)
            for check in checks:
                check(self)

        cls.__init__ = __init__
        fields = dataclasses.fields(cls)
        children = tuple(f.name for f in fields if not f.metadata.get("static", False))
        structure = tuple(f.name for f in fields if f.metadata.get("static", False))
        keys = tuple(jax.tree_util.GetAttrKey(name) for name in children)

        def flatten_with_keys(module):
            return [(k, getattr(module, n)) for k, n in zip(keys, children)], tuple(
                getattr(module, n) for n in structure
            )

        def flatten(module):
            return [getattr(module, n) for n in children], tuple(
                getattr(module, n) for n in structure
            )

        def unflatten(static, leaves):
            module = object.__new__(cls)
            for name, value in zip(children, leaves):
                object.__setattr__(module, name, value)
            for name, value in zip(structure, static):
                object.__setattr__(module, name, value)
            return module

        jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)

    def __setattr__(self, name, value):
        if not self.__dict__.get(_BUILDING, False):
            raise dataclasses.FrozenInstanceError(
                f"{type(self).__name__} is immutable: cannot assign {name!r} "
                "(make a new one: dataclasses.replace)"
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        raise dataclasses.FrozenInstanceError(f"{type(self).__name__} is immutable")

    def __eq__(self, other):
        """Equal trees: the same type and structure (static fields included) and equal leaves
        (arrays elementwise, all of them)."""
        if type(self) is not type(other):
            return NotImplemented
        leaves, tree = jax.tree.flatten(self)
        other_leaves, other_tree = jax.tree.flatten(other)
        return tree == other_tree and all(_leaf_equal(a, b) for a, b in zip(leaves, other_leaves))

    def __hash__(self):
        return hash((type(self), *jax.tree.leaves(self)))


def _leaf_equal(a, b) -> bool:
    if is_array(a) or is_array(b):
        return np.shape(a) == np.shape(b) and bool(np.all(np.asarray(a) == np.asarray(b)))
    return bool(a == b)


def is_array(leaf) -> bool:
    """A NumPy or JAX array (or NumPy scalar): what a compiled program takes as an input."""
    return isinstance(leaf, (jax.Array, np.ndarray, np.generic))


def partition(tree) -> tuple:
    """``(arrays, rest)``: two trees of ``tree``'s structure, the array leaves in the first and
    every other leaf in the second, None in the other's place (:func:`combine` undoes it)."""
    leaves, treedef = jax.tree.flatten(tree)
    arrays = [leaf if is_array(leaf) else None for leaf in leaves]
    rest = [None if is_array(leaf) else leaf for leaf in leaves]
    return jax.tree.unflatten(treedef, arrays), jax.tree.unflatten(treedef, rest)


def combine(arrays, rest):
    """The tree that :func:`partition` split into ``arrays`` and ``rest``."""
    return jax.tree.map(
        lambda a, b: b if a is None else a, arrays, rest, is_leaf=lambda leaf: leaf is None
    )
