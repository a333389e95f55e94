"""The configuration-level API: validate once in Python, then one jitted core per command.

Each function takes a :class:`~harwing_jax.params.Config` and a control scheme (an
:class:`~harwing_jax.control.AbstractScheme`, or its interface name), checks both once,
resolves the search (the preset's range unless overridden, and its grid), checks that the
work fits in memory, builds the closed loop and hands it to :mod:`harwing_jax.analysis`,
which knows only linear systems. Errors name configuration keys (``flutter.speed_min``) or
argument names (``devices``); the command line adds its flag names.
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

from . import aot
from ..analysis import CriticalPoint, FlutterStatus, Sweep, critical_point, track_modes
from ..analysis.flutter import DIVERGENCE_MESSAGES
from ..analysis.sweep import eigenvalues_over
from ..config import check_speed_range, validate
from ..control import AbstractScheme, ClosedLoop, build_loop, scheme_named
from ..design import calibrate_stiffness
from ..model import compact_lag, plant_states
from ..model.aerodynamics import JONES_POLES
from ..params import Config, Parameters, scale_stiffness
from .resources import check_memory, grid_size, sweep_chunk
from ..rules import Real, float_vector, is_tracer

__all__ = [
    "Calibration",
    "FlutterReport",
    "Search",
    "calibrate",
    "flutter",
    "flutter_point",
    "flutter_speed_gradient",
    "flutter_with_gradient",
    "report",
    "search",
    "sweep",
    "system",
]


@dataclasses.dataclass(frozen=True)
class Search:
    """A resolved flutter search: the range (m/s) and the probes of its grid."""

    speed_min: float
    speed_max: float
    n_speeds: int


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
    flutter_speed_uncertainty_m_s: float | None = None
    eigen_solves: int | None = None

    def to_dict(self) -> dict:
        return {
            "control": self.control,
            "found": self.found,
            "reason": self.reason,
            "flutter_speed_m_s": self.flutter_speed_m_s,
            "flutter_frequency_hz": self.flutter_frequency_hz,
            "flutter_speed_uncertainty_m_s": self.flutter_speed_uncertainty_m_s,
            "divergence_speed_m_s": self.divergence_speed_m_s,
            "divergence_reason": self.divergence_reason,
            "speed_range_m_s": [self.speed_min, self.speed_max],
            "eigen_solves": self.eigen_solves,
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
    """Every float leaf a float64 array (a traced argument of the compiled core, so new
    values reuse it). NumPy arrays, because making 30 JAX arrays costs more than a search;
    tracers (under a user's transformation) pass through."""
    return jtu.tree_map(
        lambda x: x if isinstance(x, jax.Array) else np.asarray(x, dtype=np.float64), parameters
    )


def _prepare(cfg: Config, control, *, linear: bool = True) -> AbstractScheme:
    """Validate ``cfg`` and resolve ``control``; ``linear``: the caller needs a state matrix."""
    validate(cfg)
    control = scheme_named(control)
    if linear and not control.linear:
        raise ValueError(
            f"control: {control.name!r} is nonlinear and has no state matrix; its flutter "
            "speed comes from time-domain runs (harwing_jax.timedomain.semi_active_flutter)"
        )
    control.check(cfg.parameters)
    return control


def search(cfg: Config, speed_min=None, speed_max=None) -> Search:
    """The search of ``cfg`` (its ``flutter`` settings unless overridden), checked."""
    lo = cfg.flutter.speed_min if speed_min is None else speed_min
    hi = cfg.flutter.speed_max if speed_max is None else speed_max
    lo, hi = check_speed_range(lo, hi)
    return Search(lo, hi, grid_size(cfg.flutter.n_speeds, lo, hi))


def _states(cfg: Config, control: AbstractScheme, lag: str = "strips") -> int:
    return plant_states(cfg.model, lag) + control.extra_states(cfg.parameters, lag)


def _analyse_impl(parameters, control, lo, hi, n_speeds: int, gradient: bool):
    """The whole flutter command as one compiled program: the critical point and, if asked,
    the gradient of the flutter speed (the search runs once for both)."""

    # The analyses need only the eigenvalues that can cross: the modal lag states give all
    # of those from a much smaller matrix (see harwing_jax.model.aeroelastic).
    lag = compact_lag(parameters.model)

    def speed(p):
        cp = critical_point(build_loop(p, control, lag), lo, hi, n_speeds)
        return cp.flutter_speed, cp

    if not gradient:
        return speed(parameters)[1], None
    (_, cp), grad = eqx.filter_value_and_grad(speed, has_aux=True)(parameters)
    return cp, grad


_analyse = eqx.filter_jit(_analyse_impl)
_POINT_LIKE = CriticalPoint(*[np.zeros(())] * len(dataclasses.fields(CriticalPoint)))


def _run(cfg, control, speed_min, speed_max, gradient):
    control = _prepare(cfg, control)
    s = search(cfg, speed_min, speed_max)
    lag = compact_lag(cfg.model)
    check_memory(_states(cfg, control, lag), probes=1, what="the flutter search")
    parameters = _arrays(cfg.parameters)
    lo, hi = np.float64(s.speed_min), np.float64(s.speed_max)
    if any(is_tracer(x) for x in jtu.tree_leaves(parameters)):
        # Under a user's transformation: the jitted core, differentiable as it stands.
        cp, grad = _analyse(parameters, control, lo, hi, s.n_speeds, gradient)
    else:
        cp, grad = aot.call(
            "flutter",
            lambda a, *st: _analyse_impl(a[0], st[0], a[1], a[2], st[1], st[2]),
            (parameters, lo, hi),
            (control, s.n_speeds, gradient),
            (_POINT_LIKE, parameters if gradient else None),
        )
    return control, s, cp, grad


def system(cfg: Config, control="none") -> ClosedLoop:
    """The closed loop of ``cfg``: a linear system of the airspeed for the analyses."""
    control = _prepare(cfg, control)
    return _closed_loop(_arrays(cfg.parameters), control)


_closed_loop = eqx.filter_jit(build_loop)


def flutter_point(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """The (differentiable) critical point of ``cfg`` closed by ``control``.

    ``speed_min``/``speed_max`` default to the preset's search range ``cfg.flutter``.
    """
    return _run(cfg, control, speed_min, speed_max, False)[2]


def report(cp: CriticalPoint, control_name: str, s: Search) -> FlutterReport:
    """A critical point as plain numbers; FloatingPointError on a numerical failure."""
    cp = jax.device_get(cp)  # one transfer for every field, not one per field
    f_status = FlutterStatus(int(cp.flutter_status))
    d_status = FlutterStatus(int(cp.divergence_status))
    for status in (f_status, d_status):
        if status == FlutterStatus.NON_FINITE:
            raise FloatingPointError(
                f"{status.message} [{s.speed_min}, {s.speed_max}] m/s (the state matrix is "
                "singular or overflows there)"
            )
        if status.is_failure:
            raise FloatingPointError(f"{status.message} in [{s.speed_min}, {s.speed_max}] m/s")
    found = f_status == FlutterStatus.FOUND
    return FlutterReport(
        control=control_name,
        flutter_speed_m_s=float(cp.flutter_speed) if found else None,
        flutter_frequency_hz=float(cp.flutter_frequency) / (2 * math.pi) if found else None,
        divergence_speed_m_s=(
            float(cp.divergence_speed) if d_status == FlutterStatus.FOUND else None
        ),
        found=bool(found),
        reason=f_status.message,
        divergence_reason=DIVERGENCE_MESSAGES[d_status],
        speed_min=s.speed_min,
        speed_max=s.speed_max,
        flutter_speed_uncertainty_m_s=float(cp.flutter_uncertainty) if found else None,
        eigen_solves=int(cp.eigen_solves),
    )


def flutter(cfg: Config, control="none", *, speed_min=None, speed_max=None) -> FlutterReport:
    """Flutter and divergence speeds of a configuration, as plain numbers.

    Raises FloatingPointError on a numerical failure (non-finite eigenvalues, or a
    refinement that did not converge)."""
    control, s, cp, _ = _run(cfg, control, speed_min, speed_max, False)
    return report(cp, control.name, s)


def flutter_with_gradient(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """(report, gradient): the flutter report and d(flutter speed)/d(parameters) as a
    Parameters-shaped pytree (NaN where no flutter point is found), from one program."""
    control, s, cp, grad = _run(cfg, control, speed_min, speed_max, True)
    return report(cp, control.name, s), grad


def flutter_speed_gradient(cfg: Config, control="none", *, speed_min=None, speed_max=None):
    """Flutter speed (m/s) and its exact (implicit) gradient, a Parameters-shaped pytree."""
    _, _, cp, grad = _run(cfg, control, speed_min, speed_max, True)
    return cp.flutter_speed, grad


def _check_target_speed(target_speed) -> float:
    return float(Real(gt=0).check("target_speed", target_speed, "m/s"))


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
    control = scheme_named(control)
    s = search(cfg)
    F, result, steps = _calibrate(
        _arrays(cfg.parameters),
        control,
        jnp.asarray(target),
        jnp.asarray(guess),
        jnp.asarray(base.speed_min),
        jnp.asarray(base.speed_max),
        s.n_speeds,
    )
    if result != optx.RESULTS.successful:
        raise FloatingPointError(
            f"calibrate: Newton on the stiffness factor did not converge from {guess:.6g}"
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
    speeds = float_vector("speeds", speeds, "m/s")
    if speeds.shape[0] < 2:
        raise ValueError("speeds: need at least two speeds (MIN MAX N with N >= 2)")
    if not (np.all(np.isfinite(speeds)) and np.all(speeds >= 0)):
        raise ValueError("speeds: every speed must be finite and >= 0 m/s")
    return speeds


@eqx.filter_jit
def _eigenvalues_chunked(system, speeds, chunk: int):
    return jax.lax.map(lambda U: eigenvalues_over(system, U[None])[0], speeds, batch_size=chunk)


_track = jax.jit(track_modes)


def sweep(cfg: Config, speeds, control="none", *, devices: int = 1) -> Sweep:
    """Tracked eigenvalues of ``cfg`` closed by ``control`` at each speed (m/s).

    The eigen-solves run in chunks, so memory grows with the number of speeds only through
    the eigenvalues kept. With ``devices`` > 1 the speed grid is sharded across that many
    JAX devices (padded to a multiple of them), each solving its share.
    """
    control = _prepare(cfg, control)
    speeds = _check_speeds(speeds)
    devices = _check_devices(devices)
    n = speeds.shape[0]
    lag = compact_lag(cfg.model)
    n_states = _states(cfg, control, lag)
    check_memory(
        _states(cfg, control), probes=n, what=f"a sweep of {n} speeds", eigenvalues_only=True
    )
    grid = jnp.asarray(speeds)
    # The system is assembled unsharded: only the eigen-solves are spread over devices (the
    # replicated assembly inside a sharded program deadlocked on multi-device CPU).
    loop = _closed_loop(_arrays(cfg.parameters), control, lag)
    if devices > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        grid = jnp.concatenate([grid, jnp.full(((-n) % devices,), speeds[-1])])
        mesh = Mesh(jax.devices()[:devices], ("speed",))
        grid = jax.device_put(grid, NamedSharding(mesh, PartitionSpec("speed")))
        eigs = jax.device_get(_eigenvalues_sharded(loop, grid))[:n]
    else:
        eigs = jax.device_get(_eigenvalues_chunked(loop, grid, sweep_chunk(n_states)))
    if not np.all(np.isfinite(eigs)):
        raise FloatingPointError(
            "sweep: non-finite eigenvalues (singular or overflowing state matrix)"
        )
    tracked = np.asarray(_track(jnp.asarray(eigs)))
    silent = _silent_poles(cfg, control, speeds)
    return Sweep(
        speeds=jnp.asarray(speeds),
        eigenvalues=jnp.asarray(np.concatenate([tracked, silent], axis=1)),
    )


def _silent_poles(cfg: Config, control: AbstractScheme, speeds: np.ndarray) -> np.ndarray:
    """The eigenvalues of the paper's As(U) that the modal lag states leave out: Na - n_dof
    copies of each Jones pole -U p_k / b, exactly (no load or motion excites them), once
    more for each copy of the plant a controller carries (an LQG estimator)."""
    m = cfg.model
    extra = 0
    if compact_lag(m) == "modal":
        extra = (_states(cfg, control) - _states(cfg, control, "modal")) // len(JONES_POLES)
    poles = np.repeat(np.asarray(JONES_POLES) / float(cfg.wing.semichord), extra)
    return (-speeds[:, None] * poles[None, :]).astype(complex)


_eigenvalues_sharded = eqx.filter_jit(eigenvalues_over)
