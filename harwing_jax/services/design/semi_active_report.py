"""What the semi-active design search reports: one layout's boundary as a map found it, and
the search's report, with ``to_dict`` for JSON."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["Boundary", "SemiActiveDesignReport", "layout_dict"]


@dataclasses.dataclass(frozen=True)
class Boundary:
    """One layout's boundary, as the map found it."""

    boundary_m_s: float | None
    outcome: str
    reason: str

    def rank(self, speeds: np.ndarray) -> float:
        """What the search compares: the boundary; the top of the grid where every run
        decays (a lower bound), its bottom where none decays at the lowest speed (an
        upper bound); -inf where the runs failed."""
        if self.boundary_m_s is not None:
            return float(self.boundary_m_s)
        if self.outcome == "stable everywhere":
            return float(speeds[-1])
        if self.outcome.startswith("unstable"):
            return float(speeds[0])
        return -math.inf

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class SemiActiveDesignReport:
    """What the semi-active design search found, and how."""

    control: str
    variables: tuple[str, ...]
    initial_size: dict
    speeds_m_s: list
    bounds: dict
    paper: dict
    """The configured layout: positions, lever arm, its boundary."""
    optimized: dict
    """The winning layout, its boundary from the map and from semi_active_flutter."""
    verified: bool
    """Whether the two agree to the bisection tolerance."""
    starts: list
    landscape: dict | None
    robustness: dict
    iterations: int
    layouts_evaluated: int
    runs: int
    wall_time_s: float
    notes: tuple[str, ...]

    @property
    def gain_m_s(self) -> float | None:
        a, b = self.optimized["boundary_m_s"], self.paper["boundary_m_s"]
        return None if a is None or b is None else a - b

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["objective"] = "semi-active-speed"
        out["objective_unit"] = "m/s"
        out["method"] = "pattern"
        out["boundary_gain_m_s"] = self.gain_m_s
        return out


def layout_dict(positions, lever, b: Boundary) -> dict:
    return {
        "damper_positions_m": [float(p) for p in positions],
        "lever_arm_m": float(lever),
        **b.to_dict(),
    }
