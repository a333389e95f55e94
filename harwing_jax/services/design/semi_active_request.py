"""A semi-active design search's request, checked whole before any run: the nonlinear
scheme, the variables and their bounds, the initial condition's size, the speed grid every
boundary is bisected on, the starts and iterations."""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from ...design.registry import objective_named
from ...params import Config
from ..prepare import resolve_scheme
from ..timedomain import reference_speed
from .request import check_count, parse_variables

__all__ = ["LEVER_BOUNDS", "MAX_STARTS", "SPEED_SPAN", "SemiActiveRequest", "with_layout"]

LEVER_BOUNDS = (0.1, 0.3)
"""m: the default box of the lever arm (the paper's 0.2 m in its middle)."""

SPEED_SPAN = (0.8, 4.0)
"""The boundary is bisected on a grid over these multiples of the uncontrolled flutter
speed: semi_active_flutter's own lower end, and an upper end well above the best boundary
measured on the soft-aileron wing (2.95 times, MR Vmax at 10 deg): a layout whose runs all
decay ranks as the top of the grid, a bound and not a boundary, and the search must not
chase it."""

MAX_STARTS = 10
"""Most starts: their polls (2 d each, d <= 3 for two dampers) fill one map of MAX_SIZES."""


@dataclasses.dataclass(frozen=True)
class SemiActiveRequest:
    """A semi-active design search, checked whole before any run."""

    cfg: Config
    control: str
    variables: tuple[str, ...]
    lower: np.ndarray
    """(d,) lower bounds of the variables (m), positions first, then the lever arm."""
    upper: np.ndarray
    by: str
    """"aileron" or "energy": how the initial condition is sized."""
    size: float
    """deg or J."""
    speeds: np.ndarray
    """m/s: the grid every boundary is bisected on."""
    starts: int
    steps: int
    """Most iterations."""
    seed: int
    landscape: int
    """Points per axis of the (y1, y2) landscape; 0 for none."""

    @property
    def n_dampers(self) -> int:
        return int(self.cfg.dampers.n_dampers)

    @classmethod
    def build(
        cls,
        cfg: Config,
        *,
        control=None,
        variables=None,
        position_bounds=None,
        lever_bounds=None,
        starts=None,
        steps=None,
        seed=0,
        landscape=None,
        n_grid: int = 14,
    ) -> SemiActiveRequest:
        obj = objective_named("semi-active-speed")
        control = obj.controls[0] if control is None else control
        if control not in obj.controls:
            raise ValueError(
                f"control: the {obj.name} objective needs a nonlinear scheme, one of "
                f"{', '.join(obj.controls)} (got {control!r}); a linear scheme's flutter "
                "speed is the flutter-speed objective's"
            )
        resolve_scheme(cfg, control, linear=False)
        n = cfg.dampers.n_dampers
        if n == 0:
            raise ValueError("dampers.positions: the configuration has no dampers to place")
        if cfg.model.n_aileron < 2:
            raise ValueError(
                f"model.n_aileron = {cfg.model.n_aileron}: every damper station sees the same "
                "aileron motion, so the layout cannot change the boundary; set "
                "model.n_aileron >= 2"
            )
        variables = parse_variables(obj.default_variables if variables is None else variables)
        outside = [v for v in variables if v not in obj.variables]
        if outside:
            raise ValueError(
                f"variables: {', '.join(outside)} cannot be moved by the {obj.name} objective; "
                f"allowed: {', '.join(obj.variables)}"
            )
        span = float(cfg.wing.semispan)
        plo, phi = _bounds("position_bounds", position_bounds, (0.0, span), 0.0, span, "m")
        llo, lhi = _bounds(
            "lever_bounds", lever_bounds, LEVER_BOUNDS, 0.0, 10.0, "m", open_lo=True
        )
        lower, upper = [], []
        if "positions" in variables:
            lower += [plo] * n
            upper += [phi] * n
        if "lever_arm" in variables:
            lower.append(llo)
            upper.append(lhi)
        starts = check_count(
            "starts", obj.default_starts if starts is None else starts, MAX_STARTS
        )
        steps = check_count("steps", obj.default_steps if steps is None else steps, 200)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ValueError(f"seed = {seed!r} is invalid: an integer >= 0")
        two = n == 2 and "positions" in variables
        landscape = (7 if two else 0) if landscape is None else landscape
        if landscape:
            if not two:
                raise ValueError(
                    "landscape: a map over (y1, y2) needs two dampers whose positions move"
                )
            landscape = check_count("landscape", landscape, 10, lo=2)  # 55 layouts at 10: one map
        sim = cfg.simulation
        by, size = ("energy", sim.initial_energy) if sim.initial_energy is not None else (
            "aileron", sim.initial_aileron_deg)  # fmt: skip
        reference, found = reference_speed(cfg)
        if not found:
            raise ValueError(
                "the uncontrolled wing has no flutter point in its search range, so there is "
                "no speed to place the boundary's grid around; widen flutter.speed_max"
            )
        speeds = np.linspace(SPEED_SPAN[0] * reference, SPEED_SPAN[1] * reference, n_grid)
        return cls(
            cfg=cfg, control=control, variables=variables, lower=np.asarray(lower),
            upper=np.asarray(upper), by=by, size=float(size), speeds=speeds, starts=starts,
            steps=steps, seed=int(seed), landscape=int(landscape),
        )  # fmt: skip

    def design(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(positions, lever arm) in m of unit-box coordinates x."""
        v = self.lower + np.asarray(x, float) * (self.upper - self.lower)
        d = self.cfg.dampers
        positions = v[: self.n_dampers] if "positions" in self.variables else np.asarray(
            d.positions, float)  # fmt: skip
        lever = float(v[-1]) if "lever_arm" in self.variables else float(d.lever_arm)
        return np.asarray(positions, float), lever

    def unit(self, positions, lever) -> np.ndarray:
        """Unit-box coordinates of a layout (clipped into the bounds)."""
        parts = list(positions) if "positions" in self.variables else []
        if "lever_arm" in self.variables:
            parts.append(lever)
        span = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        return np.clip((np.asarray(parts, float) - self.lower) / span, 0.0, 1.0)


def with_layout(cfg: Config, positions, lever) -> Config:
    """``cfg`` with its dampers at ``positions`` (m) on the lever arm ``lever`` (m)."""
    d = dataclasses.replace(
        cfg.dampers, positions=tuple(float(p) for p in positions), lever_arm=float(lever)
    )
    return dataclasses.replace(cfg, dampers=d)


def _bounds(name, value, default, lo, hi, unit, open_lo=False) -> tuple[float, float]:
    if value is None:
        value = default
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: give two numbers, lowest and highest ({unit})") from None
    low_ok = (a > lo) if open_lo else (a >= lo)
    if not (math.isfinite(a) and math.isfinite(b) and low_ok and b <= hi and a < b):
        left = "(" if open_lo else "["
        raise ValueError(
            f"{name} = ({a:g}, {b:g}) is invalid: need lowest < highest, both within "
            f"{left}{lo:g}, {hi:g}] {unit}"
        )
    return a, b
