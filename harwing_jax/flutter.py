"""Eigen-analysis against airspeed: tracked root loci, flutter and divergence (SPEC 8).

Works on any linear system of the airspeed, i.e. any pytree with ``state_matrix(speed)``:
the open-loop :class:`~harwing_jax.aeroelastic.Aeroelastic` plant or a
:class:`~harwing_jax.control.ClosedLoop`.

The flutter speed is the lowest speed at which an oscillatory eigenvalue crosses into
Re > 0. It is bracketed on a speed grid, refined by bisection to machine precision and
differentiated by the implicit function theorem on Re lambda(U, theta) = 0:

    dU*/dtheta = -Re(w^H A_theta v) / Re(w^H A_U v),   (w^H v = 1)

with the left and right eigenvectors w, v of the critical eigenvalue, so gradients cost one
extra pair of matrix JVPs and never differentiate through the eigen-solver or the search.
"""

from __future__ import annotations

import enum

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Complex, Float, Int, PyTree

from .config import validate
from .control import check_control, make_system
from .params import as_arrays, scale_stiffness

__all__ = [
    "FlutterStatus",
    "CriticalPoint",
    "Sweep",
    "critical_point",
    "eigen_sweep",
    "track_modes",
]

# LAPACK returns real eigenvalues of a real matrix with an imaginary part of exactly zero;
# this relative threshold only keeps the two members of a barely split pair apart.
OSCILLATORY_TOL = 1e-9
# A crossing must rise above roundoff: Re(lambda) of a neutral mode is ~1e-16 |A| of noise.
_NOISE = 1e-10
# At a genuine crossing the critical eigenvalue's real part is zero to roundoff; a larger
# residual means the margin jumped (an unstable real pair turning complex), not a crossing.
_CROSSING_TOL = 1e-8
# Fixed-count bisection halves the bracketing grid interval down to below machine precision
# (2^-60 of it). A fixed count keeps it vmappable with no runtime error branch; optimistix's
# Bisection also demands |f| < atol, which roundoff in Re(lambda) cannot always meet.
_BISECTIONS = 60


class FlutterStatus(enum.IntEnum):
    FOUND = 0
    STABLE_IN_RANGE = 1
    UNSTABLE_AT_MIN = 2
    NON_FINITE = 3
    NO_CROSSING = 4


STATUS_MESSAGES = {
    FlutterStatus.FOUND: "found",
    FlutterStatus.STABLE_IN_RANGE: "no crossing into Re > 0 in the searched speed range",
    FlutterStatus.UNSTABLE_AT_MIN: "already unstable at the lowest searched speed",
    FlutterStatus.NON_FINITE: "non-finite eigenvalues in the searched speed range",
    FlutterStatus.NO_CROSSING: "the largest oscillatory real part jumps through zero without a "
    "crossing (an unstable real pair turning complex), so no flutter point is defined",
}


def _oscillatory(eigs: Complex[Array, " n"]) -> Bool[Array, " n"]:
    return jnp.abs(eigs.imag) > OSCILLATORY_TOL * (1.0 + jnp.abs(eigs))


def flutter_margin(eigs: Complex[Array, " n"]) -> Float[Array, ""]:
    """Largest real part among the oscillatory eigenvalues (1/s)."""
    return jnp.max(jnp.where(_oscillatory(eigs), eigs.real, -jnp.inf))


def divergence_margin(eigs: Complex[Array, " n"]) -> Float[Array, ""]:
    """Largest real part among the real eigenvalues (1/s)."""
    return jnp.max(jnp.where(_oscillatory(eigs), -jnp.inf, eigs.real))


def _no_grad(tree: PyTree) -> PyTree:
    return jtu.tree_map(lambda x: jax.lax.stop_gradient(x) if eqx.is_inexact_array(x) else x, tree)


def _eigvals(system, speed):
    return jnp.linalg.eigvals(system.state_matrix(speed))


def _bracket(system, lo, hi, n_grid: int, margin):
    """First grid interval [a, b] with margin(a) < 0 <= margin(b), and a status."""
    speeds = jnp.linspace(lo, hi, n_grid)

    def at(U):
        eigs = _eigvals(system, U)
        return margin(eigs), jnp.all(jnp.isfinite(eigs)), 1.0 + jnp.max(jnp.abs(eigs))

    g, finite, scale = jax.vmap(at)(speeds)
    unstable = g > _NOISE * scale
    crossing = unstable[1:] & ~unstable[:-1]
    k = jnp.argmax(crossing)
    status = jnp.where(
        ~jnp.all(finite),
        FlutterStatus.NON_FINITE,
        jnp.where(
            unstable[0],
            FlutterStatus.UNSTABLE_AT_MIN,
            jnp.where(jnp.any(crossing), FlutterStatus.FOUND, FlutterStatus.STABLE_IN_RANGE),
        ),
    )
    return speeds[k], speeds[k + 1], status


