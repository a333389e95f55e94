"""Modified Bouc-Wen MR dampers on the aileron hinge (docs/conventions.md §6; Spencer et al.
1997 as used by Hu & Zhou 2007, Eq. 22), with their first-order current driver. SI units.

    f    = c0(u) xdot + alpha(u) z                       (N)
    zdot = -gamma |xdot| z |z|^(n-1) - beta xdot |z|^n + A xdot
    udot = -eta (u - v)
    alpha(u) = alpha_a + alpha_b u,   c0(u) = c0a + c0b u

x is the damper stroke (m), z the evolutionary (hysteretic) variable (m), u the filtered
voltage (V, a state) and v the command voltage (V). The parameters are the
:class:`~harwing_jax.params.MRDamper` pytree, already in SI (the paper's cm-based values are
converted once, in :func:`~harwing_jax.params.mr_from_paper_units`).

Linkage (docs/conventions.md §6): damper j acts through an equivalent lever arm r_D, so its
stroke is x = r_D beta(y_Dj), its stroke rate r_D beta_dot, and the hinge moment it puts on
the aileron is -r_D f (N m, trailing edge down): the same sign as a viscous damper's
-C beta_dot, which it becomes for z = 0 with C = r_D^2 c0.

The bound on z (:func:`saturation_z`). With s = sgn(z xdot),
d|z|/dt = |xdot| s [A - |z|^n (gamma s + beta)]. On loading (s = +1) |z| shrinks exactly
when |z| >= z_u = (A/(gamma + beta))^(1/n); on unloading (s = -1) at |z| = z_u,
d|z|/dt = -|xdot| A 2 gamma/(gamma + beta), which is <= 0 iff gamma >= 0. So |z| <= z_u is
forward invariant iff A > 0, gamma >= 0 and gamma + beta > 0 ("gamma >= |beta|" is
sufficient, not necessary); otherwise no finite bound exists. z_u is approached, never
reached: for n = 2 a loading branch is z = z_u tanh(A x/z_u + c), saturated within a few
z_u/A of stroke (37 micrometres for the paper's values, z_u = 4.47 mm).

Stiffness: near saturation d zdot/dz = -n (gamma + beta) z_u^(n-1) |xdot| (-5.4e4 |xdot| 1/s
here), so an explicit solver runs on its stability limit at large stroke rates; see
:mod:`harwing_jax.simulate.damper_loop` for the measured solver choice.

All functions are elementwise: they broadcast over a leading ``n_dampers`` axis, with scalar
or per-damper parameters.
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..params import MRDamper
from .base import AbstractHingeDevice

__all__ = [
    "MRHingeDamper",
    "force",
    "hinge_moment_of_force",
    "hysteretic_stiffness",
    "saturation_z",
    "smooth_abs",
    "stroke_of_deflection",
    "u_rate",
    "viscous_coefficient",
    "z_rate",
]


def viscous_coefficient(mr: MRDamper, u: Float[ArrayLike, "*d"]) -> Float[Array, "*d"]:
    """c0(u) = c0a + c0b u, N s/m."""
    return mr.c0a + mr.c0b * jnp.asarray(u)


def hysteretic_stiffness(mr: MRDamper, u: Float[ArrayLike, "*d"]) -> Float[Array, "*d"]:
    """alpha(u) = alpha_a + alpha_b u, N/m."""
    return mr.alpha_a + mr.alpha_b * jnp.asarray(u)


def force(
    mr: MRDamper,
    xdot: Float[ArrayLike, "*d"],
    z: Float[ArrayLike, "*d"],
    u: Float[ArrayLike, "*d"],
) -> Float[Array, "*d"]:
    """Damper force f = c0(u) xdot + alpha(u) z, N (resisting a positive stroke rate)."""
    return viscous_coefficient(mr, u) * jnp.asarray(xdot) + hysteretic_stiffness(mr, u) * z


def _abs_pow(z: Float[Array, "*d"], k: int) -> Float[Array, "*d"]:
    # An integer power (lax.integer_pow) has the derivative k |z|^(k-1) sgn z, finite at
    # z = 0; a float exponent would go through log|z| and give NaN there.
    if k == 0:
        return jnp.ones_like(z)
    return jax.lax.integer_pow(jnp.abs(z), k)


def smooth_abs(
    xdot: Float[ArrayLike, "*d"], width: Float[ArrayLike, ""] | None = None
) -> Float[Array, "*d"]:
    """|xdot|, or with a ``width`` (m/s) xdot tanh(xdot / width): infinitely differentiable,
    zero at xdot = 0 (so z does not creep at standstill, as sqrt(xdot^2 + w^2) would make it),
    and within 2 |xdot| exp(-2 |xdot| / width) of |xdot|."""
    xdot = jnp.asarray(xdot)
    if width is None:
        return jnp.abs(xdot)
    return xdot * jnp.tanh(xdot / width)


def z_rate(
    mr: MRDamper,
    xdot: Float[ArrayLike, "*d"],
    z: Float[ArrayLike, "*d"],
    rate_width: Float[ArrayLike, ""] | None = None,
) -> Float[Array, "*d"]:
    """dz/dt = -gamma |xdot| z |z|^(n-1) - beta xdot |z|^n + A xdot, m/s; with a
    ``rate_width`` (m/s) |xdot| is :func:`smooth_abs` (None: exact)."""
    xdot = jnp.asarray(xdot)
    z = jnp.asarray(z)
    return (
        -mr.gamma * smooth_abs(xdot, rate_width) * z * _abs_pow(z, mr.n - 1)
        - mr.beta * xdot * _abs_pow(z, mr.n)
        + mr.A * xdot
    )


def u_rate(
    mr: MRDamper, u: Float[ArrayLike, "*d"], v: Float[ArrayLike, "*d"]
) -> Float[Array, "*d"]:
    """du/dt = -eta (u - v), V/s: the current driver's first-order lag."""
    return -mr.eta * (jnp.asarray(u) - jnp.asarray(v))


