"""What an optimisation reports: typed results per design and per start, the history, and
the report as a whole, each with ``to_dict`` for JSON."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...status import Status

__all__ = ["NEGLIGIBLE_SIZE", "DesignResult", "OptimizeHistory", "OptimizeReport", "StartResult"]

NEGLIGIBLE_SIZE = 1e-3
"""A damper whose viscous size is below this fraction of the design's total is reported as
not needed (``damper_needed``) and not drawn: an optimiser that drives a size to its bound
of zero, or to within round-off of it, has removed that damper."""


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """One design, verified by a cold, full search."""

    damper_positions_m: list
    viscous_size: list
    lever_arm_m: float
    flutter_speed_m_s: float | None
    flutter_reason: str
    objective: float | None

    @property
    def damper_needed(self) -> list[bool]:
        sizes = np.asarray(self.viscous_size, float)
        total = float(np.sum(sizes))
        return [bool(total > 0 and c > NEGLIGIBLE_SIZE * total) for c in sizes]

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "damper_needed": self.damper_needed}


@dataclasses.dataclass(frozen=True)
class StartResult:
    """One local search: where it started, the best design it found (verified), and how it
    ended."""

    kind: str
    """``configured``, ``latin hypercube``, ``edge: ...`` or ``polish: ...``."""
    start: list
    """The start's variables, in the order of the request's variables."""
    best: DesignResult
    steps: int
    evaluations: int
    """Objective evaluations (value and gradient), line searches included."""
    rejected_steps: int
    status: Status
    """Why it stopped (CONVERGED: a KKT point)."""
    kkt_residual: float
    multipliers: dict
    """Active constraints and their multipliers, d(objective)/d(bound) in the objective's
    unit per unit of the bound (budget: per N m s/rad)."""

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "start": self.start,
            "best": self.best.to_dict(),
            "steps": self.steps,
            "evaluations": self.evaluations,
            "rejected_steps": self.rejected_steps,
            "status": self.status.name.lower(),
            "stopped": self.status.message,
            "kkt_residual": self.kkt_residual,
            "multipliers": self.multipliers,
        }


@dataclasses.dataclass(frozen=True)
class OptimizeHistory:
    """Arrays per start (start, step[, variable]); rows after a start's last step are NaN."""

    objective: np.ndarray
    kkt_residual: np.ndarray
    variables: np.ndarray
    flutter_speed: np.ndarray
    accepted: np.ndarray

    def arrays(self, prefix: str = "history_") -> dict:
        return {f"{prefix}{f.name}": getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclasses.dataclass(frozen=True)
class OptimizeReport:
    objective: str
    objective_unit: str
    maximise: bool
    control: str
    variables: tuple
    method: str
    budget: float | None
    target_speed_m_s: float | None
    speed_m_s: float | None
    initial: DesignResult
    optimized: DesignResult
    converged: bool
    """The winning start stopped at a KKT point."""
    steps: int
    evaluations: int
    """Objective evaluations of every start, line searches included."""
    starts: list[StartResult]
    history: OptimizeHistory
    notes: tuple[str, ...] = ()
    budget_trials: list | None = None
    """Problem (b): [budget, best flutter speed] of every trial budget, in order."""

    @property
    def winner(self) -> StartResult:
        return max(
            (s for s in self.starts if s.best.objective is not None),
            key=lambda s: s.best.objective * (1 if self.maximise else -1),
        )

    def to_dict(self) -> dict:
        out = {
            "objective": self.objective,
            "objective_unit": self.objective_unit,
            "maximise": self.maximise,
            "control": self.control,
            "variables": list(self.variables),
            "method": self.method,
            "budget": self.budget,
            "target_speed_m_s": self.target_speed_m_s,
            "speed_m_s": self.speed_m_s,
            "initial": self.initial.to_dict(),
            "optimized": self.optimized.to_dict(),
            "converged": self.converged,
            "steps": self.steps,
            "evaluations": self.evaluations,
            "starts": [s.to_dict() for s in self.starts],
            "notes": list(self.notes),
        }
        if self.budget_trials is not None:
            out["budget_trials"] = self.budget_trials
        return out
