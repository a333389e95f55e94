"""What a design optimisation request may ask, checked before any work: the objective and
its control, the variables, the budget, and the starts and steps."""

from __future__ import annotations

import math

import numpy as np

from ..design import VARIABLES
from ..params import Config

__all__ = [
    "LINEAR_CONTROLS",
    "MAX_STARTS",
    "MAX_STEPS",
    "OBJECTIVES",
    "check_budget",
    "check_request",
    "parse_variables",
]

OBJECTIVES = ("flutter-speed", "margin", "energy", "time-energy")
"""The names ``--objective`` accepts."""

LINEAR_CONTROLS = ("passive",)
"""Schemes the linear objectives optimise: the viscous dampers' sizes enter only there."""

MAX_STARTS = 64
MAX_STEPS = 10000


def parse_variables(text) -> tuple[str, ...]:
    """``"positions,viscous_size"`` (or a sequence of names) as a tuple of names."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else list(text)
    bad = [n for n in names if n not in VARIABLES]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(
            f"variables: {','.join(names) or '(none)'} is invalid: a comma-separated list of "
            f"{', '.join(VARIABLES)}, each once"
        )
    return tuple(n for n in VARIABLES if n in names)


def check_request(cfg: Config, objective, variables, control, starts, steps):
    if objective not in OBJECTIVES:
        raise ValueError(f"objective: {objective!r} is unknown; allowed: {', '.join(OBJECTIVES)}")
    n = cfg.dampers.n_dampers
    if n == 0:
        raise ValueError("dampers.positions: the configuration has no dampers to optimise")
    if "positions" in variables and cfg.model.n_aileron < 2:
        raise ValueError(
            f"variables: positions cannot change anything with model.n_aileron = "
            f"{cfg.model.n_aileron}: every damper station sees the same aileron motion (or "
            "none); set model.n_aileron >= 2 or leave positions out"
        )
    if objective == "time-energy":
        if control != "clipped":
            raise ValueError("control: the time-energy objective runs the MR dampers: clipped")
        if "viscous_size" in variables:
            raise ValueError(
                "variables: viscous_size does not enter the MR loop of time-energy; choose "
                "positions and/or lever_arm"
            )
    else:
        if control not in LINEAR_CONTROLS:
            raise ValueError(
                f"control: the {objective} objective optimises the viscous dampers: "
                f"{', '.join(LINEAR_CONTROLS)} (got {control!r})"
            )
        if "lever_arm" in variables:
            raise ValueError(
                "variables: lever_arm acts only on the MR dampers (objective time-energy)"
            )
    for name, value, hi in (("starts", starts, MAX_STARTS), ("steps", steps, MAX_STEPS)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | np.integer)
            or not (1 <= value <= hi)
        ):
            raise ValueError(f"{name} = {value!r} is invalid: an integer in [1, {hi}]")


def check_budget(budget) -> float:
    try:
        b = float(budget)
    except (TypeError, ValueError):
        raise ValueError(f"budget = {budget!r} is invalid: a number > 0 (N m s/rad)") from None
    if not (math.isfinite(b) and b > 0):
        raise ValueError(f"budget = {budget!r} is invalid: must be finite and > 0 (N m s/rad)")
    return b
