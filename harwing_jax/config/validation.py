"""Checking a Config: every field against its own rule, then the rules that join fields.

One call per entry point: :func:`validate` remembers the configurations it has passed (by
identity; Modules are immutable and their vectors read-only), so an entry point that hands a
checked Config to another does not check it twice.
"""

from __future__ import annotations

import weakref
from typing import Any

import jax
import numpy as np

from ..params import SPEED_HIGHEST, SPEED_LOWEST, Config  # the speed bounds re-exported
from ..rules import Real, require_x64
from .schema import Key, keys

__all__ = [
    "SPEED_HIGHEST",
    "SPEED_LOWEST",
    "check_speed_range",
    "check_values",
    "require_x64",
    "validate",
]


_SPEED = Real(ge=SPEED_LOWEST, le=SPEED_HIGHEST)

_passed: weakref.WeakValueDictionary[int, Config] = weakref.WeakValueDictionary()


def _fmt(value: Any) -> str:
    return repr(float(value)) if isinstance(value, float | np.floating) else repr(value)


def _check_field(k: Key, cfg: Config) -> Any:
    value = k.get(cfg)
    if k.name == "control.design_speed" and _is_nan(value):
        return None  # absent: the design is scheduled on the airspeed
    return k.rule.check(k.name, value, k.unit)


def _is_nan(value: Any) -> bool:
    try:
        return bool(np.isnan(np.asarray(value, dtype=np.float64)))
    except (TypeError, ValueError):
        return False


def _concrete(value: Any) -> float | None:
    return None if value is None else float(value)


def _check_model(model) -> None:
    if not model.typical_section:
        return
    needs = {"n_bending": (1,), "n_torsion": (1,), "n_aileron": (0, 1), "n_strips": (1,)}
    for field, allowed in needs.items():
        value = getattr(model, field)
        if value not in allowed:
            choice = " or ".join(map(str, allowed))
            raise ValueError(
                f"model.{field} = {value} is invalid: must be {choice} for a typical "
                "section (model.typical_section = true)"
            )


def _check_wing(cfg: Config) -> None:
    w, n_aileron = cfg.wing, cfg.model.n_aileron
    for name in ("inertia_aileron", "aileron_stiffness"):
        x = _concrete(getattr(w, name))
        if x is not None and n_aileron > 0 and not x > 0:
            raise ValueError(
                f"wing.{name} = {_fmt(x)} is invalid: must be > 0 when model.n_aileron > 0"
            )
    fields = "mass static_moment_pitch static_moment_aileron inertia_pitch inertia_aileron"
    values = [_concrete(getattr(w, k)) for k in (*fields.split(), "semichord")]
    a, c = _concrete(w.elastic_axis), _concrete(w.hinge)
    if any(v is None for v in (*values, a, c)):
        return
    m, s_a, s_b, i_a, i_b, b = values
    if n_aileron == 0:
        if not m * i_a > s_a**2:
            raise ValueError(
                f"wing.static_moment_pitch = {_fmt(s_a)} is invalid: the section mass matrix "
                f"is not positive definite; need static_moment_pitch^2 < mass * inertia_pitch "
                f"(= {_fmt(m * i_a)}) (kg m/m)"
            )
        return
    coupling = i_b + b * (c - a) * s_b
    ms = np.array([[m, s_a, s_b], [s_a, i_a, coupling], [s_b, coupling, i_b]])
    smallest = float(np.linalg.eigvalsh(ms)[0])
    if not smallest > 0:
        raise ValueError(
            "wing.static_moment_pitch, wing.static_moment_aileron, wing.inertia_pitch, "
            "wing.inertia_aileron: the section mass matrix [[m, S_a, S_b], [S_a, I_a, "
            "I_b + b(c-a)S_b], [S_b, I_b + b(c-a)S_b, I_b]] is not positive definite "
            f"(smallest eigenvalue {smallest:.6g}); reduce the static moments or raise the "
            "inertias"
        )


def _check_dampers(cfg: Config) -> None:
    positions, sizes = cfg.dampers.positions, cfg.dampers.viscous_size
    span = _concrete(cfg.wing.semispan)
    if span is not None:
        for i, y in enumerate(np.asarray(positions, dtype=np.float64)):
            if not 0 <= y <= span:
                raise ValueError(
                    f"dampers.positions[{i}] = {_fmt(float(y))} is invalid: must lie in "
                    f"[0, {_fmt(span)}] m (the semispan)"
                )
    n_pos, n_size = np.shape(positions)[0], np.shape(sizes)[0]
    if n_size != n_pos:
        raise ValueError(
            f"dampers.viscous_size is invalid: has {n_size} values but dampers.positions has "
            f"{n_pos}; give one per damper or a single number"
        )


