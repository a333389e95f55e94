"""Members of a batch split over devices and processes, with JAX's own machinery.

A batch (flutter studies, design grids, the starts of an optimisation) is a pytree whose
leaves have a leading member axis. :func:`over_members` lays that axis over a one-axis
:class:`jax.sharding.Mesh` (``"members"``) of the chosen devices, runs the per-device
program under :func:`jax.shard_map` (each device maps over its own share; no communication
inside), and gathers the results in member order. The member count is padded with copies
of the last member to a multiple of the devices, and the padding is cut off again, so the
result is the unsharded one member for member.

Under :func:`jax.distributed.initialize` (:func:`initialize`) the mesh spans the chosen
devices of every process: each process builds the whole batch on the host (it is cheap and
identical), places only its own devices' shares (:func:`jax.make_array_from_callback`), and
the shares come back to every process by one all-gather
(:func:`jax.experimental.multihost_utils.process_allgather`; on the CPU over Gloo).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.tree_util as jtu
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = [
    "AXIS",
    "DistributedSetup",
    "ENVIRONMENT",
    "device_mesh",
    "initialize",
    "is_lead",
    "over_members",
    "padded_size",
]

AXIS = "members"
"""The mesh axis the member axis of a batch is laid over."""


def device_mesh(devices: int) -> Mesh:
    """A one-axis mesh of ``devices`` devices of every process (each process's first
    ``devices`` local devices, processes in order): the caller has checked the count."""
    chosen = []
    for process in range(jax.process_count()):
        local = [d for d in jax.devices() if d.process_index == process]
        chosen.extend(sorted(local, key=lambda d: d.id)[:devices])
    return Mesh(np.array(chosen), (AXIS,))


def padded_size(n: int, mesh: Mesh) -> int:
    """``n`` members rounded up to a multiple of the mesh's devices."""
    size = mesh.devices.size
    return size * math.ceil(n / size)


@eqx.filter_jit
def _sharded(fn, mesh, members, shared):
    dynamic, static = eqx.partition(shared, eqx.is_array)

    def local(m, d):
        return fn(m, eqx.combine(d, static))

    # check_vma off: the per-device programs run while_loops whose carries start from
    # constants and become member-dependent, which the varying-axis check would refuse
    # although nothing is communicated.
    return jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(PartitionSpec(AXIS), PartitionSpec()),
        out_specs=PartitionSpec(AXIS),
        check_vma=False,
    )(members, dynamic)


def _place(host: np.ndarray, sharding: NamedSharding) -> jax.Array:
    # Every process holds the whole batch; each places only its own devices' shares.
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


@contextlib.contextmanager
def _stdout_on_stderr():
    """File descriptor 1 pointed at stderr for the duration: Gloo announces its first
    connection on the C++ stdout, which carries the command line's JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _gather(tree: Any) -> Any:
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    with _stdout_on_stderr():
        return jtu.tree_map(
            lambda x: np.asarray(multihost_utils.process_allgather(x, tiled=True)), tree
        )


def over_members(
    fn: Callable[[Any, Any], Any], members: Any, shared: Any = None, *, devices: int = 1
) -> Any:
    """``fn(members, shared)`` with the leading axis of ``members`` split over ``devices``
    devices (of every process), as host arrays in member order.

    ``fn`` maps over the members it is given (``jax.lax.map`` or ``jax.vmap``) and must be
    hashable (a module-level function), as must the non-array leaves of ``shared``, which
    every device gets whole. Compiled once per function, shapes and device count."""
    leaves = jtu.tree_leaves(members)
    n = leaves[0].shape[0]
    mesh = device_mesh(devices)
    size = padded_size(n, mesh)
    index = np.minimum(np.arange(size), n - 1)  # pad with copies of the last member
    sharding = NamedSharding(mesh, PartitionSpec(AXIS))
    placed = jtu.tree_map(lambda x: _place(np.asarray(x)[index], sharding), members)
    out = _gather(_sharded(fn, mesh, placed, shared))
    return jtu.tree_map(lambda x: np.asarray(x)[:n], out)


class DistributedSetup(eqx.Module):
    """Where this process stands among the processes of one run."""

    coordinator: str
    """host:port of process 0's coordination service."""
    num_processes: int
    process_id: int


ENVIRONMENT = ("HARWING_COORDINATOR", "HARWING_NUM_PROCESSES", "HARWING_PROCESS_ID")
"""The environment variables :func:`initialize` reads where no argument is given."""


def _setup(coordinator, num_processes, process_id) -> DistributedSetup | None:
    env = os.environ
    coordinator = coordinator or env.get(ENVIRONMENT[0])
    num_processes = num_processes if num_processes is not None else env.get(ENVIRONMENT[1])
    process_id = process_id if process_id is not None else env.get(ENVIRONMENT[2])
    given = [x is not None for x in (coordinator, num_processes, process_id)]
    if not any(given):
        return None
    if not all(given):
        raise ValueError(
            "distributed: give the coordinator (host:port), the process count and this "
            "process's id together (--coordinator, --num-processes, --process-id, or "
            f"{', '.join(ENVIRONMENT)})"
        )
    try:
        num_processes, process_id = int(num_processes), int(process_id)
    except (TypeError, ValueError):
        raise ValueError(
            "distributed: the process count and the process id must be integers"
        ) from None
    if num_processes < 1:
        raise ValueError(f"num_processes = {num_processes} is invalid: must be >= 1")
    if not 0 <= process_id < num_processes:
        raise ValueError(
            f"process_id = {process_id} is invalid: must be in [0, {num_processes - 1}]"
        )
    host, _, port = str(coordinator).rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(
            f"coordinator = {coordinator!r} is invalid: expected host:port, e.g. node0:12355"
        )
    return DistributedSetup(str(coordinator), num_processes, process_id)


def initialize(coordinator=None, num_processes=None, process_id=None, *, auto=False):
    """Join a run of several processes (:func:`jax.distributed.initialize`) before any
    computation; a no-op when nothing is given. Arguments, else the ``HARWING_*``
    environment variables; ``auto``: JAX's own detection (SLURM, Open MPI, Cloud TPU).
    Returns the setup, or None for a single process."""
    setup = None if auto else _setup(coordinator, num_processes, process_id)
    if setup is None and not auto:
        return None
    # Cross-process gathers of CPU arrays need a collectives library; Gloo ships with
    # jaxlib. GPUs use NCCL whatever this says.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if auto:
        jax.distributed.initialize()
        return DistributedSetup("auto", jax.process_count(), jax.process_index())
    jax.distributed.initialize(
        coordinator_address=setup.coordinator,
        num_processes=setup.num_processes,
        process_id=setup.process_id,
    )
    return setup


def is_lead() -> bool:
    """This process is the one that prints and writes (process 0, or the only one)."""
    return jax.process_index() == 0
