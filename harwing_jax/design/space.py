"""The design variables an optimiser moves, their feasible set and the projection onto it.

Any subset of ``positions`` (m, each in [0, semispan]), ``viscous_size`` (N m s/rad, each
>= 0, their sum <= the budget) and ``lever_arm`` (m, in a box) may vary; everything else in
:class:`~harwing_jax.params.Parameters` stays as configured.

Constraints are kept by Euclidean projection after every step (projected gradient), not by
a clip inside the objective: a clip would zero the gradient of a variable at its bound and
say nothing, whereas a projected step keeps the gradient and stops only at the bound. The
projections are optax's (:func:`optax.projections.projection_box`,
:func:`~optax.projections.projection_simplex`), and the stopping test uses the norm of the
projected gradient, which is zero at a constrained optimum (a KKT point).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from ..params import Parameters

__all__ = ["VARIABLES", "DesignSpace", "project_budget", "spread_starts"]

VARIABLES = ("positions", "viscous_size", "lever_arm")
"""The names ``--variables`` accepts, in the order the vector stacks them."""


def project_budget(c: Float[Array, " n"], budget: Float[Array, ""]) -> Float[Array, " n"]:
    """The nearest point of {c >= 0, sum(c) <= budget}: the non-negative part where its
    sum is within the budget, else the projection onto the simplex sum(c) = budget (where
    the budget binds, the nearest point lies on that face)."""
    inside = jnp.maximum(c, 0.0)
    on_face = optax.projections.projection_simplex(c, budget)
    return jnp.where(jnp.sum(inside) <= budget, inside, on_face)


class DesignSpace(eqx.Module):
    """Which damper variables move, within what bounds. The design is a flat vector in the
    order of :data:`VARIABLES`, restricted to ``names``."""

    names: tuple[str, ...] = eqx.field(static=True)
    n_dampers: int = eqx.field(static=True)
    semispan: Float[Array, ""]
    """m: positions lie in [0, semispan]."""
    budget: Float[Array, ""]
    """N m s/rad: the largest total viscous size (inf: no budget)."""
    lever_bounds: Float[Array, " 2"]
    """m: the box of the lever arm."""
    has_budget: bool = eqx.field(static=True, default=True)
    """Whether ``budget`` is finite (a setting: it shapes the reparametrisation)."""

    def __check_init__(self):
        unknown = [n for n in self.names if n not in VARIABLES]
        if unknown or not self.names or len(set(self.names)) != len(self.names):
            raise ValueError(
                f"variables: {','.join(self.names) or '(none)'} is invalid: choose one or "
                f"more of {', '.join(VARIABLES)}, each once"
            )

    def slices(self) -> dict[str, slice]:
        out, at = {}, 0
        for name in VARIABLES:
            if name in self.names:
                size = 1 if name == "lever_arm" else self.n_dampers
                out[name] = slice(at, at + size)
                at += size
        return out

    def get(self, parameters: Parameters) -> Float[Array, " k"]:
        d = parameters.dampers
        parts = {
            "positions": jnp.asarray(d.positions, float),
            "viscous_size": jnp.asarray(d.viscous_size, float),
            "lever_arm": jnp.asarray(d.lever_arm, float).reshape(1),
        }
        return jnp.concatenate([parts[n] for n in VARIABLES if n in self.names])

    def split(self, x: Float[Array, " k"]) -> dict[str, Array]:
        return {name: x[s] for name, s in self.slices().items()}

    def set(self, parameters: Parameters, x: Float[Array, " k"]) -> Parameters:
        """``parameters`` with the design variables replaced by ``x``."""
        parts = self.split(x)
        d = parameters.dampers
        new = eqx.tree_at(
            lambda t: (t.positions, t.viscous_size, t.lever_arm),
            d,
            (
                parts.get("positions", jnp.asarray(d.positions, float)),
                parts.get("viscous_size", jnp.asarray(d.viscous_size, float)),
                parts["lever_arm"][0] if "lever_arm" in parts else jnp.asarray(d.lever_arm, float),
            ),
        )
        return eqx.tree_at(lambda p: p.dampers, parameters, new)

    def project(self, x: Float[Array, " k"]) -> Float[Array, " k"]:
        """The nearest feasible design (each block projected on its own set: the sets are a
        product, so this is the projection onto the whole)."""
        parts = self.split(x)
        out = []
        for name in VARIABLES:
            if name not in parts:
                continue
            v = parts[name]
            if name == "positions":
                v = optax.projections.projection_box(v, 0.0, self.semispan)
            elif name == "viscous_size":
                v = project_budget(v, self.budget)
            else:
                v = optax.projections.projection_box(v, self.lever_bounds[0], self.lever_bounds[1])
            out.append(v)
        return jnp.concatenate(out)

    # ----------------------------------------------------- smooth reparametrisation
    # For L-BFGS, whose line search needs a smooth unconstrained function: positions
    # y = l sin^2(u), the lever arm r = lo + (hi - lo) sin^2(u), and the sizes on the sphere,
    # c = B z_i^2 / sum(z^2) with one slack z (so sum(c) <= B, and a vertex of the set, one
    # damper taking the whole budget, lies at a finite z). Onto, smooth, no clip anywhere;
    # its stationary points (u at a bound, z_i = 0) are where a variable sits on its bound.

    def to_design(self, u: Float[Array, " m"]) -> Float[Array, " k"]:
        """The feasible design of the unconstrained vector u."""
        out, at = [], 0
        for name in VARIABLES:
            if name not in self.names:
                continue
            n = 1 if name == "lever_arm" else self.n_dampers
            if name == "viscous_size" and self.has_budget:
                z2 = u[at : at + n + 1] ** 2
                out.append(self.budget * z2[:n] / jnp.sum(z2))
                at += n + 1
                continue
            v = u[at : at + n]
            if name == "positions":
                out.append(self.semispan * jnp.sin(v) ** 2)
            elif name == "viscous_size":
                out.append(v**2)
            else:
                lo, hi = self.lever_bounds[0], self.lever_bounds[1]
                out.append(lo + (hi - lo) * jnp.sin(v) ** 2)
            at += n
        return jnp.concatenate(out)

    def from_design(self, x: Float[Array, " k"], nudge: float = 1e-3) -> Float[Array, " m"]:
        """An unconstrained vector of the (feasible) design x, moved ``nudge`` off the
        stationary points of the map (a variable exactly on its bound would never leave)."""
        parts = self.split(self.project(x))
        out = []
        for name in VARIABLES:
            if name not in parts:
                continue
            v = parts[name]
            if name == "positions":
                u = jnp.arcsin(jnp.sqrt(jnp.clip(v / self.semispan, 0.0, 1.0)))
            elif name == "viscous_size" and self.has_budget:
                share = jnp.concatenate([v, jnp.maximum(self.budget - jnp.sum(v), 0.0)[None]])
                u = jnp.sqrt(share / self.budget)
            elif name == "viscous_size":
                u = jnp.sqrt(v)
            else:
                lo, hi = self.lever_bounds[0], self.lever_bounds[1]
                u = jnp.arcsin(jnp.sqrt(jnp.clip((v - lo) / (hi - lo), 0.0, 1.0)))
            out.append(u + nudge)
        return jnp.concatenate(out)

    def feasible(self, x: Float[Array, " k"], tol: float = 1e-12):
        """True where ``x`` keeps every bound and the budget to ``tol`` (relative)."""
        return jnp.max(jnp.abs(self.project(x) - x) / self.scales()) <= tol

    def scales(self) -> Float[Array, " k"]:
        """The typical size of each variable, which the optimiser's steps are measured in:
        the semispan for positions, the budget shared evenly for sizes, the geometric
        centre of its box for the lever arm."""
        parts = []
        for name, s in self.slices().items():
            n = s.stop - s.start
            if name == "positions":
                parts.append(jnp.full((n,), self.semispan))
            elif name == "viscous_size":
                share = jnp.where(jnp.isfinite(self.budget), self.budget / self.n_dampers, 10.0)
                parts.append(jnp.full((n,), share))
            else:  # the box's geometric centre: the configured arm, as the service sets it
                parts.append(jnp.full((n,), jnp.sqrt(self.lever_bounds[0] * self.lever_bounds[1])))
        return jnp.concatenate(parts)


def spread_starts(space: DesignSpace, x0: np.ndarray, k: int, seed: int) -> np.ndarray:
    """The configured design, then k - 1 designs spread over the feasible set: positions
    stratified (a Latin hypercube, so that even a handful of starts covers the span),
    sizes on the budget's face split at random, the lever arm log-uniform in its box."""
    rng = np.random.default_rng(seed)
    parts = space.split(jnp.asarray(x0))
    rows = [np.asarray(x0, float)]
    if k == 1:
        return np.asarray(rows)
    m = k - 1
    strata = {
        name: (
            rng.permuted(np.tile(np.arange(m), (len(v), 1)), axis=1).T + rng.random((m, len(v)))
        )
        / m
        for name, v in parts.items()
    }
    for j in range(m):
        row = []
        for name, v in parts.items():
            u = strata[name][j]
            if name == "positions":
                row.append(u * float(space.semispan))
            elif name == "viscous_size":
                w = rng.dirichlet(np.ones(len(v)))
                row.append(w * float(space.budget))
            else:
                lo, hi = (float(b) for b in space.lever_bounds)
                row.append(lo * (hi / lo) ** u)
        rows.append(np.concatenate(row))
    return np.asarray(rows)
