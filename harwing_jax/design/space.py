"""The design variables an optimiser moves, their feasible set and the projection onto it.

Any subset of ``positions`` (m, each in [0, semispan]), ``viscous_size`` (N m s/rad, each
>= 0, their sum <= the budget) and ``lever_arm`` (m, in a box) may vary; everything else in
:class:`~harwing_jax.params.Parameters` stays as configured.

The feasible set is a box and one linear row, so it is given two ways: as rows C z <= d in
the scaled variables (:meth:`DesignSpace.constraints`, what the SQP's active-set QP and the
KKT test take), and as the Euclidean projection onto it (:meth:`DesignSpace.project`,
optax's :func:`~optax.projections.projection_box` and
:func:`~optax.projections.projection_simplex`, what projected Adam takes). Never a clip
inside the objective: a clip would zero the gradient of a variable at its bound and say
nothing.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float

from ..params import Parameters

__all__ = ["VARIABLES", "DesignSpace", "project_budget"]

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
    size_scale: Float[Array, ""] | None = None
    """N m s/rad: the typical size of one damper, what an optimiser's steps in the sizes
    are measured in; None: the budget shared evenly (10 N m s/rad without a budget)."""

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

    def bounds(self) -> tuple[Float[Array, " k"], Float[Array, " k"]]:
        """(lower, upper) of every variable: positions in [0, semispan], sizes in
        [0, inf) (the budget row bounds them together), the lever arm in its box."""
        lo, hi = [], []
        for name, s in self.slices().items():
            n = s.stop - s.start
            if name == "positions":
                lo.append(jnp.zeros((n,)))
                hi.append(jnp.full((n,), self.semispan))
            elif name == "viscous_size":
                lo.append(jnp.zeros((n,)))
                hi.append(jnp.full((n,), jnp.inf))
            else:
                lo.append(jnp.full((n,), self.lever_bounds[0]))
                hi.append(jnp.full((n,), self.lever_bounds[1]))
        return jnp.concatenate(lo), jnp.concatenate(hi)

    def constraints(self):
        """The feasible set as rows C z <= d in the scaled variables z = x / scales():
        an upper and a lower bound per variable, then the budget row (sum of the sizes
        over the budget <= 1). Returns (C (2k + 1, k), d (2k + 1,), present): a row
        that is not present (an infinite bound; the budget without sizes, or without a
        finite budget) constrains nothing."""
        s = self.scales()
        lo, hi = self.bounds()
        k = s.shape[0]
        eye = jnp.eye(k)
        sizes = jnp.zeros((k,), bool)
        if "viscous_size" in self.names:
            sizes = sizes.at[self.slices()["viscous_size"]].set(True)
        budget = jnp.where(jnp.isfinite(self.budget), self.budget, 1.0)
        row = jnp.where(sizes, s / budget, 0.0)
        C = jnp.concatenate([eye, -eye, row[None, :]])
        d = jnp.concatenate([hi / s, -lo / s, jnp.ones((1,))])
        has_row = jnp.any(sizes) & jnp.isfinite(self.budget)
        present = jnp.concatenate([jnp.isfinite(hi), jnp.isfinite(lo), has_row[None]])
        return C, jnp.where(present, d, jnp.inf), present

    def feasible(self, x: Float[Array, " k"], tol: float = 1e-12):
        """True where ``x`` keeps every bound and the budget to ``tol`` (relative)."""
        return jnp.max(jnp.abs(self.project(x) - x) / self.scales()) <= tol

    def scales(self) -> Float[Array, " k"]:
        """The typical size of each variable, which the optimiser's steps are measured in:
        the semispan for positions, ``size_scale`` (or the budget shared evenly) for sizes,
        the geometric centre of its box for the lever arm."""
        parts = []
        for name, s in self.slices().items():
            n = s.stop - s.start
            if name == "positions":
                parts.append(jnp.full((n,), self.semispan))
            elif name == "viscous_size":
                share = jnp.where(jnp.isfinite(self.budget), self.budget / self.n_dampers, 10.0)
                if self.size_scale is not None:
                    share = self.size_scale
                parts.append(jnp.full((n,), share))
            else:  # the box's geometric centre: the configured arm, as the service sets it
                parts.append(jnp.full((n,), jnp.sqrt(self.lever_bounds[0] * self.lever_bounds[1])))
        return jnp.concatenate(parts)
