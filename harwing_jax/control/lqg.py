"""LQR and Kalman designs on the aeroelastic plant, the LQG controller, and the passive fit.

The designs of docs/conventions.md §7 (paper Eq. 23-26), on the plant at the design airspeed
U_d, with the damper hinge moments u (N m, trailing edge down) as inputs:

- **LQR**: minimise the integral of X^T Q X + u^T R u with Q = ``state_weight`` times
  blkdiag(K_s, M_s, 0) (twice the structural energy, :meth:`Plant.structural_energy_weight`)
  and R = ``input_weight`` I; u = -K X.
- **Kalman-Bucy filter**: y = C X + v with the sensors of §7 (C =
  :meth:`Plant.measurement`: tip plunge, tip pitch, aileron at each damper), process noise
  w at the damper inputs, X' = A X + B_D (u + w), with intensities W = ``process_noise`` I and
  V = ``measurement_noise`` I; xhat' = A xhat + B_D u + L (y - C xhat).
- **LQG**: u = -K xhat. By the separation principle its closed loop at U = U_d has the
  eigenvalues of A - B_D K and of A - L C.

Only ratios matter: scaling Q and R together scales the Riccati solution and leaves K
unchanged, and likewise W and V for L. ``control.design_speed`` fixes U_d; left unset (NaN)
the design is scheduled on the airspeed, U_d = U.

**Which lag realization.** The controller is designed on whatever plant it is handed, and
the analyses hand it the plant with modal lag states (16 states for the paper's wing against
48; see :mod:`harwing_jax.model.aeroelastic`). That loses nothing: the strip lag states map
onto the modal ones by a matrix P with P A_s = A_m P, P B_s = B_m, C_s = C_m P and
Q_s = P^T Q_m P (Q weighs only q and qdot), whose kernel holds only the silent, stable lag
poles. Then X_s = P^T X_m P solves the strip CARE, so K_s = K_m P, and P P_s P^T solves the
modal filter Riccati equation, so P L_s = L_m: the two LQG controllers are the same map from
y to u, and their closed loops differ only by the silent lag poles (now once in the plant and
once in the estimator). The modal design costs about (16/48)^3 = 1/27 of the strip one, which
counts because a scheduled design is solved at every probe of a flutter search.

**Failures.** :func:`lqr_design` and :func:`kalman_design` return the gain with its
:class:`~harwing_jax.control.riccati.CareInfo`, whose ``status`` is ``Status.FOUND`` or
``Status.DESIGN_FAILED``; a failed design's gain is NaN. :meth:`LQG.at_speed` turns the gains
of a failed design into NaN, so that inside a flutter search the failure shows as a
non-finite state matrix (a NON_FINITE status, exit code 3 on the command line) and never as a
wrong flutter speed. :func:`lqr_gain`, :func:`kalman_gain` and :func:`design_lqg` are the public
boundary: they check the values a user gives (ValueError naming ``control.<key>``), run one
compiled program and, with ``throw=True`` (their default), raise at run time
(``equinox.EquinoxRuntimeError``) with a message that says which design failed and why; with
``throw=False`` the failed gains come back NaN.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jaxtyping import Array, Bool, Float

from ..model import Plant
from ..params import Control
from ..rules import Real, is_host_value, rule_of, unit_of
from .base import AbstractController, LinearController
from .riccati import CareInfo, error_if_failed, kalman, lqr

__all__ = [
    "FixedLQG",
    "LQG",
    "ViscousFit",
    "design_lqg",
    "design_speed",
    "fit_viscous",
    "kalman_design",
    "kalman_gain",
    "lqr_design",
    "lqr_gain",
]


def design_speed(control: Control, speed: Float[Array, ""]) -> Float[Array, ""]:
    """U_d (m/s): ``control.design_speed`` when set, else ``speed`` (scheduled)."""
    fixed = jnp.asarray(control.design_speed, dtype=float)
    return jnp.where(jnp.isnan(fixed), jnp.asarray(speed, dtype=float), fixed)


# ------------------------------------------------------------------ traceable designs


_LQR_FAILED = "control: the LQR design failed"
_KALMAN_FAILED = "control: the Kalman filter design failed"


def _outcome(gain: Array, info: CareInfo, what: str, throw: bool) -> tuple[Array, CareInfo]:
    """The gain, NaN if the design failed; with ``throw`` the program raises there instead."""
    gain = jnp.where(info.ok, gain, jnp.nan)
    return (error_if_failed(gain, info, what) if throw else gain), info


def lqr_design(
    plant: Plant, speed: Float[Array, ""], control: Control, *, throw: bool = False
) -> tuple[Float[Array, "n_dampers n_states"], CareInfo]:
    """The LQR gain K (u = -K X, N m per unit state) at U_d, and the Riccati diagnostics
    (``info.status``). A failed design's gain is NaN; with ``throw`` the program raises at
    run time instead ("control: the LQR design failed: ..."). Differentiable in the plant,
    the speed and the weights."""
    A = plant.state_matrix(design_speed(control, speed))
    Q = control.state_weight * plant.structural_energy_weight()
    R = control.input_weight * jnp.eye(plant.n_dampers)
    return _outcome(*lqr(A, plant.inputs, Q, R), _LQR_FAILED, throw)


def kalman_design(
    plant: Plant, speed: Float[Array, ""], control: Control, *, throw: bool = False
) -> tuple[Float[Array, "n_states n_outputs"], CareInfo]:
    """The Kalman-Bucy gain L at U_d (process noise at the damper inputs), and the Riccati
    diagnostics; failures as in :func:`lqr_design` ("control: the Kalman filter design
    failed: ..."). Differentiable like :func:`lqr_design`."""
    A = plant.state_matrix(design_speed(control, speed))
    C = plant.measurement()
    V = control.measurement_noise * jnp.eye(C.shape[0])
    return _outcome(*kalman(A, C, plant.inputs, control.process_noise, V), _KALMAN_FAILED, throw)


# ------------------------------------------------------------------ controllers


class FixedLQG(AbstractController):
    """An LQG controller with its design done: gains and estimator model as arrays.

    Its states are the estimate xhat of the plant state (the plant's layout); it commands
    the desired hinge moments -K xhat (N m), which an ideal actuator applies as they are and a
    semi-active law (clipped-optimal) reads through :meth:`desired_moment`.
    """

    gain: Float[Array, "n_dampers n_states"]
    """K: desired hinge moment (N m) per unit of each state."""
    estimator_gain: Float[Array, "n_states n_outputs"]
    """L: estimator correction per unit of each sensor's innovation (m or rad)."""
    model_state: Float[Array, "n_states n_states"]
    """A of the estimator's model: As at the design speed, 1/s."""
    model_input: Float[Array, "n_states n_dampers"]
    """B_D of the estimator's model: state rates per N m of hinge moment."""
    model_output: Float[Array, "n_outputs n_states"]
    """C of the estimator's model: the sensors (docs/conventions.md §7)."""

    reads_moment: ClassVar[bool] = False

    def n_states(self, plant):
        return self.gain.shape[1]

    def desired_moment(self, plant, speed, x, state):
        """f_c = -K xhat: the hinge moments (N m) the LQG law asks for."""
        return -self.gain @ state

    def command(self, plant, speed, x, state, moment):
        return self.desired_moment(plant, speed, x, state)

    def state_rate(self, plant, speed, x, state, moment):
        # The sensors read the plant in the loop; the prediction uses the estimator's model.
        innovation = plant.measure(x) - self.model_output @ state
        return (
            self.model_state @ state + self.model_input @ moment + self.estimator_gain @ innovation
        )

    def linear(self, plant, speed):
        LC = self.estimator_gain @ self.model_output
        return LinearController(
            A=self.model_state - LC,
            Bx=self.estimator_gain @ plant.measurement(),
            Bu=self.model_input,
            C=-self.gain,
            Dx=jnp.zeros((self.gain.shape[0], plant.n_states)),
        )


class LQG(AbstractController):
    """The LQG controller (Eq. 23), designed from ``weights`` on the plant it is used with,
    at ``weights.design_speed`` or (unset) at the airspeed of each evaluation.

    Scheduled, every method designs it afresh at the speed it is given (two Riccati
    equations): a scheduled gain is a function of the speed. With a design speed the design
    is the same at every speed, so :meth:`around` makes it once, when the loop is built, and
    the flutter search reuses it at each of its speeds. A time-domain run should call
    :meth:`at_speed` once and integrate the :class:`FixedLQG`.
    """

    weights: Control
    """State and input weights, noise intensities, design speed."""
    fixed: FixedLQG | None = None
    """The design at ``weights.design_speed``, made by :meth:`around`; None: designed at
    every call (also when the design speed is unset, whatever this holds)."""

    reads_moment: ClassVar[bool] = False

    @classmethod
    def around(cls, plant: Plant, weights: Control) -> LQG:
        """The controller for ``plant`` with its fixed design (if any) made once, here."""
        u_d = jnp.asarray(weights.design_speed, dtype=float)

        def design():
            return cls(weights).design(plant, u_d)[0]

        def unused():  # scheduled (NaN): zeros of the design's shapes keep one tree structure
            return jtu.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(design))

        return cls(weights, jax.lax.cond(jnp.isnan(u_d), unused, design))

    def n_states(self, plant):
        return plant.n_states

    def design(
        self, plant: Plant, speed: Float[Array, ""], *, throw: bool = False
    ) -> tuple[FixedLQG, CareInfo, CareInfo]:
        """(controller, LQR diagnostics, Kalman diagnostics) at ``speed``: the controller's
        gains are NaN if either Riccati solve failed; with ``throw`` the program raises at
        run time instead, naming the design that failed."""
        K, lqr_info = lqr_design(plant, speed, self.weights, throw=throw)
        L, kalman_info = kalman_design(plant, speed, self.weights, throw=throw)
        ok = lqr_info.ok & kalman_info.ok
        fixed = FixedLQG(
            gain=jnp.where(ok, K, jnp.nan),
            estimator_gain=jnp.where(ok, L, jnp.nan),
            model_state=plant.state_matrix(design_speed(self.weights, speed)),
            model_input=plant.inputs,
            model_output=plant.measurement(),
        )
        return fixed, lqr_info, kalman_info

    def at_speed(self, plant, speed) -> FixedLQG:
        """The design at ``speed``, its gains NaN if either Riccati solve failed."""
        if self.fixed is None:
            return self.design(plant, speed)[0]
        scheduled = jnp.isnan(jnp.asarray(self.weights.design_speed, dtype=float))
        fixed = self.fixed
        return jax.lax.cond(scheduled, lambda: self.design(plant, speed)[0], lambda: fixed)

    def desired_moment(self, plant, speed, x, state):
        """f_c = -K xhat (N m) of the design at ``speed``; see :meth:`FixedLQG.desired_moment`."""
        return self.at_speed(plant, speed).desired_moment(plant, speed, x, state)

    def command(self, plant, speed, x, state, moment):
        return self.at_speed(plant, speed).command(plant, speed, x, state, moment)

    def state_rate(self, plant, speed, x, state, moment):
        return self.at_speed(plant, speed).state_rate(plant, speed, x, state, moment)

    def linear(self, plant, speed):
        return self.at_speed(plant, speed).linear(plant, speed)


