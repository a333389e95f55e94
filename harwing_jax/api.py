"""The configuration-level API: validate once in Python, then one jitted core.

Each function takes a :class:`~harwing_jax.params.Config` and a control scheme (an
:class:`~harwing_jax.control.AbstractControl`, or its interface name), checks both once,
resolves the search range (the preset's, unless overridden), builds the closed loop and
hands it to the analyses of :mod:`harwing_jax.analysis`, which know only linear systems.
Errors name configuration keys (``flutter.speed_min``) or argument names (``devices``);
the command line adds its flag names.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
import optimistix as optx

from .analysis import CriticalPoint, FlutterStatus, Sweep, critical_point, track_modes
from .analysis.sweep import eigenvalues_over
from .config import check_speed_range, validate
from .control import AbstractControl, ClosedLoop, closed_loop, control_named
from .design import calibrate_stiffness
from .params import Config, Parameters, scale_stiffness

__all__ = [
    "Calibration",
    "FlutterReport",
    "calibrate",
    "flutter",
    "flutter_point",
    "flutter_speed_gradient",
    "sweep",
    "system",
]


@dataclasses.dataclass(frozen=True)
class FlutterReport:
    """Plain-Python summary of one flutter analysis of a configuration."""

    control: str
    flutter_speed_m_s: float | None
    flutter_frequency_hz: float | None
    divergence_speed_m_s: float | None
    found: bool
    reason: str
    divergence_reason: str
    speed_min: float
    speed_max: float

    def to_dict(self) -> dict:
        return {
            "control": self.control,
            "found": self.found,
            "reason": self.reason,
            "flutter_speed_m_s": self.flutter_speed_m_s,
            "flutter_frequency_hz": self.flutter_frequency_hz,
            "divergence_speed_m_s": self.divergence_speed_m_s,
            "divergence_reason": self.divergence_reason,
            "speed_range_m_s": [self.speed_min, self.speed_max],
        }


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


def _arrays(parameters: Parameters) -> Parameters:
    """Every float leaf a float64 JAX array, so that new values reuse the compiled core."""
    return jtu.tree_map(lambda x: jnp.asarray(x, dtype=float), parameters)


def _prepare(cfg: Config, control) -> AbstractControl:
    validate(cfg)
    control = control_named(control)
    control.check(cfg.parameters)
    return control


def _search_range(cfg: Config, speed_min, speed_max) -> tuple[float, float]:
    lo = cfg.flutter.speed_min if speed_min is None else speed_min
    hi = cfg.flutter.speed_max if speed_max is None else speed_max
    return check_speed_range(lo, hi)


@eqx.filter_jit
def _critical_point(parameters, control, lo, hi, n_speeds: int) -> CriticalPoint:
    return critical_point(closed_loop(parameters, control), lo, hi, n_speeds)


def system(cfg: Config, control="none") -> ClosedLoop:
    """The closed loop of ``cfg``: a linear system of the airspeed for the analyses."""
    control = _prepare(cfg, control)
    return _closed_loop(_arrays(cfg.parameters), control)


_closed_loop = eqx.filter_jit(closed_loop)


def flutter_point(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """The (differentiable) critical point of ``cfg`` closed by ``control``.

    ``speed_min``/``speed_max`` default to the preset's search range ``cfg.flutter``.
    """
    control = _prepare(cfg, control)
    lo, hi = _search_range(cfg, speed_min, speed_max)
    return _critical_point(
        _arrays(cfg.parameters), control, jnp.asarray(lo), jnp.asarray(hi), cfg.flutter.n_speeds
    )


def flutter(cfg: Config, control="none", *, speed_min=None, speed_max=None) -> FlutterReport:
    """Flutter and divergence speeds of a configuration, as plain numbers.

    Raises FloatingPointError on a numerical failure (non-finite eigenvalues)."""
    control = _prepare(cfg, control)
    lo, hi = _search_range(cfg, speed_min, speed_max)
    cp = _critical_point(
        _arrays(cfg.parameters), control, jnp.asarray(lo), jnp.asarray(hi), cfg.flutter.n_speeds
    )
    f_status = FlutterStatus(int(cp.flutter_status))
    d_status = FlutterStatus(int(cp.divergence_status))
    for status in (f_status, d_status):
        if status == FlutterStatus.NON_FINITE:
            raise FloatingPointError(
                f"{status.message} [{lo}, {hi}] m/s (the state matrix is singular or "
                "overflows there)"
            )
        if status.is_failure:
            raise FloatingPointError(f"{status.message} in [{lo}, {hi}] m/s")
    found = f_status == FlutterStatus.FOUND
    return FlutterReport(
        control=control.name,
        flutter_speed_m_s=float(cp.flutter_speed) if found else None,
        flutter_frequency_hz=float(cp.flutter_frequency) / (2 * math.pi) if found else None,
        divergence_speed_m_s=(
            float(cp.divergence_speed) if d_status == FlutterStatus.FOUND else None
        ),
        found=bool(found),
        reason=f_status.message,
        divergence_reason=d_status.message,
        speed_min=lo,
        speed_max=hi,
    )


@eqx.filter_jit
def _speed_gradient(parameters, control, lo, hi, n_speeds: int):
    return eqx.filter_value_and_grad(
        lambda p: _critical_point(p, control, lo, hi, n_speeds).flutter_speed
    )(parameters)


def flutter_speed_gradient(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """Flutter speed (m/s) and its exact (implicit) gradient, a Parameters-shaped pytree."""
    control = _prepare(cfg, control)
    lo, hi = _search_range(cfg, speed_min, speed_max)
    return _speed_gradient(
        _arrays(cfg.parameters), control, jnp.asarray(lo), jnp.asarray(hi), cfg.flutter.n_speeds
    )


def _check_target_speed(target_speed) -> float:
    if (
        not isinstance(target_speed, numbers.Real)
        or isinstance(target_speed, bool)
        or not (math.isfinite(target_speed) and target_speed > 0)
    ):
        raise ValueError(
            f"target_speed = {target_speed!r} is invalid: must be a finite speed > 0 (m/s)"
        )
    return float(target_speed)


_calibrate = eqx.filter_jit(calibrate_stiffness)


def calibrate(cfg: Config, target_speed: float, control="none") -> Calibration:
    """F such that the wing with stiffnesses times F flutters at ``target_speed`` (m/s)."""
    target = _check_target_speed(target_speed)
    base = flutter(cfg, control)
    if not base.found:
        raise ValueError(
            f"flutter.speed_min: the base configuration has no flutter in [{base.speed_min}, "
            f"{base.speed_max}] m/s ({base.reason}); widen flutter.speed_min/speed_max"
        )
    guess = (target / base.flutter_speed_m_s) ** 2
    control = control_named(control)
    F, result, steps = _calibrate(
        _arrays(cfg.parameters),
        control,
        jnp.asarray(target),
        jnp.asarray(guess),
        jnp.asarray(base.speed_min),
        jnp.asarray(base.speed_max),
        cfg.flutter.n_speeds,
    )
    if result != optx.RESULTS.successful:
        raise FloatingPointError(f"calibrate: Newton did not converge ({result})")
    F = float(F)
    s = F**0.5
    check = flutter(
        scale_stiffness(cfg, F),
        control,
        speed_min=base.speed_min * s,
        speed_max=base.speed_max * s,
    )
    return Calibration(
        factor=F,
        flutter_speed_m_s=check.flutter_speed_m_s,
        flutter_frequency_hz=check.flutter_frequency_hz,
        newton_steps=int(steps),
        initial_factor=float(guess),
    )


def _check_devices(devices) -> int:
    available = len(jax.devices())
    if (
        isinstance(devices, bool)
        or not isinstance(devices, numbers.Integral)
        or not 1 <= devices <= available
    ):
        raise ValueError(
            f"devices = {devices!r} is invalid: must be an integer in [1, {available}] "
            "(the JAX devices visible to this process)"
        )
    return int(devices)


def _check_speeds(speeds) -> np.ndarray:
    try:
        speeds = np.asarray(speeds, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("speeds: must be a list of speeds in m/s") from None
    if speeds.ndim != 1 or speeds.shape[0] < 2:
        raise ValueError("speeds: need at least two speeds (MIN MAX N with N >= 2)")
    if not (np.all(np.isfinite(speeds)) and np.all(speeds >= 0)):
        raise ValueError("speeds: every speed must be finite and >= 0 m/s")
    return speeds


_eigenvalues_over = eqx.filter_jit(eigenvalues_over)
_track = jax.jit(track_modes)


def sweep(cfg: Config, speeds, control="none", *, devices: int = 1) -> Sweep:
    """Tracked eigenvalues of ``cfg`` closed by ``control`` at each speed (m/s).

    With ``devices`` > 1 the speed grid is sharded across that many JAX devices (padded to
    a multiple of them); the eigen-solves are independent, so XLA partitions the vmap.
    """
    control = _prepare(cfg, control)
    speeds = _check_speeds(speeds)
    devices = _check_devices(devices)
    n = speeds.shape[0]
    grid = jnp.asarray(speeds)
    if devices > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        grid = jnp.concatenate([grid, jnp.full(((-n) % devices,), speeds[-1])])
        mesh = Mesh(jax.devices()[:devices], ("speed",))
        grid = jax.device_put(grid, NamedSharding(mesh, PartitionSpec("speed")))
    # The system is assembled unsharded: only the eigen-solves are spread over devices (the
    # replicated assembly inside a sharded program deadlocked on multi-device CPU).
    loop = _closed_loop(_arrays(cfg.parameters), control)
    eigs = jax.device_get(_eigenvalues_over(loop, grid))[:n]
    if not np.all(np.isfinite(eigs)):
        raise FloatingPointError(
            "sweep: non-finite eigenvalues (singular or overflowing state matrix)"
        )
    return Sweep(speeds=jnp.asarray(speeds), eigenvalues=_track(jnp.asarray(eigs)))
