"""Theodorsen's unsteady thin-airfoil theory with a trailing-edge flap (Eq. 11-16).

Loads are written on the left-hand side of the equations of motion, per unit span, on the
section coordinates (h, alpha, beta) with h positive down (docs/conventions.md §1, §3):

    Ma qdd + U Ca qd + U^2 Ka q + rho U b R C(s) r = 0,   r = S1 . qd + U S2 . q

The lift deficiency C(s) is R.T. Jones' two-pole approximation with the coefficients that
Eq. 14 prints (0.0075, 0.1005; poles 0.0455, 0.3 in units of U/b); it gives C(0) = 0.99984
rather than 1 because the paper rounds 0.165 x 0.0455 = 0.0075075 to 0.0075.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Complex, Float

from ..params import Wing

__all__ = [
    "JONES_POLES",
    "JONES_WEIGHTS",
    "TFunctions",
    "t_functions",
    "SectionAero",
    "section_aero",
    "jones_lift_deficiency",
]

JONES_POLES = (0.0455, 0.3)
"""p_1, p_2 of Eq. 14, in units of U/b."""
JONES_WEIGHTS = (0.0075, 0.1005)
"""z_1, z_2 of Eq. 14, in units of U/b."""


class TFunctions(NamedTuple):
    T1: Array
    T3: Array
    T4: Array
    T5: Array
    T7: Array
    T8: Array
    T9: Array
    T10: Array
    T11: Array
    T12: Array
    T13: Array
    T15: Array
    T16: Array
    T17: Array
    T18: Array


def t_functions(a: Array, c: Array) -> TFunctions:
    """Theodorsen's geometric functions of the hinge position c (and a for T9, T13...)."""
    s = jnp.sqrt(1.0 - c**2)
    ac = jnp.arccos(c)
    T1 = -(2.0 + c**2) * s / 3.0 + c * ac
    T3 = (
        -(1.0 / 8.0 + c**2) * ac**2
        + c * s * ac * (7.0 + 2.0 * c**2) / 4.0
        - (1.0 - c**2) * (5.0 * c**2 + 4.0) / 8.0
    )
    T4 = -ac + c * s
    T5 = -(1.0 - c**2) - ac**2 + 2.0 * c * s * ac
    T7 = -(1.0 / 8.0 + c**2) * ac + c * s * (7.0 + 2.0 * c**2) / 8.0
    T8 = -s * (2.0 * c**2 + 1.0) / 3.0 + c * ac
    T9 = (s**3 / 3.0 + a * T4) / 2.0
    T10 = s + ac
    T11 = ac * (1.0 - 2.0 * c) + s * (2.0 - c)
    T12 = s * (2.0 + c) - ac * (2.0 * c + 1.0)
    T13 = (-T7 - (c - a) * T1) / 2.0
    T15 = T4 + T10
    T16 = T1 - T8 - (c - a) * T4 + T11 / 2.0
    T17 = -2.0 * T9 - T1 + T4 * (a - 0.5)
    T18 = T5 - T4 * T10
    return TFunctions(T1, T3, T4, T5, T7, T8, T9, T10, T11, T12, T13, T15, T16, T17, T18)


class SectionAero(eqx.Module):
    """Per-unit-span aerodynamic operators of one section, speed factored out."""

    mass: Float[Array, "3 3"]
    """Ma (apparent mass), kg."""
    damping: Float[Array, "3 3"]
    """Ca + Cc, multiplied by U."""
    stiffness: Float[Array, "3 3"]
    """Ka + Kc, multiplied by U^2."""
    lag_load: Float[Array, "3 2"]
    """H = rho R z^T: load of the lag states, entering the left-hand side times U^2."""
    circulatory: Float[Array, " 3"]
    """R: how the circulatory lift rho U b R C(s) r distributes over (h, alpha, beta)."""
    downwash_rate: Float[Array, " 3"]
    """S1: r = S1 . qd_s + U S2 . q_s."""
    downwash_disp: Float[Array, " 3"]
    """S2."""
    poles: Float[Array, " 2"]
    """Jones poles divided by b, 1/m: the lag states decay at U * poles."""


def section_aero(wing: Wing, density: Array) -> SectionAero:
    """Ma, Ca, Ka of Eq. 17 and the circulatory part split by the Jones approximation."""
    b, a, c, rho = wing.semichord, wing.elastic_axis, wing.hinge, density
    t = t_functions(a, c)
    pi = jnp.pi
    q = rho * b**2
    Ma = q * jnp.array(
        [
            [pi, -pi * b * a, -t.T1 * b],
            [-pi * b * a, pi * b**2 * (1.0 / 8.0 + a**2), 2.0 * t.T13 * b**2],
            [-t.T1 * b, 2.0 * t.T13 * b**2, -t.T3 * b**2 / pi],
        ]
    )
    Ca = q * jnp.array(
        [
            [0.0, pi, -t.T4],
            [0.0, pi * b * (0.5 - a), t.T16 * b],
            [0.0, t.T17 * b, -t.T4 * t.T11 * b / (2.0 * pi)],
        ]
    )
    Ka = q * jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, t.T15], [0.0, 0.0, t.T18 / pi]])
    R = jnp.array([2.0 * pi, -2.0 * pi * b * (0.5 + a), t.T12 * b])
    S1 = jnp.array([1.0, b * (0.5 - a), t.T11 * b / (2.0 * pi)])
    S2 = jnp.array([0.0, 1.0, t.T10 / pi])
    Cc = 0.5 * rho * b * jnp.outer(R, S1)
    Kc = 0.5 * rho * b * jnp.outer(R, S2)
    H = rho * jnp.outer(R, jnp.asarray(JONES_WEIGHTS))
    return SectionAero(
        mass=Ma,
        damping=Ca + Cc,
        stiffness=Ka + Kc,
        lag_load=H,
        circulatory=R,
        downwash_rate=S1,
        downwash_disp=S2,
        poles=jnp.asarray(JONES_POLES) / b,
    )


def jones_lift_deficiency(k: Float[Array, " n"]) -> Complex[Array, " n"]:
    """C(ik) of the Jones approximation at reduced frequency k = omega b / U."""
    ik = 1j * jnp.asarray(k)
    p1, p2 = JONES_POLES
    z1, z2 = JONES_WEIGHTS
    return 0.5 + z1 / (ik + p1) + z2 / (ik + p2)
