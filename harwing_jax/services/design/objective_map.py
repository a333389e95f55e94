"""The objective of a design optimisation over the two damper positions, for the figure of
``harwing optimize --out`` with the optimiser's paths drawn on it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ... import programs
from ...design import OptimizerSettings, Problem
from ...design.registry import objective_named
from ...params import Config
from ...status import Status
from ..prepare import host_only, resolve_scheme, resolve_search
from .report import OptimizeReport
from .search import COLD, Program, space_of

__all__ = ["objective_map"]


@host_only
def objective_map(cfg: Config, report: OptimizeReport, n: int = 21):
    """The objective of ``report`` over an n x n grid of the two damper positions, the
    optimised total size shared evenly between the two dampers (so that both positions
    matter) and the other variables at the optimised design: (y1, y2, values (n, n),
    paths (starts, steps, 2))."""
    if cfg.dampers.n_dampers != 2 or "positions" not in report.variables:
        raise ValueError("objective_map: needs two dampers whose positions were optimised")
    opt = report.optimized
    total = float(np.sum(opt.viscous_size))
    d = dataclasses.replace(
        cfg.dampers,
        viscous_size=np.full(2, total / 2),
        lever_arm=float(opt.lever_arm_m),
    )
    at = dataclasses.replace(cfg, dampers=d)
    obj = objective_named(report.objective)
    scheme = resolve_scheme(at, report.control, linear=obj.needs_state_matrix)
    problem = Problem(
        obj.build(scheme, resolve_search(at), report.speed_m_s),
        space_of(at, ("positions",), math.inf),
        programs.as_arrays(at.parameters),
    )
    y = np.linspace(0.0, float(cfg.wing.semispan), n)
    grid = np.stack(np.meshgrid(y, y, indexing="ij"), axis=-1).reshape(-1, 2)
    ev = Program(problem, OptimizerSettings(), n, None).evaluate(COLD, grid)
    ok = np.asarray(ev.status) == Status.FOUND
    values = np.where(ok, np.asarray(ev.value), np.nan).reshape(n, n)
    sl = space_of(cfg, report.variables, math.inf).slices()["positions"]
    paths = report.history.variables[:, :, sl]
    return y, y, values, paths
