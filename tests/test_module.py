"""gyrofit._runtime.module: the immutable pytree modules gyrofit's types are made of."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gyrofit._runtime.module import Module, combine, field, is_array, partition


class Point(Module):
    xy: jax.Array
    name: str = field(static=True, default="p")
    weight: float = 1.0

    def __check_init__(self):
        if np.shape(self.xy)[-1:] != (2,):
            raise ValueError(f"xy has shape {np.shape(self.xy)}")


class Scaled(Module):
    """A custom ``__init__``: fields set there, derived ones included."""

    point: Point
    factor: float = field(static=True)
    scaled: jax.Array

    def __init__(self, point: Point, factor: float):
        self.point = point
        self.factor = float(factor)
        self.scaled = point.xy * factor


def test_fields_are_leaves_and_static_fields_structure():
    p = Point(np.array([1.0, 2.0]), name="tip", weight=0.5)
    leaves, treedef = jax.tree.flatten(p)
    assert len(leaves) == 2 and leaves[1] == 0.5  # xy, weight; name is not a leaf
    assert treedef != jax.tree.structure(Point(np.zeros(2), name="ring"))
    paths = [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_flatten_with_path(p)[0]]
    assert paths == [".xy", ".weight"]
    back = jax.tree.unflatten(treedef, leaves)
    assert type(back) is Point and back.name == "tip" and back == p


def test_immutable_after_init_and_checked():
    p = Point(np.zeros(2))
    with pytest.raises(dataclasses.FrozenInstanceError, match="immutable"):
        p.weight = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        del p.xy
    with pytest.raises(ValueError, match=r"xy has shape \(3,\)"):
        Point(np.zeros(3))
    moved = dataclasses.replace(p, weight=3.0)  # a new one, checked again
    assert moved.weight == 3.0 and p.weight == 1.0
    with pytest.raises(ValueError):
        dataclasses.replace(p, xy=np.zeros(4))


def test_custom_init_and_unflatten_without_init():
    s = Scaled(Point(np.array([1.0, -2.0])), 3)
    np.testing.assert_array_equal(s.scaled, [3.0, -6.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.factor = 1.0
    # JAX rebuilds trees of placeholders: no __init__ (nor its check) runs on them
    rebuilt = jax.tree.map(lambda _: object(), s)
    assert type(rebuilt.point.xy) is object and rebuilt.factor == 3.0


def test_traced_through_jit_vmap_and_grad():
    @jax.jit
    def energy(p: Point):
        return p.weight * jnp.sum(p.xy**2)

    p = Point(jnp.array([3.0, 4.0]), weight=jnp.array(2.0))
    assert float(energy(p)) == 50.0
    grads = jax.grad(energy)(p)
    assert type(grads) is Point
    np.testing.assert_allclose(grads.xy, [12.0, 16.0])
    batch = Point(jnp.ones((5, 2)), weight=jnp.arange(5.0))
    np.testing.assert_allclose(jax.vmap(energy)(batch), 2.0 * np.arange(5.0))


def test_equality_hash_partition_combine():
    a, b = Point(np.array([1.0, 2.0])), Point(np.array([1.0, 2.0]))
    assert a == b and a != Point(np.array([1.0, 2.5])) and a != Point(a.xy, name="q")
    statics = partition(a)[1]  # a tree's static half: hashable (a kernel's key)
    assert hash(statics) == hash(partition(b)[1]) and statics.xy is None
    tree = (Scaled(a, 2.0), 7, "label")
    arrays, rest = partition(tree)
    assert all(is_array(leaf) for leaf in jax.tree.leaves(arrays))
    assert jax.tree.leaves(rest) == [1.0, 7, "label"]  # Point.weight, then the tuple's
    whole = combine(arrays, rest)
    assert jax.tree.structure(whole) == jax.tree.structure(tree)
    for x, y in zip(jax.tree.leaves(whole), jax.tree.leaves(tree)):
        np.testing.assert_array_equal(x, y)
