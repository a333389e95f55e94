"""The calibration service: the stiffness factor F that puts a wing's flutter speed at a
target (the ``hu-zhou-2007`` preset's F; README, "The Table 1 finding")."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import numpy as np

from .. import programs
from ..design import calibrate_stiffness
from ..params import Config, scale_stiffness
from ..status import Status
from .api import flutter
from .prepare import NumericalFailure, check_speed, host_only, resolve_scheme, resolve_search

__all__ = ["Calibration", "calibrate"]


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate`."""

    factor: float
    """F: multiply k_h, k_alpha, k_beta (and the hinge spring) of the base by this."""
    flutter_speed_m_s: float
    """Flutter speed of the scaled wing (the target, to solver precision)."""
    flutter_frequency_hz: float
    newton_steps: int
    initial_factor: float
    """The starting guess (target/U_f)^2 from the base wing's own flutter speed."""


_calibrate = eqx.filter_jit(calibrate_stiffness)


@host_only
def calibrate(cfg: Config, target_speed: float, control="none") -> Calibration:
    """F such that the wing with stiffnesses times F flutters at ``target_speed`` (m/s)."""
    target = check_speed(target_speed, "target_speed")
    base = flutter(cfg, control)
    if not base.found:
        raise ValueError(
            f"flutter.speed_min: the base configuration has no flutter in [{base.speed_min}, "
            f"{base.speed_max}] m/s ({base.reason}); widen flutter.speed_min/speed_max"
        )
    ratio = target / base.flutter_speed_m_s
    # F moves every frequency by sqrt(F); a factor beyond 1e+-30 leaves float64's range for
    # the stiffness products long before it means anything physical.
    if not 1e-15 < ratio < 1e15:
        raise ValueError(
            f"target_speed = {target!r} is invalid: it needs the stiffnesses times "
            f"{ratio:.3g}^2 (the base flutters at {base.flutter_speed_m_s:.6g} m/s); allowed "
            "factors lie in (1e-30, 1e30)"
        )
    guess = ratio**2
    scheme = resolve_scheme(cfg, control)
    search = resolve_search(cfg, base.speed_min, base.speed_max)
    F, status, steps = _calibrate(
        programs.as_arrays(cfg.parameters), scheme, np.float64(target), np.float64(guess), search
    )
    if Status(int(status)).is_failure:
        raise NumericalFailure(
            Status(int(status)),
            f"calibrate: Newton on the stiffness factor did not converge from {guess:.6g}",
        )
    F = float(F)
    r = F**0.5
    check = flutter(
        scale_stiffness(cfg, F),
        control,
        speed_min=base.speed_min * r,
        speed_max=base.speed_max * r,
    )
    return Calibration(
        factor=F,
        flutter_speed_m_s=check.flutter_speed_m_s,
        flutter_frequency_hz=check.flutter_frequency_hz,
        newton_steps=int(steps),
        initial_factor=float(guess),
    )