def _bisect(system, a, b, margin):
    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = margin(_eigvals(system, m)) < 0.0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    a, b = jax.lax.fori_loop(0, _BISECTIONS, body, (a, b))
    return 0.5 * (a + b)


def _critical_index(eigs):
    # The upper member (Im > 0) of the pair that crossed.
    upper = _oscillatory(eigs) & (eigs.imag > 0)
    return jnp.argmax(jnp.where(upper, eigs.real, -jnp.inf))


def _solve_crossing(system, a, b, bracketed):
    """Bisected speed, its state matrix and critical eigenvalue, and whether it is genuine."""
    U = _bisect(system, a, b, flutter_margin)
    A = system.state_matrix(U)
    eigs = jnp.linalg.eigvals(A)
    lam = eigs[_critical_index(eigs)]
    ok = (
        bracketed
        & _oscillatory(lam[None])[0]
        & (jnp.abs(lam.real) <= _CROSSING_TOL * (1.0 + jnp.max(jnp.abs(eigs))))
    )
    return U, A, lam, ok


@eqx.filter_custom_jvp
def _refine(system, a, b, bracketed):
    """Flutter speed (m/s) and frequency (rad/s) inside the bracket [a, b]; NaN (and NaN
    tangents) unless ``bracketed`` and the bisection ends on a genuine crossing."""
    U, _, lam, ok = _solve_crossing(system, a, b, bracketed)
    return jnp.where(ok, U, jnp.nan), jnp.where(ok, lam.imag, jnp.nan)


def _eigen_pair(A, lam):
    # Left and right null vectors of A - lam I from one SVD: robust even where other
    # eigenvalues (the Na copies of each lag pole) are nearly repeated.
    u, _, vh = jnp.linalg.svd(A - lam * jnp.eye(A.shape[0]))
    return u[:, -1], jnp.conj(vh[-1])


@_refine.def_jvp
def _refine_jvp(primals, tangents):
    system, a, b, bracketed = primals
    t_system = tangents[0]
    U, A, lam, ok = _solve_crossing(system, a, b, bracketed)
    # Off a genuine crossing the outputs are NaN, and so are their tangents.
    U = jnp.where(ok, U, jnp.nan)
    omega = jnp.where(ok, lam.imag, jnp.nan)
    w, v = _eigen_pair(A, lam)
    scale = jnp.vdot(w, v)

    def rayleigh(dA):
        return jnp.vdot(w, dA @ v) / scale

    dA_U = jax.jvp(system.state_matrix, (U,), (jnp.ones_like(U),))[1]
    dlam_U = rayleigh(dA_U)
    if t_system is None:
        return (U, omega), (jnp.zeros_like(U), jnp.zeros_like(omega))
    dA_p = eqx.filter_jvp(lambda s: s.state_matrix(U), (system,), (t_system,))[1]
    dlam_p = rayleigh(dA_p)
    dU = -dlam_p.real / dlam_U.real
    domega = dlam_p.imag + dlam_U.imag * dU
    return (U, omega), (dU, domega)


class CriticalPoint(eqx.Module):
    """Flutter and divergence of one linear system over one speed range."""

    flutter_speed: Float[Array, ""]
    """m/s; NaN unless ``flutter_status`` is FOUND. Differentiable (NaN gradient if not)."""
    flutter_frequency: Float[Array, ""]
    """rad/s at the flutter speed; NaN unless found. Differentiable."""
    flutter_status: Int[Array, ""]
    divergence_speed: Float[Array, ""]
    """m/s; NaN unless ``divergence_status`` is FOUND. Not differentiated (zero gradient)."""
    divergence_status: Int[Array, ""]