# ------------------------------------------------------------------ public boundary


def _checked_control(control: Control) -> Control:
    """ValueError naming ``control.<key>`` and its range (host values; JAX arrays are left to
    the program, where a bad one fails the design); every leaf a float64 array after."""
    if not isinstance(control, Control):
        raise ValueError(f"control: expected a harwing_jax Control, got {type(control).__name__}")
    for f in dataclasses.fields(control):
        value = getattr(control, f.name)
        if not is_host_value(value):
            continue
        if f.name == "design_speed" and math.isnan(float(np.asarray(value))):
            continue  # NaN: scheduled
        rule_of(f).check(f"control.{f.name}", value, unit_of(f))
    return jtu.tree_map(lambda x: jnp.asarray(x, dtype=float), control)


def _checked_speed(plant: Plant, speed) -> Array:
    if not isinstance(plant, Plant):
        raise ValueError(f"plant: expected a harwing_jax Plant, got {type(plant).__name__}")
    if plant.n_dampers < 1:
        raise ValueError("dampers.positions is empty: the design needs at least one damper")
    if is_host_value(speed):
        # > 0: at U = 0 the lag poles sit at the origin, unweighted, with no stabilising
        # solution.
        Real(gt=0).check("speed", speed, "m/s")
    return jnp.asarray(speed, dtype=float)


