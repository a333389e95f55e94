"""The flutter point of a closed loop as a pure program: parameters, scheme and search in;
the critical point (speeds, frequency, statuses) out, differentiable in every float leaf.

Nothing here validates or converts: a caller that wants clear errors for bad input goes
through :mod:`harwing_jax.services`, which checks a configuration once and then calls these
programs. They are what an optimiser calls thousands of times, so each is jittable as it
stands (``jax.jit``, ``jax.vmap``, ``jax.lax.scan``, ``jax.grad``) and never returns to
Python in between.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import ArrayLike, Float, PyTree

from ..analysis import CriticalPoint, critical_point
from ..control import AbstractScheme, ClosedLoop, build_loop
from ..model import compact_lag
from ..params import Parameters
from ..status import Status, error_if
from .domain import field_names, first_violation

__all__ = [
    "SearchRange",
    "analyse",
    "as_arrays",
    "flutter_loop",
    "flutter_point",
    "flutter_value_and_grad",
    "invalid_field",
]


class SearchRange(eqx.Module):
    """Where a flutter search looks: a speed range and its grid of probes."""

    speed_min: Float[ArrayLike, ""]
    """m/s, > 0."""
    speed_max: Float[ArrayLike, ""]
    """m/s, > speed_min."""
    n_speeds: int = eqx.field(static=True, default=16)
    """Probes of the geometric grid (a setting: a new value compiles a new program)."""


def as_arrays(tree: PyTree) -> PyTree:
    """Every float leaf of ``tree`` a float64 array, tracers passed through.

    A configuration holds Python floats, which ``equinox.filter_jit`` would treat as static
    (one compile per value): as arrays, new values reuse the compiled program. NumPy arrays,
    because making thirty JAX arrays costs more than a flutter search."""
    return jtu.tree_map(
        lambda x: x if isinstance(x, jax.Array) else np.asarray(x, dtype=np.float64), tree
    )


def flutter_loop(parameters: Parameters, scheme: AbstractScheme) -> ClosedLoop:
    """The closed loop the flutter analyses solve: the plant with modal lag states where
    they apply (the same eigenvalues that can cross, from a much smaller matrix; see
    :mod:`harwing_jax.model.aeroelastic`), closed by ``scheme``."""
    return build_loop(parameters, scheme, compact_lag(parameters.model))


def flutter_point(
    parameters: Parameters, scheme: AbstractScheme, search: SearchRange, *, throw: bool = False
) -> CriticalPoint:
    """Flutter and divergence of ``parameters`` closed by ``scheme`` in ``search``.

    ``flutter_speed`` is differentiable in every float leaf of ``parameters`` (the implicit
    function theorem at the crossing; NaN with NaN gradient where none is found). Inputs
    outside the programs' domain (:mod:`.domain`) give ``INVALID_INPUT`` and NaN speeds,
    per member under ``vmap``. With ``throw`` a numerical failure raises at run time;
    without it the statuses say so."""
    point = critical_point(
        flutter_loop(parameters, scheme), search.speed_min, search.speed_max, search.n_speeds
    )
    code = first_violation(parameters, search)
    bad = code >= 0
    invalid = jnp.asarray(Status.INVALID_INPUT)
    nan = jnp.asarray(jnp.nan)
    point = eqx.tree_at(
        lambda p: (
            p.flutter_speed,
            p.flutter_frequency,
            p.flutter_status,
            p.flutter_uncertainty,
            p.divergence_speed,
            p.divergence_status,
            p.invalid_field,
        ),
        point,
        (
            # times NaN, not replaced by it: the gradient is NaN too, as where nothing is found
            point.flutter_speed * jnp.where(bad, nan, 1.0),
            jnp.where(bad, nan, point.flutter_frequency),
            jnp.where(bad, invalid, point.flutter_status),
            jnp.where(bad, nan, point.flutter_uncertainty),
            jnp.where(bad, nan, point.divergence_speed),
            jnp.where(bad, invalid, point.divergence_status),
            code,
        ),
    )
    if throw:
        point = eqx.tree_at(
            lambda p: p.flutter_speed,
            point,
            error_if(point.flutter_speed, point.flutter_status),
        )
    return point


def invalid_field(parameters: Parameters, search: SearchRange, point: CriticalPoint) -> str | None:
    """On the host: the field whose rule ``point`` (from :func:`flutter_point` of these
    inputs) found broken, or None. Works for one member's point (index a batch first)."""
    code = int(np.asarray(point.invalid_field))
    return None if code < 0 else field_names(parameters, search)[code]


def flutter_value_and_grad(
    parameters: Parameters,
    scheme: AbstractScheme,
    search: SearchRange,
    wrt: Callable[[Parameters], PyTree] | None = None,
) -> tuple[CriticalPoint, PyTree]:
    """The critical point and d(flutter speed)/d(``wrt(parameters)``), from one search.

    ``wrt`` picks the sub-pytree to differentiate, e.g. ``lambda p: p.dampers`` for the
    design variables or ``lambda p: p.wing.torsion_stiffness`` for one leaf; ``None``
    differentiates every float leaf (a ``Parameters``-shaped gradient)."""
    if wrt is None:
        sub, rebuild = parameters, lambda s: s
    else:
        sub = wrt(parameters)

        def rebuild(s):
            return eqx.tree_at(wrt, parameters, s)

    def speed(s):
        cp = flutter_point(rebuild(s), scheme, search)
        return cp.flutter_speed, cp

    (_, cp), grad = eqx.filter_value_and_grad(speed, has_aux=True)(sub)
    return cp, grad


def analyse(
    parameters: Parameters, scheme: AbstractScheme, search: SearchRange, gradient: bool
) -> tuple[CriticalPoint, Parameters | None]:
    """The whole flutter command as one program: the critical point and, if ``gradient``,
    d(flutter speed)/d(parameters) (the search runs once for both)."""
    if not gradient:
        return flutter_point(parameters, scheme, search), None
    return flutter_value_and_grad(parameters, scheme, search)