def critical_point(
    system: PyTree,
    speed_min: Float[Array, ""],
    speed_max: Float[Array, ""],
    n_speeds: int = 200,
) -> CriticalPoint:
    """Flutter (oscillatory crossing) and divergence (real crossing) in [min, max]."""
    lo = jnp.asarray(speed_min, float)
    hi = jnp.asarray(speed_max, float)
    frozen = _no_grad(system)
    a, b, f_status = _bracket(frozen, lo, hi, n_speeds, flutter_margin)
    bracketed = f_status == FlutterStatus.FOUND
    U, omega = _refine(system, jax.lax.stop_gradient(a), jax.lax.stop_gradient(b), bracketed)
    f_status = jnp.where(bracketed & jnp.isnan(U), FlutterStatus.NO_CROSSING, f_status)
    da, db, d_status = _bracket(frozen, lo, hi, n_speeds, divergence_margin)
    diverges = d_status == FlutterStatus.FOUND
    Ud = jax.lax.cond(
        diverges, lambda: _bisect(frozen, da, db, divergence_margin), lambda: jnp.nan * da
    )
    return CriticalPoint(
        flutter_speed=U,
        flutter_frequency=omega,
        flutter_status=f_status,
        divergence_speed=Ud,
        divergence_status=d_status,
    )


def _greedy_match(previous: Array, current: Array) -> Int[Array, " n"]:
    """perm with current[perm] closest to previous, pairs taken closest first.

    Greedy global-minimum matching rather than an optimal assignment: it is exact whenever
    branches are resolved by the speed step, runs under vmap/scan, and needs no scipy.
    """
    n = previous.shape[0]
    d = jnp.abs(previous[:, None] - current[None, :])

    def body(_, carry):
        d, perm = carry
        flat = jnp.argmin(d)
        i, j = flat // n, flat % n
        perm = perm.at[i].set(j)
        d = d.at[i, :].set(jnp.inf).at[:, j].set(jnp.inf)
        return d, perm

    _, perm = jax.lax.fori_loop(0, n, body, (d, jnp.zeros(n, dtype=int)))
    return perm


def track_modes(eigs: Complex[Array, "n_speeds n"]) -> Complex[Array, "n_speeds n"]:
    """Reorder each row so that column j follows one branch across the speeds.

    The first row is sorted by frequency; each later row is matched to a linear prediction
    from the two rows before it, so that crossing branches keep their identity.
    """
    first = eigs[0][jnp.lexsort((eigs[0].real, eigs[0].imag))]

    def step(carry, row):
        prev2, prev = carry
        guess = 2.0 * prev - prev2
        row = row[_greedy_match(guess, row)]
        return (prev, row), row

    _, rest = jax.lax.scan(step, (first, first), eigs[1:])
    return jnp.concatenate([first[None], rest], axis=0)


class Sweep(eqx.Module):
    """Eigenvalues over a speed grid, branch by branch."""

    speeds: Float[Array, " n_speeds"]
    """m/s."""
    eigenvalues: Complex[Array, "n_speeds n_states"]
    """1/s, tracked: column j is one branch."""

    @property
    def frequency_hz(self) -> Float[Array, "n_speeds n_states"]:
        return jnp.abs(self.eigenvalues.imag) / (2.0 * jnp.pi)

    @property
    def damping_ratio(self) -> Float[Array, "n_speeds n_states"]:
        """zeta = -Re(lambda)/|lambda| (the V-g plots show g = -2 zeta)."""
        return -self.eigenvalues.real / jnp.maximum(jnp.abs(self.eigenvalues), 1e-300)

    @property
    def oscillatory(self) -> Bool[Array, "n_speeds n_states"]:
        return _oscillatory(self.eigenvalues)


def _eigvals_over(system, speeds: Float[Array, " n_speeds"]) -> Complex[Array, "n_speeds n"]:
    return jax.vmap(lambda U: _eigvals(system, U))(speeds)


def eigen_sweep(system: PyTree, speeds: Float[Array, " n_speeds"]) -> Sweep:
    """Eigenvalues of ``system.state_matrix(U)`` for every U, vmapped, then tracked."""
    speeds = jnp.asarray(speeds, float)
    return Sweep(speeds=speeds, eigenvalues=track_modes(_eigvals_over(system, speeds)))


# ----------------------------------------------------------------------------------------
# The configuration-level API: validate in Python, then one jitted core.


class FlutterReport(eqx.Module):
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


def _is_concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jtu.tree_leaves(tree))


