"""Spread a batch of points over every device, and over hosts when launched multi-process.

The batch axis is split over a 1-D :class:`jax.sharding.Mesh` of all devices (``jax.devices()``:
the local ones, or every process's after :func:`initialize_distributed`). Each device integrates its
share with :func:`jax.shard_map`, so its adaptive while-loop runs only until *its* slowest member
finishes (a plain ``jit`` over a sharded batch would synchronise the loop condition across devices
every step). Points are independent, so the results equal the unsharded run's.

Multi-host: start one process per host with ``JAX_COORDINATOR_ADDRESS=host:port``,
``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` set (or under SLURM / Open MPI, which JAX detects), and
call :func:`initialize_distributed` before anything else touches JAX (the ``gyrofit sweep`` command
does). Every process builds the same grid; each feeds its own devices' shards and all gather the
results; process 0 writes the files.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._errors import GyrofitError, InputError
from .._runtime.programs import Program
from ._solve import PointSummary, SolveSettings, solve_points_leaves

BATCH_AXIS = "batch"


def _int_env(name: str) -> int:
    text = os.environ.get(name)
    if text is None:
        raise InputError(
            f"JAX_COORDINATOR_ADDRESS is set but {name} is not (a multi-host launch needs both)"
        )
    try:
        return int(text)
    except ValueError:
        raise InputError(f"environment variable {name}={text!r} is not an integer") from None


def launched_multi_process() -> bool:
    """Whether the environment describes a multi-process launch (explicit or SLURM / Open MPI)."""
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    for name in ("SLURM_NTASKS", "OMPI_COMM_WORLD_SIZE"):
        try:
            if int(os.environ.get(name, "1")) > 1:
                return True
        except ValueError:
            pass
    return False


def initialize_distributed() -> bool:
    """Call ``jax.distributed.initialize`` when launched multi-process; a no-op otherwise.

    Reads ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID``, or lets JAX
    detect SLURM / Open MPI. Must run before any JAX computation.

    Returns:
        Whether this process is part of a multi-process run.

    Raises:
        InputError: a partial or malformed set of variables.
    """
    if not launched_multi_process():
        return False
    if jax.distributed.is_initialized():
        return True
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        raise GyrofitError(
            "a multi-process launch was detected (JAX_COORDINATOR_ADDRESS, SLURM or Open MPI), but "
            "JAX was already in use in this process, so jax.distributed cannot start; initialise "
            "it before any JAX computation"
        )
    address = os.environ.get("JAX_COORDINATOR_ADDRESS")
    if address:
        num_processes = _int_env("JAX_NUM_PROCESSES")
        process_id = _int_env("JAX_PROCESS_ID")
        if not 0 <= process_id < num_processes:
            raise InputError(
                f"JAX_PROCESS_ID={process_id} must lie in [0, JAX_NUM_PROCESSES={num_processes})"
            )
        jax.distributed.initialize(address, num_processes=num_processes, process_id=process_id)
    else:
        jax.distributed.initialize()
    return True


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``batch`` over ``devices`` (default: all devices of all processes)."""
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise InputError("no devices to run the sweep on")
    return Mesh(np.asarray(devices), (BATCH_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Split the leading (batch) axis over the mesh, replicate the rest."""
    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def shard_batch(tree, mesh: Mesh):
    """Place every leaf of a host pytree (leading axis = batch) as a global array over ``mesh``.

    Each process supplies the shards of its own devices from its (identical) copy of the data.
    """
    sharding = batch_sharding(mesh)

    def place(leaf):
        host = np.asarray(leaf)
        return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])

    return jax.tree.map(place, tree)


def replicate(tree, mesh: Mesh):
    """Place every array leaf of a host pytree on all devices of ``mesh`` (a full copy each)."""
    sharding = NamedSharding(mesh, PartitionSpec())

    def place(leaf):
        host = np.asarray(leaf)
        return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])

    return jax.tree.map(place, tree)


def gather(tree):
    """Host NumPy copies of a pytree of (possibly multi-process) global arrays."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
    return jax.tree.map(np.asarray, tree)


def sharded_solver(mesh: Mesh):
    """``solve(x0s, params, settings) -> PointSummary``, the batch split over ``mesh``.

    The batch length must be a multiple of the mesh size. The program is a
    :class:`gyrofit._runtime.programs.Program`: exported, and compiled once, for these devices
    (traced in every process where the mesh spans several).
    """
    spec = PartitionSpec(BATCH_AXIS)
    mapped = jax.shard_map(
        solve_points_leaves,
        mesh=mesh,
        in_specs=(spec, spec, PartitionSpec()),
        out_specs=spec,
        check_vma=False,  # diffrax's while-loops carry unannotated state
    )
    return Program("sweep-sharded", mapped, rebuild=lambda leaves: PointSummary(*leaves))


def solve_sharded(solver, x0s, params, settings: SolveSettings, mesh: Mesh) -> PointSummary:
    """Run ``solver`` (from :func:`sharded_solver`) on host inputs; host NumPy results."""
    x0s, params = shard_batch((x0s, params), mesh)
    return gather(solver(x0s, params, replicate(settings, mesh)))
