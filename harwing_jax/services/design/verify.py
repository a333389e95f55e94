"""Every reported design verified as a user would check it: its objective by a cold, full
search (no warm start), its flutter speed by the flutter command's own analysis (or, for a
semi-active scheme, by the semi-active bisection of hard-law runs)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...control import NONLINEAR_NAMES
from ...design import DesignSpace, StartState
from ...params import Config
from ...status import Status
from ..api import flutter
from ..prepare import NumericalFailure
from ..timedomain import semi_active_flutter
from .report import DesignResult, StartResult

__all__ = ["design_config", "design_result", "host_design", "multipliers", "start_result"]


def host_design(cfg: Config, space: DesignSpace) -> np.ndarray:
    """The configured design as the vector ``space`` moves (host arrays: no JAX dispatch,
    which compiles a small program per operation in a fresh process)."""
    d = cfg.dampers
    parts = {
        "positions": np.asarray(d.positions, float),
        "viscous_size": np.asarray(d.viscous_size, float),
        "lever_arm": np.asarray([float(d.lever_arm)]),
    }
    return np.concatenate([parts[n] for n in space.slices()])


def design_config(cfg: Config, space: DesignSpace, x) -> Config:
    """``cfg`` with the design variables of x."""
    d = cfg.dampers
    x = np.asarray(x, float)
    parts = {k: x[s] for k, s in space.slices().items()}
    new = dataclasses.replace(
        d,
        positions=parts.get("positions", np.asarray(d.positions)),
        viscous_size=parts.get("viscous_size", np.asarray(d.viscous_size)),
        lever_arm=float(parts["lever_arm"][0]) if "lever_arm" in parts else d.lever_arm,
    )
    return dataclasses.replace(cfg, dampers=new)


def design_result(
    cfg: Config,
    space: DesignSpace,
    x,
    control: str,
    value,
    nonlinear: bool = True,
    flutter_point=None,
) -> DesignResult:
    """The design x verified: its flutter speed by the flutter command's own analysis, or
    for an MR scheme by the semi-active search of runs (half a minute a design, so only
    where ``nonlinear`` asks), and the cold objective ``value`` (None where undefined).
    ``flutter_point``: (speed m/s or None, reason) from a batched full search instead."""
    design_cfg = design_config(cfg, space, x)
    speed, reason = None, "not computed for every start (runs); see optimized"
    try:
        if flutter_point is not None:
            speed, reason = flutter_point
        elif control in NONLINEAR_NAMES:
            if nonlinear:
                rep = semi_active_flutter(design_cfg, control)
                speed, reason = rep.flutter_speed_m_s, rep.reason
        else:
            rep = flutter(design_cfg, control)
            speed, reason = rep.flutter_speed_m_s, rep.reason
    except NumericalFailure as e:
        speed, reason = None, str(e)
    d = design_cfg.dampers
    return DesignResult(
        damper_positions_m=np.asarray(d.positions, float).tolist(),
        viscous_size=np.asarray(d.viscous_size, float).tolist(),
        lever_arm_m=float(d.lever_arm),
        flutter_speed_m_s=speed,
        flutter_reason=reason,
        objective=None if value is None or not math.isfinite(value) else float(value),
    )


def _row_names(space: DesignSpace) -> list[str]:
    """The rows of :meth:`DesignSpace.constraints` in words."""
    keys = {"positions": "dampers.positions", "viscous_size": "dampers.viscous_size",
            "lever_arm": "dampers.lever_arm"}  # fmt: skip
    lows, highs = [], []
    lever = np.asarray(space.lever_bounds, float)
    box = {"positions": (0.0, float(space.semispan)), "viscous_size": (0.0, np.inf),
           "lever_arm": tuple(lever)}  # fmt: skip
    for name, s in space.slices().items():
        lo, hi = box[name]
        for j in range(s.start, s.stop):
            key = keys[name] if name == "lever_arm" else f"{keys[name]}[{j - s.start}]"
            highs.append(f"{key} <= {hi:.6g}")
            lows.append(f"{key} >= {lo:.6g}")
    names = highs + lows + ["sum of dampers.viscous_size <= budget"]
    return names


def multipliers(space: DesignSpace, states: StartState, j: int) -> dict:
    """The active constraints of start j's final design with their multipliers."""
    lam = np.asarray(states.multipliers[j], float)
    return {
        name: float(v)
        for name, v in zip(_row_names(space), lam, strict=True)
        if v > 0 and math.isfinite(v)
    }


def start_result(
    cfg, space, states: StartState, j: int, start, control, value, nonlinear, flutter_point=None
) -> StartResult:
    best = design_result(cfg, space, states.best_x[j], control, value, nonlinear, flutter_point)
    return StartResult(
        kind=start.kind,
        start=np.asarray(start.x).tolist(),
        best=best,
        steps=int(states.step[j]),
        evaluations=int(states.evaluations[j]),
        rejected_steps=int(states.rejected[j]),
        status=Status(int(states.status[j])),
        kkt_residual=float(states.kkt_residual[j]),
        multipliers=multipliers(space, states, j),
    )
