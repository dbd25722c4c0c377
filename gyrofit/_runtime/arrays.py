"""Host values as float64 JAX arrays, without a compiled program for each (``import gyrofit``
has turned float64 on)."""

import jax
import jax.numpy as jnp
import numpy as np


def on_device(values, dtype=None) -> jax.Array:
    """Host ``values`` (a number, a list, a NumPy array) as a JAX array of ``dtype`` (default
    theirs), by a transfer alone: ``jnp.asarray`` with a dtype runs a small compiled program of
    its own for each."""
    return jax.device_put(np.asarray(values, dtype))


def float64(value) -> jax.Array:
    """``value`` as a float64 JAX array, without an eager program for a value from the host.

    ``jnp.asarray(v, dtype=jnp.float64)`` of a number, a list or a NumPy array lowers and
    compiles a conversion program of its own, milliseconds each, on the way of every command.
    A host value is put on the device as it is instead; a traced value converts inside its
    trace; a float64 array stays.
    """
    if isinstance(value, jax.core.Tracer):
        return jnp.asarray(value, dtype=jnp.float64)
    if isinstance(value, jax.Array):
        return value if value.dtype == jnp.float64 else jnp.asarray(value, dtype=jnp.float64)
    return on_device(value, np.float64)
