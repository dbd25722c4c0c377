"""XLA's options for quicker compiles, set before JAX starts its backend.

XLA's CPU loop emitters compile gyrofit's programs faster than its default fusion emitters,
run them as fast, and give the same numbers to rounding: a simulation's states agree to 1e-12,
far inside the solver's 1e-9 (``tests/test_cli_core.py`` checks it; docs/performance.md gives
the compile times). The ``gyrofit`` command and the test suite use the loop emitters; a
notebook chooses for itself (set ``XLA_FLAGS`` before JAX runs anything, as
:func:`enable_quick_compiles` does).
"""

import os

QUICK_COMPILES = "--xla_cpu_use_fusion_emitters=false"


def enable_quick_compiles() -> None:
    """Add :data:`QUICK_COMPILES` to ``XLA_FLAGS`` unless they already choose the emitters
    (read when JAX starts its backend: no effect once it has)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {QUICK_COMPILES}".strip()
