"""A design problem: an objective, the variables it moves, and the rest of the parameters;
and what every optimiser measures on it: the minimised value, the scaled gradient and the
first-order optimality (KKT) residual with the constraints' multipliers."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..params import Parameters
from .objectives import AbstractObjective, Evaluation
from .qp import solve_qp
from .space import DesignSpace

__all__ = ["Problem", "kkt", "kkt_parts"]


class Problem(eqx.Module):
    """An objective of the damper design, the variables it moves, and the rest."""

    objective: AbstractObjective
    space: DesignSpace
    parameters: Parameters

    @property
    def sign(self) -> float:
        """+1 where the objective is minimised, -1 where it is maximised: ``sign * value``
        is what the optimisers minimise."""
        return -1.0 if self.objective.maximise else 1.0

    def size(self, value) -> Float[Array, ""]:
        """What relative tests measure changes against: max(|value|, the objective's floor)."""
        return jnp.maximum(jnp.abs(value), self.objective.floor)

    def cold(self, x: Float[Array, " k"]) -> Evaluation:
        """The objective at design x, afresh (a full search: what verifies a design)."""
        return self.objective(self.space.set(self.parameters, x))

    def evaluate(self, x: Float[Array, " k"], hint: Evaluation):
        """(evaluation, gradient of its value in x) at design x, warm-started from the
        evaluation ``hint`` of a nearby design."""

        def value(x):
            ev = self.objective.evaluate(self.space.set(self.parameters, x), hint)
            return ev.value, ev

        if self.objective.gradient_mode == "forward":
            grad, ev = jax.jacfwd(value, has_aux=True)(x)
        else:
            (_, ev), grad = jax.value_and_grad(value, has_aux=True)(x)
        return ev, grad


def kkt_parts(problem: Problem, x: Float[Array, " k"], grad: Float[Array, " k"], value):
    """(residual, multipliers, slacks) of :func:`kkt` with the multipliers and slacks of
    the rows C z <= d of the scaled variables (:meth:`DesignSpace.constraints`)."""
    space = problem.space
    s = space.scales()
    z = x / s
    g = problem.sign * grad * s
    C, d, present = space.constraints()
    slack = d - C @ z
    qp = solve_qp(jnp.eye(z.shape[0]), g, C, slack, present)
    return jnp.max(jnp.abs(qp.step)) / problem.size(value), qp.multipliers, slack


def kkt(problem: Problem, x: Float[Array, " k"], grad: Float[Array, " k"], value):
    """(residual, multipliers) of the first-order optimality conditions at the feasible
    design x with objective gradient ``grad``.

    In the scaled variables z = x / scales, the step p = P(z - g) - z to the projection of
    a unit gradient step (g the gradient of the minimised objective) is zero exactly at a
    KKT point; its largest component over max(|value|, floor) is the residual
    (dimensionless: the relative change of the objective per unit of scaled move). The
    projection is the QP min g^T p + |p|^2 / 2 subject to the constraints, whose
    multipliers, divided back into the constraints' own units, are the multipliers
    reported: d(objective)/d(bound), >= 0, zero off the active set (the rows of
    :meth:`DesignSpace.constraints`)."""
    residual, lam, _ = kkt_parts(problem, x, grad, value)
    space = problem.space
    s = space.scales()
    # A row of C z <= d is a constraint of x scaled by 1/s (bounds) or 1/budget (the
    # budget row): its multiplier in the constraint's own units is lambda over that scale.
    budget = jnp.where(jnp.isfinite(space.budget), space.budget, 1.0)
    return residual, lam / jnp.concatenate([s, s, budget[None]])