def check_speed_range(lo: Any, hi: Any) -> tuple[float, float]:
    """A flutter search range (m/s), checked as ``flutter.speed_min/speed_max``: both in
    [SPEED_LOWEST, SPEED_HIGHEST] = [1e-6, 1e6] m/s, ``speed_max > speed_min``."""
    _SPEED.check("flutter.speed_min", lo, "m/s")
    _SPEED.check("flutter.speed_max", hi, "m/s")
    lo, hi = float(lo), float(hi)
    if not hi > lo:
        raise ValueError(
            f"flutter.speed_max = {_fmt(hi)} is invalid: must be > flutter.speed_min = "
            f"{_fmt(lo)} (m/s)"
        )
    return lo, hi


def _require_concrete(cfg: Config) -> None:
    try:
        for x in jax.tree_util.tree_leaves(cfg):
            np.asarray(x)
    except jax.errors.JAXTypeError as e:  # a tracer: no value to check
        raise TypeError(
            "config: validate checks concrete configurations on the host, but this one holds "
            "traced values; validate before jax.jit, grad or vmap, and transform the pure "
            "programs (harwing_jax.programs), which are validation-free"
        ) from e


def validate(cfg: Config) -> Config:
    """Check every value of ``cfg`` once, in plain Python, before any jitted physics runs.

    Raises ValueError with a one-line message that starts with the offending ``section.key``
    and says what is allowed; returns ``cfg`` unchanged when it is valid. Also requires
    float64. Validation is host-side: a configuration whose values are traced (inside
    ``jax.jit``, ``grad`` or ``vmap``) is refused with a TypeError; validate first, then
    transform the programs, which are validation-free.
    """
    require_x64()
    if not isinstance(cfg, Config):
        raise ValueError(f"config: expected a harwing_jax Config, got {type(cfg).__name__}")
    if _passed.get(id(cfg)) is cfg:
        return cfg
    _require_concrete(cfg)
    value = _value_key(cfg)
    if value in _passed_values:
        _passed[id(cfg)] = cfg
        return cfg
    for k in keys():
        _check_field(k, cfg)
    _check_model(cfg.model)
    _check_wing(cfg)
    _check_dampers(cfg)
    check_speed_range(cfg.flutter.speed_min, cfg.flutter.speed_max)
    _passed[id(cfg)] = cfg
    _passed_values[value] = None
    while len(_passed_values) > _VALUES_KEPT:
        _passed_values.pop(next(iter(_passed_values)))
    return cfg


_passed_values: dict[tuple, None] = {}
"""Values of configurations that passed (the oldest dropped beyond _VALUES_KEPT): an equal
configuration built anew (loaded again, or a study's member) is not checked again."""
_VALUES_KEPT = 4096


def _value_key(cfg: Config) -> tuple:
    """Everything validation reads of ``cfg``, hashable: its structure (static settings
    included) and every leaf's bytes, shape and dtype (about 30 microseconds)."""
    leaves, treedef = jax.tree_util.tree_flatten(cfg)
    values = []
    for x in leaves:
        a = np.asarray(x)
        values.append((a.dtype.str, a.shape, a.tobytes()))
    return treedef, tuple(values)


CROSS_CHECKED = ("wing", "model")
"""Sections whose keys the checks of :func:`validate` also read together (the section mass
matrix, the aileron's terms): a study varying one of them validates every member whole."""


def check_values(cfg: Config, name: str, values) -> None:
    """Every value of the float key ``name`` (``section.key`` or ``section.key[i]``) checked
    as ``cfg``'s own (``cfg`` valid): the key's rule, and for a damper position the
    semispan. With a key outside :data:`CROSS_CHECKED` this is the whole of :func:`validate`
    for ``cfg`` with the key at any one of the values, at a few microseconds a value."""
    from .schema import parse_name

    k, index = parse_name(name)
    if k.section in CROSS_CHECKED:
        raise ValueError(f"{name}: check members of a {k.section}.* study with validate")
    base = np.array(k.get(cfg), dtype=np.float64) if index is not None else None
    span = float(cfg.wing.semispan)
    for value in np.asarray(values, dtype=np.float64).reshape(-1):
        if base is None:
            full = float(value)
        else:
            full = base.copy()
            full[index] = value
        if k.name == "control.design_speed" and _is_nan(full):
            continue
        k.rule.check(k.name, full, k.unit)
        if k.name == "dampers.positions" and not 0 <= value <= span:
            raise ValueError(
                f"dampers.positions[{index}] = {_fmt(float(value))} is invalid: must lie in "
                f"[0, {_fmt(span)}] m (the semispan)"
            )
