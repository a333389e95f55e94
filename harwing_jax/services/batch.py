"""Flutter of many configurations at once: parameter studies and batched gradients.

The members share one compiled program: their parameters are stacked along a leading axis,
the search allocates no eigenvector buffers, and the per-call overhead of a Python loop
(validation, dispatch) is paid once. On one device the members are vmapped, CHUNK at a
time; split over several devices (:mod:`.sharding`), every device maps over its share one
member at a time (``jax.lax.map``): jaxlib 0.10 spreads a batched LAPACK call over XLA's
CPU thread pool and waits for it there, so batched calls of two devices at once deadlock a
pool with two threads, while unbatched calls never wait on it. Every member gets its own
status; a numerical failure of one is reported in its ``reason`` and does not stop the
others.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.tree_util as jtu
import numpy as np

from .. import programs
from ..config import check_values, flat_float_keys, parse_name, validate
from ..config.validation import CROSS_CHECKED
from ..model import compact_lag
from ..params import Config
from ..rules import Real, Reals, float_vector
from ..status import Status
from .prepare import check_devices, host_only, resolve_scheme, resolve_search, state_count
from .resources import check_memory
from .sharding import over_members

__all__ = ["BatchReport", "MAX_GRID", "flutter_batch", "grid", "vary", "with_value"]


@dataclasses.dataclass(frozen=True)
class BatchReport:
    """Per-member results of a batch, as lists in member order."""

    control: str
    flutter_speed_m_s: list
    flutter_frequency_hz: list
    divergence_speed_m_s: list
    found: list
    reason: list
    gradient: dict | None = None
    """``section.key`` -> list of d(flutter speed)/d(key), when asked for."""

    def to_dict(self) -> dict:
        out = {
            "control": self.control,
            "flutter_speed_m_s": self.flutter_speed_m_s,
            "flutter_frequency_hz": self.flutter_frequency_hz,
            "divergence_speed_m_s": self.divergence_speed_m_s,
            "found": self.found,
            "reason": self.reason,
        }
        if self.gradient is not None:
            out["gradient"] = self.gradient
        return out


def _members(stacked, shared):
    scheme, search, gradient, vmapped = shared

    def one(p):
        return programs.analyse(p, scheme, search, gradient)

    return jax.vmap(one)(stacked) if vmapped else jax.lax.map(one, stacked)


CHUNK = 256
"""Members per device and call of a long batch: progress is reported between calls, and
every call but the last has this one shape (the last is padded to it), so one program
serves all."""


VMAP_BYTES = 2**28
"""Bytes of state matrices a vmapped call may hold at once (eight n x n complex
temporaries a member): large models vmap fewer members a call."""


def vmapped_chunk(n_states: int) -> int:
    """Members per vmapped call for systems of ``n_states`` states: CHUNK (256) for the
    default wing's 16, 4 for the strip form of 320 strips (648)."""
    return max(1, min(CHUNK, VMAP_BYTES // (8 * 16 * n_states**2)))


def _in_chunks(stacked, n: int, shared, devices: int, progress, chunk: int | None = None):
    per_call = (CHUNK if chunk is None else chunk) * devices * jax.process_count()
    if n <= per_call:
        return over_members(_members, stacked, shared, devices=devices)
    parts = []
    for start in range(0, n, per_call):
        stop = min(start + per_call, n)
        index = np.minimum(np.arange(start, start + per_call), n - 1)  # pad with the last
        chunk = jtu.tree_map(lambda x: x[index], stacked)
        out = over_members(_members, chunk, shared, devices=devices)
        parts.append(jtu.tree_map(lambda x: x[: stop - start], out))
        if progress:
            progress(f"batch: {stop} of {n} members done")
    return jtu.tree_map(lambda *xs: np.concatenate(xs), *parts)


@host_only
def flutter_batch(
    configs: Sequence[Config],
    control="none",
    *,
    gradient: bool = False,
    speed_min=None,
    speed_max=None,
    progress=None,
    devices: int = 1,
) -> BatchReport:
    """Flutter and divergence of every configuration in ``configs`` (and, with
    ``gradient``, d(flutter speed)/d(key) for every float key of wing, air and dampers).

    The configurations must share their discretisation and search settings (the shapes of
    the compiled program); their parameters may all differ. The members are split over
    ``devices`` devices of this process (and of every process of a distributed run,
    :mod:`.sharding`); a batch of more than CHUNK members per device runs CHUNK per device
    at a time, and ``progress(message)``, if given, hears of each call."""
    if isinstance(configs, Config) or not isinstance(configs, Sequence) or not configs:
        raise ValueError("configs: expected a non-empty list of Configs")
    devices = check_devices(devices)
    first = configs[0]
    scheme = resolve_scheme(first, control)
    search = resolve_search(first, speed_min, speed_max)
    tree = jtu.tree_structure(first.parameters)
    for i, cfg in enumerate(configs):
        validate(cfg)
        scheme.check(cfg.parameters)
        if jtu.tree_structure(cfg.parameters) != tree or cfg.flutter != first.flutter:
            raise ValueError(
                f"configs: member {i} differs from member 0 in its model, damper count or "
                "search settings; a batch shares those"
            )
    stacked = jtu.tree_map(
        lambda *xs: np.stack([np.asarray(x, dtype=float) for x in xs]),
        *[cfg.parameters for cfg in configs],
    )
    return _run(first, stacked, len(configs), scheme, search, gradient, progress, devices)


def _run(first, stacked, n, scheme, search, gradient, progress, devices) -> BatchReport:
    """The batch of ``n`` members ``stacked`` (validated, shaped like ``first``), reported."""
    check_memory(
        state_count(first, scheme, compact_lag(first.model)),
        probes=n,
        what=f"a batch of {n}",
        eigenvalues_only=True,
        count="configs",
    )
    # On the CPU the members are mapped, one at a time: since a probe is one eigen-solve
    # with eigenvectors, vmapping them (each solve one batched LAPACK call for all) is
    # slower, measured on 2 cores: 256 configurations 0.27 s mapped against 0.28 s
    # vmapped, 64 random designs with gradients 0.136 s against 0.155 s (a loop of calls
    # 0.149 s). Mapping also keeps batched LAPACK calls out of XLA's CPU thread pool,
    # where two devices' calls at once deadlock (see harwing_jax/analysis/spectrum.py).
    # GPUs vmap.
    vmapped = jax.default_backend() != "cpu"
    shared = (scheme, search, gradient, vmapped)
    states = state_count(first, scheme, compact_lag(first.model))
    chunk = vmapped_chunk(states) if vmapped else None
    cps, grads = _in_chunks(stacked, n, shared, devices, progress, chunk)
    f_status = [Status(int(x)) for x in cps.flutter_status]
    d_status = [Status(int(x)) for x in cps.divergence_status]
    found = [st == Status.FOUND for st in f_status]

    def listed(values, keep):
        return [float(v) if k else None for v, k in zip(values, keep, strict=True)]

    gradient_lists = None
    if gradient:
        gradient_lists = {
            key: listed(_member_values(grads, key), found) for key in flat_float_keys(first)
        }
    return BatchReport(
        control=scheme.name,
        flutter_speed_m_s=listed(cps.flutter_speed, found),
        flutter_frequency_hz=listed(np.asarray(cps.flutter_frequency) / (2 * math.pi), found),
        divergence_speed_m_s=listed(cps.divergence_speed, [st == Status.FOUND for st in d_status]),
        found=found,
        reason=[st.message for st in f_status],
        gradient=gradient_lists,
    )


def _member_values(stacked, name: str) -> np.ndarray:
    """The values of ``name`` (``section.key`` or ``section.key[i]``) of each member of a
    stacked pytree: an index counts within a member, after the leading batch axis."""
    key, index = parse_name(name)
    values = np.asarray(key.get(stacked))
    if index is not None:
        values = values[:, index]
    return values.reshape(-1)


@host_only
def with_value(cfg: Config, name: str, value: float) -> Config:
    """``cfg`` with the float key ``name`` (``section.key`` or ``section.key[i]``) set."""
    if not isinstance(name, str):
        raise ValueError(f"name: expected a 'section.key' string, got {name!r}")
    key, i = parse_name(name)
    if key.static or not isinstance(key.rule, Real | Reals):
        raise ValueError(f"{name}: not a float parameter; a study varies a float key")
    section = getattr(cfg, key.section)
    if isinstance(key.rule, Reals):
        if i is None:
            raise ValueError(f"{name}: {key.name} is a list; name one element, {key.name}[i]")
        vector = np.array(getattr(section, key.field), dtype=float)
        if i >= vector.shape[0]:
            raise ValueError(
                f"{name}: index out of range; {key.name} has {vector.shape[0]} values"
            )
        vector[i] = value
        value = vector
    elif i is not None:
        raise ValueError(f"{name}: {key.name} is a single number, not a list")
    return dataclasses.replace(
        cfg, **{key.section: dataclasses.replace(section, **{key.field: value})}
    )


@host_only
def vary(
    cfg: Config,
    name: str,
    values,
    control="none",
    *,
    gradient: bool = False,
    speed_min=None,
    speed_max=None,
    progress=None,
    devices: int = 1,
) -> BatchReport:
    """A parameter study: the flutter of ``cfg`` with the float key ``name`` at each value
    (every value is validated as the key's own)."""
    return grid(
        cfg,
        {name: values},
        control,
        gradient=gradient,
        speed_min=speed_min,
        speed_max=speed_max,
        progress=progress,
        devices=devices,
    )


MAX_GRID = 2**20
"""Most members of one grid (the configurations are built on the host, a few kB each)."""


@host_only
def grid(
    cfg: Config,
    axes: dict,
    control="none",
    *,
    gradient: bool = False,
    speed_min=None,
    speed_max=None,
    progress=None,
    devices: int = 1,
) -> BatchReport:
    """A design grid: the flutter of ``cfg`` at every combination of the values of
    ``axes`` (``{"section.key": values}``, the first key varying slowest), members in that
    order (C order of the grid's shape)."""
    if not isinstance(axes, dict) or not axes:
        raise ValueError("axes: expected a non-empty {'section.key': values} dict")
    names = list(axes)
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"name: expected a 'section.key' string, got {name!r}")
    columns = [
        float_vector("values" if len(names) == 1 else f"values of {name}", axes[name])
        for name in names
    ]
    size = math.prod(len(c) for c in columns)
    if size > MAX_GRID:
        raise ValueError(f"axes: {size} members is too many; at most {MAX_GRID} in one grid")
    mesh = np.meshgrid(*columns, indexing="ij")
    points = np.stack([m.reshape(-1) for m in mesh], axis=1)
    if any(parse_name(name)[0].section in CROSS_CHECKED for name in names):
        # Keys the section checks read together: every member validated whole.
        configs = []
        for point in points:
            member = cfg
            for name, value in zip(names, point, strict=True):
                member = with_value(member, name, float(value))
            configs.append(member)
    else:
        # Validated once for the base and once a value (the keys' own rules, which are
        # all that validation reads of them), the members stacked straight from the base:
        # a Config a member costs about 2 ms on the host, as much as its flutter search.
        devices = check_devices(devices)
        validate(cfg)
        for name, column in zip(names, columns, strict=True):
            with_value(cfg, name, float(column[0]))  # the name's shape (a list needs [i])
            check_values(cfg, name, column)
        scheme = resolve_scheme(cfg, control)
        search = resolve_search(cfg, speed_min, speed_max)
        stacked = jtu.tree_map(
            lambda x: np.repeat(np.asarray(x, dtype=float)[None], size, axis=0), cfg.parameters
        )
        for name, column in zip(names, points.T, strict=True):
            key, index = parse_name(name)
            leaf = key.get(stacked)
            if index is None:
                leaf[:] = column
            else:
                leaf[:, index] = column
        return _run(cfg, stacked, size, scheme, search, gradient, progress, devices)
    return flutter_batch(
        configs,
        control,
        gradient=gradient,
        speed_min=speed_min,
        speed_max=speed_max,
        progress=progress,
        devices=devices,
    )
