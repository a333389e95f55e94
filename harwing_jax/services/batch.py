"""Flutter of many configurations at once: parameter studies and batched gradients.

The members share one compiled program: their parameters are stacked along a leading axis
and mapped over one after another (``jax.lax.map``), so memory is that of one member
whatever their number, the search allocates no eigenvector buffers, and the per-call
overhead of a Python loop (validation, dispatch) is paid once. Members are not vmapped:
jaxlib 0.10 runs batched LAPACK kernels on the CPU intra-op pool, and two such calls in
flight at once (as a vmapped search issues) deadlock it on a two-core machine; one member at
a time issues one small LAPACK call at a time. Every member gets its own status; a
numerical failure of one is reported in its ``reason`` and does not stop the others.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from .. import programs
from ..config import flat_float_keys, parse_name, validate
from ..model import compact_lag
from ..params import Config
from ..rules import Real, Reals, float_vector
from ..status import Status
from .prepare import host_only, resolve_scheme, resolve_search, state_count
from .resources import check_memory

__all__ = ["BatchReport", "flutter_batch", "vary", "with_value"]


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


@eqx.filter_jit
def _batch(stacked, scheme, search, gradient: bool):
    return jax.lax.map(lambda p: programs.analyse(p, scheme, search, gradient), stacked)


CHUNK = 256
"""Members per call of a long batch: progress is reported between calls, and every call
but the last has this one shape (the last is padded to it), so one program serves all."""


def _in_chunks(stacked, n: int, scheme, search, gradient: bool, progress):
    if n <= CHUNK:
        return jax.device_get(_batch(stacked, scheme, search, gradient))
    parts = []
    for start in range(0, n, CHUNK):
        stop = min(start + CHUNK, n)
        index = np.minimum(np.arange(start, start + CHUNK), n - 1)  # pad with the last
        chunk = jtu.tree_map(lambda x: x[index], stacked)
        out = jax.device_get(_batch(chunk, scheme, search, gradient))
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
) -> BatchReport:
    """Flutter and divergence of every configuration in ``configs`` (and, with
    ``gradient``, d(flutter speed)/d(key) for every float key of wing, air and dampers).

    The configurations must share their discretisation and search settings (the shapes of
    the compiled program); their parameters may all differ. A batch of more than CHUNK
    members runs CHUNK at a time, and ``progress(message)``, if given, hears of each."""
    if isinstance(configs, Config) or not isinstance(configs, Sequence) or not configs:
        raise ValueError("configs: expected a non-empty list of Configs")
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
    check_memory(
        state_count(first, scheme, compact_lag(first.model)),
        probes=len(configs),
        what=f"a batch of {len(configs)}",
        eigenvalues_only=True,
        count="configs",
    )
    stacked = jtu.tree_map(
        lambda *xs: jnp.asarray(np.stack([np.asarray(x, dtype=float) for x in xs])),
        *[cfg.parameters for cfg in configs],
    )
    cps, grads = _in_chunks(stacked, len(configs), scheme, search, gradient, progress)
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
) -> BatchReport:
    """A parameter study: the flutter of ``cfg`` with the float key ``name`` at each value
    (every value is validated as the key's own)."""
    values = float_vector("values", values)
    configs = [with_value(cfg, name, float(v)) for v in values]
    return flutter_batch(
        configs,
        control,
        gradient=gradient,
        speed_min=speed_min,
        speed_max=speed_max,
        progress=progress,
    )