def saturation_z(mr: MRDamper) -> Float[Array, "*d"]:
    """z_u = (A/(gamma + beta))^(1/n), m: |z| <= z_u is forward invariant (from
    |z(0)| <= z_u) iff A > 0, gamma >= 0 and gamma + beta > 0 (module docstring); +inf where
    those fail, since then no finite bound exists."""
    A = jnp.asarray(mr.A)
    gamma = jnp.asarray(mr.gamma)
    gb = gamma + jnp.asarray(mr.beta)
    ok = (A > 0) & (gamma >= 0) & (gb > 0)
    # Both sides of the where guarded, so that the unused one gives no NaN gradient.
    ratio = jnp.where(ok, A, 1.0) / jnp.where(ok, gb, 1.0)
    return jnp.where(ok, ratio ** (1.0 / mr.n), jnp.inf)


def stroke_of_deflection(
    lever_arm: Float[ArrayLike, "*d"], deflection: Float[ArrayLike, "*d"]
) -> Float[Array, "*d"]:
    """Damper stroke x = r_D beta, m (beta in rad); the same map takes beta_dot to xdot."""
    return jnp.asarray(lever_arm) * jnp.asarray(deflection)


def hinge_moment_of_force(
    lever_arm: Float[ArrayLike, "*d"], f: Float[ArrayLike, "*d"]
) -> Float[Array, "*d"]:
    """Hinge moment -r_D f, N m (trailing edge down), of a damper force f (N)."""
    return -jnp.asarray(lever_arm) * jnp.asarray(f)


class MRHingeDamper(AbstractHingeDevice):
    """A Bouc-Wen MR damper at each station, linked to the hinge by the lever arm r_D.

    States per damper (columns): 0 the evolutionary variable z (m), 1 the filtered voltage u
    (V). The command is the voltage v (V), clipped to [0, mr.v_max]: the driver can deliver
    neither a negative voltage nor more than its maximum. It enters only du/dt, so the
    moment does not depend on it at the same instant (no feedthrough). Nonlinear: there are
    no linear gains, and only the time domain can judge it.
    """

    mr: MRDamper
    """Bouc-Wen parameters, SI (one set for every damper, or per-damper arrays)."""
    lever_arm: Float[ArrayLike, "*d"]
    """r_D, m: stroke x = r_D beta, hinge moment -r_D f (scalar or one per damper)."""
    rate_width: Float[ArrayLike, ""] | None = None
    """m/s: smooths the stick-slip kink |xdot| of the z equation (:func:`smooth_abs`) for
    gradients; None (the default) is the exact Bouc-Wen model."""

    n_states: ClassVar[int] = 2
    feedthrough: ClassVar[bool] = False

    def moment(self, deflection, rate, state, command):
        xdot = stroke_of_deflection(self.lever_arm, rate)
        f = force(self.mr, xdot, state[:, 0], state[:, 1])
        return hinge_moment_of_force(self.lever_arm, f)

    def state_rate(self, deflection, rate, state, command):
        xdot = stroke_of_deflection(self.lever_arm, rate)
        v = jnp.clip(command, 0.0, self.mr.v_max)
        dz = z_rate(self.mr, xdot, state[:, 0], self.rate_width)
        du = u_rate(self.mr, state[:, 1], v)
        return jnp.stack([dz, du], axis=-1)
