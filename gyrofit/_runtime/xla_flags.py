"""XLA's options for quicker compiles, set before JAX starts its backend.

XLA's CPU fusion emitters (its default) take 1.4-1.6x as long to compile gyrofit's programs as
its loop emitters, which run as fast and give the same numbers to rounding: the fit of a 7 s
recording compiled in 10.8 s against 6.7-7.7 s, computed in 0.9-1.0 s either way, and fitted the
same values and standard errors to the last bit; a simulation's states agree to 1e-12, far
inside the solver's 1e-9 (``tests/test_cli_core.py`` checks it). The ``gyrofit`` command and the
test suite use the loop emitters; a notebook chooses for itself (set ``XLA_FLAGS`` before JAX
runs anything, as :func:`enable_quick_compiles` does).
"""

import os

QUICK_COMPILES = "--xla_cpu_use_fusion_emitters=false"


def enable_quick_compiles() -> None:
    """Add :data:`QUICK_COMPILES` to ``XLA_FLAGS`` unless they already choose the emitters
    (read when JAX starts its backend: no effect once it has)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {QUICK_COMPILES}".strip()
