"""The programs' domain: which parameters a flutter program can give a true answer for.

The configuration layer refuses a bad value with its own message before anything runs; a
program called directly (by a user's optimiser under ``jax.jit``, say) has no such layer, and
a damper at 100 m on a 4 m span or a negative stiffness would otherwise come back as an
answer. :func:`first_violation` reads the same rules the configuration layer reads (each
field's :class:`~harwing_jax.rules.Real` or :class:`~harwing_jax.rules.Reals`, the span
check of the damper stations, the mass matrix, the search range) as array comparisons, per
member under ``vmap``; the programs turn a violation into :attr:`Status.INVALID_INPUT` and
its index into a field name with :func:`field_names`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Int

from ..params import SPEED_HIGHEST, SPEED_LOWEST, Parameters
from ..rules import Real, Reals, rule_of

__all__ = ["field_names", "first_violation"]

_SECTIONS = ("wing", "air", "dampers", "mr", "control")
"""The parts of :class:`Parameters` with float leaves (``model`` holds settings only)."""


def _within(rule, x):
    x = jnp.asarray(x)
    ok = jnp.isfinite(x)
    for bound, test in (
        (getattr(rule, "gt", None), lambda b: x > b),
        (getattr(rule, "ge", None), lambda b: x >= b),
        (getattr(rule, "lt", None), lambda b: x < b),
        (getattr(rule, "le", None), lambda b: x <= b),
    ):
        if bound is not None:
            ok = ok & test(bound)
    if getattr(rule, "optional", False):  # stored as NaN where absent (a scheduled design)
        ok = ok | jnp.isnan(x)
    return jnp.all(ok)


def _checks(parameters: Parameters, search) -> list[tuple[str, Array]]:
    """(field, holds) for every rule, in a fixed order (the index is the field's code)."""
    out = []
    for section in _SECTIONS:
        module = getattr(parameters, section)
        for field in dataclasses.fields(module):
            rule = rule_of(field)
            if isinstance(rule, Real | Reals) and eqx.is_array_like(getattr(module, field.name)):
                out.append((f"{section}.{field.name}", _within(rule, getattr(module, field.name))))
    w, d = parameters.wing, parameters.dampers
    out.append(
        (
            "dampers.positions (within [0, wing.semispan])",
            jnp.all((d.positions >= 0) & (d.positions <= w.semispan)),
        )
    )
    if parameters.model.n_aileron > 0:
        for name in ("inertia_aileron", "aileron_stiffness"):
            out.append((f"wing.{name} (> 0 with an aileron)", getattr(w, name) > 0))
    out.append(("wing mass matrix (positive definite)", _mass_matrix_definite(parameters)))
    lo, hi = jnp.asarray(search.speed_min), jnp.asarray(search.speed_max)
    out.append(
        (
            f"search range (finite, {SPEED_LOWEST:g} <= speed_min < speed_max <= "
            f"{SPEED_HIGHEST:g} m/s)",
            jnp.isfinite(lo) & jnp.isfinite(hi) & (lo >= SPEED_LOWEST) & (hi > lo)
            & (hi <= SPEED_HIGHEST),
        )
    )  # fmt: skip
    return out


def _mass_matrix_definite(parameters: Parameters):
    """The section mass matrix positive definite (Sylvester's leading minors), as
    :func:`harwing_jax.config.validate` requires."""
    w = parameters.wing
    m, s_a, i_a = w.mass, w.static_moment_pitch, w.inertia_pitch
    two = m * i_a - s_a**2
    if parameters.model.n_aileron == 0:
        return (m > 0) & (two > 0)
    s_b, i_b = w.static_moment_aileron, w.inertia_aileron
    k = i_b + w.semichord * (w.hinge - w.elastic_axis) * s_b
    M = jnp.array([[m, s_a, s_b], [s_a, i_a, k], [s_b, k, i_b]])
    return (m > 0) & (two > 0) & (jnp.linalg.det(M) > 0)


def first_violation(parameters: Parameters, search) -> Int[Array, ""]:
    """The index (into :func:`field_names`) of the first rule ``parameters`` or ``search``
    break, or -1 if none does. Jittable; about thirty scalar comparisons."""
    holds = jnp.stack([ok for _, ok in _checks(parameters, search)])
    return jnp.where(jnp.all(holds), -1, jnp.argmin(holds))


def field_names(parameters: Parameters, search) -> tuple[str, ...]:
    """The fields :func:`first_violation` indexes, for ``parameters`` of this structure."""
    return tuple(name for name, _ in _checks(parameters, search))
