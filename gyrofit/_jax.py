"""JAX as gyrofit needs it: float64 on for the whole process (the model's tolerances, 1e-9, and
the fits need it). Every module that uses JAX imports this first, so that importing ``gyrofit``
itself imports no JAX until something needs it."""

import jax

jax.config.update("jax_enable_x64", True)
