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
import re
import sys
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.tree_util as jtu
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..rules import shorten

__all__ = [
    "AXIS",
    "DistributedSetup",
    "ENVIRONMENT",
    "device_mesh",
    "initialize",
    "is_lead",
    "HEARTBEAT_TIMEOUT_S",
    "JOIN_TIMEOUT_S",
    "JoinFailed",
    "PartnerLost",
    "heartbeat_timeout",
    "join_timeout",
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

JOIN_TIMEOUT_S = 120
"""Seconds a process waits for its partners to join (``HARWING_JOIN_TIMEOUT_S``), and for
their answer to the check that they all agree on the run."""

HEARTBEAT_TIMEOUT_S = 30
"""Seconds without a heartbeat after which the coordination service declares a process of
the run lost and ends the others (``HARWING_HEARTBEAT_TIMEOUT_S``). JAX's default, 100 s,
left a survivor of a killed partner silent for 103 s; a run whose processes stall for
longer than this without a heartbeat (they are sent from a thread of their own, so
compiling or computing does not stop them) should raise it."""

MAX_PROCESSES = 2**31 - 1
"""The most processes of one run: JAX's coordination service counts them in a C int."""


def _given(argument, name: str, variable: str):
    """(value, what it is called in messages): the argument by its name (the CLI adds the
    flag), else the environment variable by its own; an empty variable counts as unset."""
    if argument is not None and argument != "":
        return argument, name
    return os.environ.get(variable) or None, variable


def _integer(value, name: str, low: int, high: int, allowed: str) -> int:
    """An integer argument, or the digits of a variable (``2.5`` is not truncated to 2)."""
    text = str(value).strip()
    if (
        isinstance(value, bool)
        or not re.fullmatch(r"[+-]?[0-9]+", text)
        or not (low <= int(text) <= high)
    ):
        shown = shorten(text, 40) if isinstance(value, int) else repr(shorten(text, 40))
        raise ValueError(f"{name} = {shown} is invalid: must be {allowed}")
    return int(text)


def _setup(coordinator, num_processes, process_id) -> DistributedSetup | None:
    (coordinator, c_name), (num_processes, n_name), (process_id, p_name) = (
        _given(value, name, variable)
        for value, name, variable in zip(
            (coordinator, num_processes, process_id),
            ("coordinator", "num_processes", "process_id"),
            ENVIRONMENT,
            strict=True,
        )
    )
    # Each value given is checked on its own first, so that a bad one is named even where
    # the others are missing.
    if num_processes is not None:
        num_processes = _integer(
            num_processes, n_name, 1, MAX_PROCESSES, f"an integer in [1, {MAX_PROCESSES}]"
        )
    if process_id is not None:
        high = MAX_PROCESSES if num_processes is None else num_processes
        allowed = "an integer in [0, P - 1] for P processes"
        if num_processes is not None:
            allowed = f"an integer in [0, {high - 1}] ({n_name} = {num_processes})"
        process_id = _integer(process_id, p_name, 0, high - 1, allowed)
    if coordinator is not None:
        host, _, port = str(coordinator).rpartition(":")
        if not host or not (port.isascii() and port.isdigit()) or not 0 < int(port) < 65536:
            raise ValueError(
                f"{c_name} = {shorten(str(coordinator), 80)!r} is invalid: must be host:port "
                "with a port in [1, 65535], e.g. node0:12355"
            )
    given = [x is not None for x in (coordinator, num_processes, process_id)]
    if not any(given):
        return None
    if not all(given):
        raise ValueError(
            "distributed: give the coordinator (host:port), the process count and this "
            "process's id together (--coordinator, --num-processes, --process-id, or "
            f"{', '.join(ENVIRONMENT)})"
        )
    return DistributedSetup(str(coordinator), num_processes, process_id)


class JoinFailed(ValueError):
    """The processes of a run could not join or do not agree (a setup the user got
    wrong: counts, ids, host): exit 2."""


class PartnerLost(RuntimeError):
    """A process of the run stopped answering after the join: exit 3."""


def _seconds(variable: str, default: float, low: float, high: float) -> float:
    text = os.environ.get(variable) or None
    if text is None:
        return float(default)
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not low <= value <= high:
        raise ValueError(
            f"{variable} = {shorten(text, 40)!r} is invalid: must be a number of seconds in "
            f"[{low:g}, {high:g}]"
        )
    return value


def join_timeout() -> float:
    """``HARWING_JOIN_TIMEOUT_S`` (seconds, in [1, 86400]), else :data:`JOIN_TIMEOUT_S`."""
    return _seconds("HARWING_JOIN_TIMEOUT_S", JOIN_TIMEOUT_S, 1, 86400)


def heartbeat_timeout() -> int:
    """``HARWING_HEARTBEAT_TIMEOUT_S`` (whole seconds, in [2, 86400]), else
    :data:`HEARTBEAT_TIMEOUT_S`."""
    value = _seconds("HARWING_HEARTBEAT_TIMEOUT_S", HEARTBEAT_TIMEOUT_S, 2, 86400)
    if value != int(value):
        raise ValueError(
            f"HARWING_HEARTBEAT_TIMEOUT_S = {value:g} is invalid: must be a whole number of "
            "seconds in [2, 86400]"
        )
    return int(value)


def _agree(setup: DistributedSetup, timeout: float) -> None:
    """JoinFailed unless every process was started with the same process count: each
    publishes its own in the coordination service's key-value store and compares the
    others' (JAX joins processes whose counts differ, and the run then hangs or is
    silently wrong)."""
    from jax._src import distributed  # the coordination client JAX itself joined with

    client = distributed.global_state.client
    if client is None:  # pragma: no cover - initialize() has just joined
        return
    client.key_value_set(f"harwing/count/{setup.process_id}", str(setup.num_processes))
    for other in range(setup.num_processes):
        try:
            theirs = client.blocking_key_value_get(f"harwing/count/{other}", int(1000 * timeout))
        except Exception:  # noqa: BLE001 - a deadline or a vanished service, both "no answer"
            raise JoinFailed(
                f"distributed: process {other} did not answer within {timeout:g} s after the "
                "join; start every process with the same --coordinator and --num-processes "
                "and a distinct --process-id in [0, P - 1]"
            ) from None
        if int(theirs) != setup.num_processes:
            raise JoinFailed(
                f"distributed: this process was started with {setup.num_processes} processes "
                f"but process {other} with {theirs}; give every process the same "
                "--num-processes (HARWING_NUM_PROCESSES)"
            )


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
    timeout = join_timeout()
    heartbeat = heartbeat_timeout()
    try:
        # JAX's own deadline later than the caller's watchdog (edges/cli/app.py), whose
        # one line comes first; JAX's ends the process natively.
        jax.distributed.initialize(
            coordinator_address=setup.coordinator,
            num_processes=setup.num_processes,
            process_id=setup.process_id,
            initialization_timeout=int(timeout) + 60,
            heartbeat_timeout_seconds=heartbeat,
        )
    except Exception as e:  # noqa: BLE001 - jaxlib raises several types for one cause
        raise JoinFailed(
            f"distributed: could not join the run at {setup.coordinator} as process "
            f"{setup.process_id} of {setup.num_processes} "
            f"({shorten(str(e).splitlines()[0] if str(e) else type(e).__name__, 160)})"
        ) from None
    _agree(setup, timeout)
    return setup


def is_lead() -> bool:
    """This process is the one that prints and writes (process 0, or the only one)."""
    return jax.process_index() == 0