_lqr_design = eqx.filter_jit(lqr_design)
_kalman_design = eqx.filter_jit(kalman_design)


def lqr_gain(
    plant: Plant, speed: Float[Array, ""], control: Control, *, throw: bool = True
) -> Float[Array, "n_dampers n_states"]:
    """The LQR gain K (u = -K X; docs/conventions.md §7) at ``control.design_speed``, or at
    ``speed`` (m/s) when that is unset.

    If the Riccati equation has no stabilising solution: with ``throw`` (the default) an
    ``equinox.EquinoxRuntimeError`` "control: the LQR design failed: <why>" at run time;
    without, NaN gains (:func:`lqr_design` gives the status with them)."""
    control = _checked_control(control)
    speed = _checked_speed(plant, speed)
    return _lqr_design(plant, speed, control, throw=throw)[0]


def kalman_gain(
    plant: Plant, speed: Float[Array, ""], control: Control, *, throw: bool = True
) -> Float[Array, "n_states n_outputs"]:
    """The Kalman-Bucy gain L (docs/conventions.md §7) at the design speed; failures as in
    :func:`lqr_gain` ("control: the Kalman filter design failed: <why>")."""
    control = _checked_control(control)
    speed = _checked_speed(plant, speed)
    return _kalman_design(plant, speed, control, throw=throw)[0]