def _search_range(cfg, speed_min, speed_max):
    lo = cfg.flutter.speed_min if speed_min is None else speed_min
    hi = cfg.flutter.speed_max if speed_max is None else speed_max
    for key, v in (("--speed-min", lo), ("--speed-max", hi)):
        if _is_concrete(v) and not (jnp.isfinite(v) and v > 0):
            raise ValueError(f"{key} = {v} is invalid: must be a finite speed > 0 m/s")
    if _is_concrete((lo, hi)) and not lo < hi:
        raise ValueError(f"--speed-max = {hi} is invalid: must exceed --speed-min = {lo} m/s")
    return lo, hi


def _prepare(cfg, control):
    if _is_concrete(cfg):
        validate(cfg)
    check_control(cfg, control)


@eqx.filter_jit
def _critical_point_of(cfg, control: str, lo, hi):
    return critical_point(make_system(cfg, control), lo, hi, cfg.flutter.n_speeds)


def flutter_point(cfg, control: str = "none", *, speed_min=None, speed_max=None) -> CriticalPoint:
    """The (differentiable) critical point of ``cfg`` closed by ``control``.

    ``speed_min``/``speed_max`` default to the preset's search range ``cfg.flutter``.
    """
    _prepare(cfg, control)
    lo, hi = _search_range(cfg, speed_min, speed_max)
    # Floats become arrays so that new values reuse the compiled core (and can be traced).
    return _critical_point_of(
        as_arrays(cfg), control, jnp.asarray(lo, float), jnp.asarray(hi, float)
    )


def flutter(cfg, control: str = "none", *, speed_min=None, speed_max=None) -> FlutterReport:
    """Flutter and divergence speeds of a configuration, as plain numbers."""
    lo, hi = _search_range(cfg, speed_min, speed_max)
    _prepare(cfg, control)
    cp = _critical_point_of(
        as_arrays(cfg), control, jnp.asarray(lo, float), jnp.asarray(hi, float)
    )
    f_status = FlutterStatus(int(cp.flutter_status))
    d_status = FlutterStatus(int(cp.divergence_status))
    if FlutterStatus.NON_FINITE in (f_status, d_status):
        raise FloatingPointError(
            f"{STATUS_MESSAGES[FlutterStatus.NON_FINITE]} [{lo}, {hi}] m/s "
            "(the state matrix is singular or overflows there)"
        )
    found = f_status == FlutterStatus.FOUND
    return FlutterReport(
        control=control,
        flutter_speed_m_s=float(cp.flutter_speed) if found else None,
        flutter_frequency_hz=float(cp.flutter_frequency) / (2 * jnp.pi) if found else None,
        divergence_speed_m_s=(
            float(cp.divergence_speed) if d_status == FlutterStatus.FOUND else None
        ),
        found=bool(found),
        reason=STATUS_MESSAGES[f_status],
        divergence_reason=STATUS_MESSAGES[d_status],
        speed_min=float(lo),
        speed_max=float(hi),
    )


@eqx.filter_jit
def _speed_gradient(cfg, control: str, lo, hi):
    return eqx.filter_value_and_grad(
        lambda c: _critical_point_of(c, control, lo, hi).flutter_speed
    )(cfg)


def flutter_speed_gradient(cfg, control: str = "none", *, speed_min=None, speed_max=None):
    """Flutter speed (m/s) and its gradient as a Config-shaped pytree (exact, implicit)."""
    _prepare(cfg, control)
    lo, hi = _search_range(cfg, speed_min, speed_max)
    return _speed_gradient(as_arrays(cfg), control, jnp.asarray(lo, float), jnp.asarray(hi, float))


class Calibration(eqx.Module):
    """Result of :func:`calibrate_stiffness_factor`."""

    factor: float
    """F: multiply k_h, k_alpha, k_beta (and the hinge spring) of the base by this."""
    flutter_speed_m_s: float
    """Flutter speed of the scaled wing (the target, to solver precision)."""
    flutter_frequency_hz: float
    newton_steps: int
    initial_factor: float
    """The starting guess (target/U_f)^2 from the base wing's own flutter speed."""


@eqx.filter_jit
def _calibrate_newton(arrays, control: str, log_f0, lo0, hi0, target):
    def residual(log_f, _):
        s = jnp.exp(0.5 * log_f)
        system = make_system(scale_stiffness(arrays, s**2), control)
        cp = critical_point(system, lo0 * s, hi0 * s, arrays.flutter.n_speeds)
        return jnp.log(cp.flutter_speed) - jnp.log(target)

    sol = optx.root_find(
        residual, optx.Newton(rtol=1e-13, atol=1e-13), log_f0, max_steps=20, throw=False
    )
    return sol.value, sol.result, sol.stats["num_steps"]


