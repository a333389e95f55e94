"""The describing-function (equivalent-linearisation) stability boundary of the wing with its
MR dampers held at a constant voltage (``mr-off``: 0 V, ``mr-on``: v_max).

An independent, linear estimate of what :func:`.timedomain.semi_active_flutter` measures.

The model. At a constant filtered voltage u the damper force is f = c0 xdot + alpha z
(:mod:`harwing_jax.devices.mr_damper`), c0 = c0a + c0b u, alpha = alpha_a + alpha_b u, and z
runs between +-z_u = (A/(gamma + beta))^(1/n) (:func:`~..devices.mr_damper.saturation_z`)
within a few z_u/A of stroke (37 micrometres for the paper's damper). For a harmonic stroke
x = X sin(w t) with X >> z_u/A, f is a viscous term plus a Coulomb friction of level
F_f = alpha z_u, whose first harmonic is that of a dashpot

    c_eq = c0 + 4 F_f / (pi w X)                                           (N s/m).

Damper i strokes x = r theta_i (r the lever arm, theta_i the aileron rotation at its
station) and puts the moment -r f on the hinge, so the hinge sees a rotational dashpot
c_rot,i = r^2 c_eq,i (N m s/rad): the unit and the place of ``dampers.viscous_size`` of the
linear ``passive`` scheme (:class:`~..devices.viscous.ViscousDamper`, moment -C theta_dot).
For a tip-aileron amplitude a of the critical mode, theta_i = a phi_i, phi_i = |aileron
rotation at station i| / |tip aileron rotation| of that mode's complex eigenvector, so

    c_rot,i(a, w) = r^2 c0 + 4 r F_f / (pi w a phi_i).

The boundary U_DF(a) is the passive flutter speed with these sizes, where w and phi are the
flutter frequency and mode of that same passive wing: a fixed point, iterated. Above U_DF(a)
an oscillation of tip amplitude a is not damped enough; the friction's share falls as 1/a,
so U_DF tends to the passive speed with the sizes r^2 c0 as a grows. Where the passive wing
does not flutter in ``cfg.flutter``'s range the boundary is None.

Where U_DF falls with a (the rule here) the boundary is an unstable limit cycle: smaller
oscillations decay, larger ones grow. It need not be monotone: the passive flutter speed
itself falls as the sizes grow from 0.7 to 1.6 N m s/rad per damper on the hu-zhou-2007
wing (14.44 to 14.33 m/s), so there U_DF rises with a (by 0.04 m/s from 3 to 10 deg).

Assumptions: z saturated (the pre-yield stroke, a few z_u/A, is ignored: a is much larger);
one harmonic (the friction's higher harmonics are filtered by the wing); the aileron slides
throughout the cycle (no stick phase: the describing function of friction knows nothing of
a surface held still when the other hinge moments fall below the friction); the voltage
filter at its steady state u = v (its 1/eta = 12.5 ms is short against the period). The
third is the one that fails first: where the friction moment is large against the hinge
moments of the motion (small a, or v_max) the aileron of a time-domain run is caught and
held, the wing with a locked aileron decays, and the time domain flutters at higher speeds
than U_DF (tests/test_describing.py measures both regimes).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..config import validate
from ..devices.mr_damper import hysteretic_stiffness, saturation_z, viscous_coefficient
from ..params import Config
from ..rules import float_vector
from .api import flutter, system
from .prepare import host_only

__all__ = ["DescribingBoundary", "describing_boundary", "equivalent_sizes", "viscous_limit"]

CONTROLS = ("mr-off", "mr-on")
"""The schemes with a constant voltage, the only ones a describing function of this kind
linearises (a switching law has no fixed c0 and F_f)."""

TOLERANCE = 1e-8
"""Relative change of the sizes between two iterates that ends the fixed point."""

MAX_ITERATIONS = 30

PHI_FLOOR = 1e-3
"""phi_i is floored here: a station that barely moves would get a near-infinite dashpot
(friction that never slides), which only makes the state matrix badly scaled."""


@dataclasses.dataclass(frozen=True)
class DescribingBoundary:
    """The describing-function boundary of one constant-voltage scheme, per amplitude."""

    control: str
    amplitudes_deg: list
    """Tip-aileron amplitudes a of the critical mode, degrees, as given."""
    boundary_m_s: list
    """U_DF(a), m/s; None where the equivalent passive wing does not flutter in range."""
    frequency_hz: list
    """The flutter frequency there (None with the speed)."""
    iterations: list
    """Passive flutter searches the fixed point on (w, phi) took, per amplitude."""
    equivalent_sizes: list
    """c_rot,i, N m s/rad: one list per amplitude, one entry per damper."""


def _voltage(cfg: Config, control) -> float:
    if control not in CONTROLS:
        raise ValueError(
            f"control: {control!r} is invalid for a describing function; allowed: "
            f"{', '.join(CONTROLS)} (MR dampers held at a constant voltage)"
        )
    return 0.0 if control == "mr-off" else float(cfg.mr.v_max)


def _amplitudes(amplitudes_deg) -> np.ndarray:
    a = float_vector("amplitudes_deg", amplitudes_deg, "deg")
    if a.shape[0] == 0 or not np.all(np.isfinite(a) & (a > 0) & (a < 90)):
        raise ValueError(
            f"amplitudes_deg: {amplitudes_deg!r} is invalid: need at least one amplitude, "
            "each finite and in (0, 90) degrees"
        )
    return a


def equivalent_sizes(cfg: Config, control, amplitude_rad, frequency, phi) -> np.ndarray:
    """c_rot,i = r^2 c0 + 4 r F_f / (pi w a phi_i), N m s/rad, for a tip amplitude
    ``amplitude_rad`` (rad; inf gives the viscous part alone) at ``frequency`` w (rad/s)."""
    u = _voltage(cfg, control)
    r = float(cfg.dampers.lever_arm)
    c0 = float(viscous_coefficient(cfg.mr, u))
    friction = float(hysteretic_stiffness(cfg.mr, u) * saturation_z(cfg.mr))  # F_f, N
    stroke_rate = frequency * amplitude_rad * np.maximum(np.asarray(phi, float), PHI_FLOOR)
    return r * r * c0 + 4.0 * r * friction / (math.pi * stroke_rate)


def viscous_limit(cfg: Config, control) -> float:
    """r^2 c0, N m s/rad: every c_rot,i as a -> inf (the friction's share gone)."""
    return float(equivalent_sizes(cfg, control, math.inf, 1.0, 1.0))


def _with_sizes(cfg: Config, sizes) -> Config:
    sizes = np.asarray(sizes, dtype=np.float64)
    return dataclasses.replace(cfg, dampers=dataclasses.replace(cfg.dampers, viscous_size=sizes))


def _mode(cfg: Config, speed: float, frequency: float | None):
    """(w, phi) of the passive wing ``cfg`` at ``speed``: the eigenvalue nearest i w (the
    crossing just found) or, with no frequency, the least damped oscillatory one; phi the
    damper stations' |aileron rotation| over the tip's, from its eigenvector."""
    loop = system(cfg, "passive")
    lam, vectors = np.linalg.eig(np.asarray(loop.state_matrix(np.float64(speed))))
    upper = lam.imag > 1e-9 * np.abs(lam)
    if frequency is None:
        k = np.argmax(np.where(upper, lam.real, -np.inf))
    else:
        k = np.argmin(np.where(upper, np.abs(lam - 1j * frequency), np.inf))
    q = np.asarray(vectors[loop.plant.q, k])
    tip = abs(np.asarray(loop.plant.tip_aileron) @ q)
    stations = np.abs(np.asarray(loop.plant.damper_shapes) @ q)
    if not tip > 1e-12 * max(np.max(stations, initial=0.0), 1e-300):
        raise ValueError(
            "amplitudes_deg: the critical mode does not move the tip aileron, so a tip "
            "amplitude does not define the damper strokes"
        )
    return float(lam[k].imag), stations / tip


def _solve(cfg, control, amplitude_rad, frequency, phi):
    """The fixed point (w, phi) -> sizes -> passive flutter point -> (w, phi). Where the
    sizes give no flutter in range, the next w is that of the least damped mode at
    ``flutter.speed_max``: sizes fall as w rises, so a guess from too low a frequency
    could otherwise report "no flutter" for sizes larger than the consistent ones."""
    sizes = equivalent_sizes(cfg, control, amplitude_rad, frequency, phi)
    for k in range(1, MAX_ITERATIONS + 1):
        trial = _with_sizes(cfg, sizes)
        point = flutter(trial, "passive")
        if point.found:
            speed, w = point.flutter_speed_m_s, 2 * math.pi * point.flutter_frequency_hz
        else:
            speed, w = float(cfg.flutter.speed_max), None
        frequency, phi = _mode(trial, speed, w)
        new = equivalent_sizes(cfg, control, amplitude_rad, frequency, phi)
        if np.all(np.abs(new - sizes) <= TOLERANCE * np.abs(sizes)):
            return point, sizes, k, frequency, phi  # the sizes this point was found with
        sizes = new
    raise FloatingPointError(
        f"describing_boundary: the fixed point on (w, phi) did not converge in "
        f"{MAX_ITERATIONS} flutter searches at {math.degrees(amplitude_rad):g} deg"
    )


@host_only
def describing_boundary(
    cfg: Config, control, amplitudes_deg, *, progress=None
) -> DescribingBoundary:
    """U_DF(a) of ``cfg`` with its MR dampers held at the voltage of ``control`` (``"mr-off"``
    or ``"mr-on"``), for each tip-aileron amplitude in ``amplitudes_deg`` (module docstring).

    Each amplitude is one fixed point of passive flutter searches in ``cfg.flutter``'s
    range, started from the nearest amplitude already solved (from the largest down: the
    limit a -> inf, sizes r^2 c0, starts the first). ValueError naming the parameter for a
    control other than the two, or an amplitude not finite and in (0, 90) degrees."""
    validate(cfg)
    _voltage(cfg, control)
    amplitudes = _amplitudes(amplitudes_deg)
    if not math.isfinite(float(saturation_z(cfg.mr))):
        raise ValueError(
            "mr.gamma, mr.beta, mr.A: z has no finite bound z_u (it needs A > 0, gamma >= 0 "
            "and gamma + beta > 0), so the damper has no friction level to linearise"
        )
    n_dampers = np.asarray(cfg.dampers.positions).shape[0]
    viscous = _with_sizes(cfg, np.full(n_dampers, viscous_limit(cfg, control)))
    limit = flutter(viscous, "passive")
    speed = limit.flutter_speed_m_s if limit.found else float(cfg.flutter.speed_max)
    w = 2 * math.pi * limit.flutter_frequency_hz if limit.found else None
    frequency, phi = _mode(viscous, speed, w)  # the a -> inf limit starts the first
    out = [None] * amplitudes.shape[0]
    for i in np.argsort(-amplitudes, kind="stable"):  # continuation from large a down
        a = float(amplitudes[i])
        point, sizes, n, frequency, phi = _solve(cfg, control, math.radians(a), frequency, phi)
        out[i] = (point, sizes, n)
        if progress:
            where = f"{point.flutter_speed_m_s:.4g} m/s" if point.found else "no flutter"
            progress(f"describing {control}: {a:g} deg -> {where} ({n} searches)")
    return DescribingBoundary(
        control=control,
        amplitudes_deg=amplitudes.tolist(),
        boundary_m_s=[p.flutter_speed_m_s for p, _, _ in out],
        frequency_hz=[p.flutter_frequency_hz for p, _, _ in out],
        iterations=[n for _, _, n in out],
        equivalent_sizes=[s.tolist() for _, s, _ in out],
    )