@eqx.filter_jit
def _lqg_design(plant, speed, control, throw):
    return LQG(weights=control).design(plant, speed, throw=throw)[0]


def design_lqg(
    plant: Plant, speed: Float[Array, ""], control: Control, *, throw: bool = True
) -> FixedLQG:
    """The LQG controller (Eq. 23) designed at the design speed, as a :class:`FixedLQG`;
    failures as in :func:`lqr_gain`, the message naming the design that failed (NaN gains
    with ``throw=False``; :meth:`LQG.design` gives both statuses with them)."""
    control = _checked_control(control)
    speed = _checked_speed(plant, speed)
    return _lqg_design(plant, speed, control, throw)


# ------------------------------------------------------------------ Eq. 26


class ViscousFit(eqx.Module):
    """The viscous hinge dampers closest to a full-state gain (Eq. 26)."""

    size: Float[Array, " n_dampers"]
    """C_D >= 0 of each damper, N m s/rad: the best passive dampers."""
    least_squares: Float[Array, " n_dampers"]
    """The unconstrained minimiser, N m s/rad; negative where the gain feeds energy in."""

    @property
    def clipped(self) -> Bool[Array, " n_dampers"]:
        """Dampers whose unconstrained fit was negative (their ``size`` is 0)."""
        return self.least_squares < 0


def fit_viscous(plant: Plant, gain: Float[Array, "n_dampers n_states"]) -> ViscousFit:
    """Viscous damper sizes C_D minimising ||K - diag(C_D) R_D||_F^2 (Eq. 26).

    A passive damper j applies u_j = -C_Dj beta_dot(y_Dj) = -C_Dj (R_D X)_j, with R_D =
    :meth:`Plant.damper_rate` (Eq. 25's selector read modally), so its gain row is C_Dj times
    row j of R_D. The objective is a sum of one quadratic per damper, minimised in closed form
    by C_Dj = <K_j, r_j> / <r_j, r_j> (K_j, r_j the rows). Only the hinge-rate columns of K
    enter, which are the same in either lag realization.

    **Negative sizes.** A negative minimiser means the LQR law pushes the aileron along its
    motion at that station, feeding energy in: no passive damper does that. Because the
    objective separates by damper and each term is convex in its C_Dj, the optimum over
    C_D >= 0 is exactly max(C_Dj, 0), damper by damper. :attr:`ViscousFit.size` is that
    optimum, :attr:`ViscousFit.least_squares` the unconstrained value and
    :attr:`ViscousFit.clipped` flags the dampers where the two differ: a clipped damper is
    one the fit says to leave out, and a caller must report it, not treat the fit as Eq. 26's.
    A station where the aileron does not move (r_j = 0) gets C_Dj = 0 (any value fits).
    """
    if not isinstance(plant, Plant):
        raise ValueError(f"plant: expected a harwing_jax Plant, got {type(plant).__name__}")
    gain = jnp.asarray(gain, dtype=float)
    expected = (plant.n_dampers, plant.n_states)
    if gain.shape != expected:
        raise ValueError(f"gain: must have shape {expected} (dampers, states), got {gain.shape}")
    rows = plant.damper_rate()
    norm2 = jnp.sum(rows * rows, axis=1)
    moving = norm2 > 0
    c = jnp.where(moving, jnp.sum(gain * rows, axis=1) / jnp.where(moving, norm2, 1.0), 0.0)
    return ViscousFit(size=jnp.maximum(c, 0.0), least_squares=c)