def calibrate_stiffness_factor(cfg, target_speed: float, control: str = "none") -> Calibration:
    """F such that the wing with stiffnesses times F flutters at ``target_speed`` (m/s).

    Newton on log U_f(log F) = log target, with the exact implicit derivative of the flutter
    speed. For this model U_f is exactly proportional to sqrt(F), so the starting guess
    (target/U_f(1))^2 is already the answer and Newton confirms it in one or two steps; the
    base search range is scaled by sqrt(F) to follow the flutter point.
    """
    check_target_speed(target_speed)
    base = flutter(cfg, control)
    if not base.found:
        raise ValueError(
            f"calibrate: the base configuration has no flutter in [{base.speed_min}, "
            f"{base.speed_max}] m/s ({base.reason}); widen --speed-min/--speed-max"
        )
    F0 = (target_speed / base.flutter_speed_m_s) ** 2
    lo0, hi0 = base.speed_min, base.speed_max
    log_f, result, steps = _calibrate_newton(
        as_arrays(cfg), control, jnp.log(F0), lo0, hi0, jnp.asarray(float(target_speed))
    )
    if result != optx.RESULTS.successful:
        raise FloatingPointError(f"calibrate: Newton did not converge ({result})")
    F = float(jnp.exp(log_f))
    check = flutter(
        scale_stiffness(cfg, F), control, speed_min=lo0 * F**0.5, speed_max=hi0 * F**0.5
    )
    return Calibration(
        factor=F,
        flutter_speed_m_s=check.flutter_speed_m_s,
        flutter_frequency_hz=check.flutter_frequency_hz,
        newton_steps=int(steps),
        initial_factor=float(F0),
    )


@eqx.filter_jit
def _system_of(cfg, control: str):
    return make_system(cfg, control)


_eigs_of = eqx.filter_jit(_eigvals_over)


_track_jit = jax.jit(track_modes)


def check_devices(devices) -> None:
    """ValueError unless ``devices`` is a count of visible JAX devices."""
    available = len(jax.devices())
    if isinstance(devices, bool) or not isinstance(devices, int) or not 1 <= devices <= available:
        raise ValueError(
            f"--devices = {devices} is invalid: must be an integer in [1, {available}] "
            "(the JAX devices visible to this process)"
        )


def check_target_speed(target_speed) -> None:
    if not (np.isfinite(target_speed) and target_speed > 0):
        raise ValueError(
            f"--target-flutter-speed = {target_speed} is invalid: must be a finite speed > 0 m/s"
        )


def sweep(cfg, speeds, control: str = "none", *, devices: int = 1) -> Sweep:
    """Tracked eigenvalues of ``cfg`` closed by ``control`` at each speed (m/s).

    With ``devices`` > 1 the speed grid is sharded across that many JAX devices (padded to
    a multiple of them); the eigen-solves are independent, so XLA partitions the vmap.
    """
    _prepare(cfg, control)
    speeds = jnp.asarray(speeds, float)
    if speeds.ndim != 1 or speeds.shape[0] < 2:
        raise ValueError("--speeds: need at least two speeds (MIN MAX N with N >= 2)")
    if not bool(jnp.all(jnp.isfinite(speeds)) & jnp.all(speeds >= 0)):
        raise ValueError("--speeds: every speed must be finite and >= 0 m/s")
    check_devices(devices)
    n = speeds.shape[0]
    grid = speeds
    if devices > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        grid = jnp.concatenate([speeds, jnp.full(((-n) % devices,), speeds[-1])])
        mesh = Mesh(jax.devices()[:devices], ("speed",))
        grid = jax.device_put(grid, NamedSharding(mesh, PartitionSpec("speed")))
    # The system is assembled unsharded: only the eigen-solves are spread over devices (the
    # replicated assembly inside a sharded program deadlocked on multi-device CPU).
    system = _system_of(as_arrays(cfg), control)
    eigs = jax.device_get(_eigs_of(system, grid))[:n]
    if not np.all(np.isfinite(eigs)):
        raise FloatingPointError(
            "sweep: non-finite eigenvalues (singular or overflowing state matrix)"
        )
    return Sweep(speeds=speeds, eigenvalues=_track_jit(jnp.asarray(eigs)))
