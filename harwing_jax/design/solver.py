"""What a design solver is: its settings, the state every start carries, and the interface
(:class:`AbstractSolver`) that :class:`~.sqp.SQP` and :class:`~.adam.ProjectedAdam` implement
and the driver in :mod:`.optimize` runs."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from ..status import Status
from .objectives import Evaluation
from .problem import Problem

__all__ = [
    "NO_HINT",
    "AbstractSolver",
    "History",
    "OptimizerSettings",
    "Proposal",
    "StartState",
]


class OptimizerSettings(eqx.Module):
    """How the optimiser steps and when it stops."""

    method: str = eqx.field(static=True, default="sqp")
    """"sqp" (active-set SQP with BFGS) or "adam" (projected Adam)."""
    steps: int = eqx.field(static=True, default=100)
    """Most steps per start."""
    gtol: float = eqx.field(static=True, default=1e-6)
    """KKT residual (:func:`~.problem.kkt`) at which a start has converged."""
    xtol: float = eqx.field(static=True, default=1e-12)
    """SQP: a step shorter than this (scaled variables) stops the start."""
    backtracks: int = eqx.field(static=True, default=10)
    """SQP: most objective evaluations of one line search (the step halves after each)."""
    armijo: float = eqx.field(static=True, default=1e-4)
    """SQP: the sufficient-decrease constant of the line search."""
    first_step: float = eqx.field(static=True, default=0.2)
    """SQP: the length, in scaled variables, of the first (steepest-descent) step."""
    learning_rate: float = eqx.field(static=True, default=0.05)
    """Adam's first step, as a fraction of each variable's scale."""
    final_rate: float = eqx.field(static=True, default=0.05)
    """Adam: the learning rate after ``steps``, as a fraction of the first."""
    ftol: float = eqx.field(static=True, default=1e-6)
    """Adam: relative improvement of the best objective over ``patience`` steps that stops."""
    patience: int = eqx.field(static=True, default=25)


class History(eqx.Module):
    """Per step of one start (row 0: the start; rows after the last step: NaN)."""

    objective: Float[Array, " n"]
    kkt_residual: Float[Array, " n"]
    variables: Float[Array, "n k"]
    flutter_speed: Float[Array, " n"]
    """m/s where the objective finds it (NaN otherwise)."""
    accepted: Bool[Array, " n"]


class StartState(eqx.Module):
    """Where one start stands."""

    x: Float[Array, " k"]
    evaluation: Evaluation
    grad: Float[Array, " k"]
    """d(objective value)/dx at x."""
    kkt_residual: Float[Array, ""]
    multipliers: Float[Array, " m"]
    """Of the rows of :meth:`~.space.DesignSpace.constraints`, in their own units."""
    step: Int[Array, ""]
    evaluations: Int[Array, ""]
    """Objective evaluations (value and gradient) so far, line searches included."""
    rejected: Int[Array, ""]
    """Steps whose trial design was not taken."""
    done: Bool[Array, ""]
    status: Int[Array, ""]
    """A :class:`Status`: why the start stopped (meaningless while running)."""
    best_x: Float[Array, " k"]
    best: Evaluation
    """The best evaluation so far (in the objective's sense), at ``best_x``."""
    best_grad: Float[Array, " k"]
    inner: PyTree
    """The solver's own state."""
    history: History


class AbstractSolver(eqx.Module):
    """One optimiser: its own state, and a step that proposes the next design."""

    kkt_stops: ClassVar[bool] = True
    """Whether the driver ends a start at a first-order point (else the solver's step
    says when, having checked what the first-order test cannot see)."""

    def init(self, problem: Problem, settings: OptimizerSettings, s: StartState) -> PyTree:
        raise NotImplementedError

    def step(self, problem: Problem, settings: OptimizerSettings, s: StartState):
        """(proposal, inner state, evaluations used, stop) from ``s``: ``stop`` a Status
        (or -1) that ends the start whatever the proposal."""
        raise NotImplementedError

    def inner_like(self, settings: OptimizerSettings, k: int) -> PyTree:
        """A pytree with the structure of :meth:`init`'s (leaves unread), built without
        tracing: what calling an exported program needs to rebuild its result."""
        raise NotImplementedError


class Proposal(eqx.Module):
    """A trial design a solver evaluated, and whether it is taken."""

    x: Float[Array, " k"]
    evaluation: Evaluation
    grad: Float[Array, " k"]
    accepted: Bool[Array, ""]


NO_HINT = Evaluation(
    value=np.full((), np.nan),
    status=np.asarray(int(Status.NO_OBJECTIVE), np.int64),
    flutter_speed=np.full((), np.nan),
    flutter_frequency=np.full((), np.nan),
)
"""An evaluation that warm-starts nothing: :meth:`Problem.evaluate` from it is a full,
cold evaluation."""
