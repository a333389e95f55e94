"""The aeroelastic plant: As(U) of Eq. 17-21, its damper inputs, outputs and state layout.

State X = [q, qd, xa_1, ..., xa_Na] with two Jones lag states per strip:

    M qdd + (C_s + U C_a) qd + (K_s + U^2 K_a) q = -U^2 sum_i G_i xa_i + B_q u
    xa_i' = -U P xa_i + {1,1} (S1^T A_i qd + U S2^T A_i q)

where every strip sum carries the strip width dy = l/Na (docs/conventions.md §3), u the hinge
moments of the dampers (N m, trailing edge down, Eq. 20). The mass matrix does not depend on
U, so As(U) = A0 + U A1 + U^2 A2 exactly: :func:`assemble` forms the three matrices once and
:meth:`Plant.state_matrix` is then two scaled additions, cheap enough to vmap over speeds.

**Two realizations of the lag states.** ``lag="strips"`` is the paper's (2 Na states).
Because every strip has the same poles p_k b/U (the semichord is uniform), the lag loads
only ever reach the structure through the n_dof sums xt_k = sum_i dy A_i^T R xa_ik, which
obey a closed equation of their own,

    xt_k' = -U (p_k / b) xt_k + N1 qd + U N2 q,   N1,2 = sum_i dy A_i^T R S1,2^T A_i,

with the generalized load -U^2 rho sum_k z_k xt_k. ``lag="modal"`` uses these 2 n_dof
states instead. It has exactly the same transfer function from the dampers to every output,
and the same eigenvalues but for Na - n_dof copies of each lag pole -U p_k/b, which no load
and no motion can excite: real, negative, never a flutter or divergence root. For the paper's
wing that is 16 states instead of 48, and it stays 16 with any number of strips.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..params import Air, Model, Parameters, Wing
from .aerodynamics import JONES_WEIGHTS, section_aero
from .structure import mode_shapes, structural_model

__all__ = [
    "LAG_REALIZATIONS",
    "GeneralizedAero",
    "Plant",
    "assemble",
    "compact_lag",
    "generalized_aero",
    "plant_states",
    "strip_stations",
]


def strip_stations(semispan: Array, n_strips: int) -> Float[Array, " n_strips"]:
    """Strip midpoints y_i = (i - 1/2) l / Na, m."""
    return (jnp.arange(n_strips) + 0.5) * semispan / n_strips


class GeneralizedAero(eqx.Module):
    """The strip sums of the aerodynamic operators on the modal coordinates q."""

    mass: Float[Array, "n_dof n_dof"]
    """Apparent mass, kg."""
    damping: Float[Array, "n_dof n_dof"]
    """Multiplied by U."""
    stiffness: Float[Array, "n_dof n_dof"]
    """Multiplied by U^2."""
    lag_load: Float[Array, "n_dof n_lag"]
    """Generalized loads of all lag states (G_i side by side), multiplied by U^2."""
    lag_rate: Float[Array, "n_lag n_dof"]
    """Lag-state input from qd."""
    lag_disp: Float[Array, "n_lag n_dof"]
    """Lag-state input from q, multiplied by U."""
    lag_poles: Float[Array, " n_lag"]
    """Decay rates of the lag states per unit speed, 1/m; lag states ordered strip by strip."""


LAG_REALIZATIONS = ("strips", "modal")


def plant_states(model: Model, lag: str = "strips") -> int:
    """States of the plant X = (q, qdot, lag) in the given lag realization."""
    return 2 * model.n_dof + 2 * (model.n_strips if lag == "strips" else model.n_dof)


def compact_lag(model: Model) -> str:
    """The realization with fewer lag states for this discretisation."""
    return "modal" if model.n_dof < model.n_strips else "strips"


def generalized_aero(wing: Wing, air: Air, model: Model, lag: str = "strips") -> GeneralizedAero:
    """Sum the strips: every aerodynamic operator of Eq. 17 on q, speed factored out, with
    the lag states of either realization (see the module docstring)."""
    if lag not in LAG_REALIZATIONS:
        raise ValueError(f"lag: unknown realization {lag!r}; allowed: strips, modal")
    Na = model.n_strips
    dy = wing.semispan / Na
    A, _ = mode_shapes(wing, model, strip_stations(wing.semispan, Na))  # (Na, 3, n_dof)
    aero = section_aero(wing, air.density)
    n = A.shape[-1]
    ones = jnp.ones(2)
    if lag == "strips":
        lag_load = dy * jnp.einsum("pik,ij->kpj", A, aero.lag_load).reshape(n, 2 * Na)
        lag_rate = jnp.einsum("j,i,pik->pjk", ones, aero.downwash_rate, A).reshape(2 * Na, n)
        lag_disp = jnp.einsum("j,i,pik->pjk", ones, aero.downwash_disp, A).reshape(2 * Na, n)
        poles = jnp.tile(aero.poles, Na)
    else:
        weights = jnp.asarray(JONES_WEIGHTS)
        R = aero.circulatory
        N1 = dy * jnp.einsum("pik,i,j,pjl->kl", A, R, aero.downwash_rate, A)
        N2 = dy * jnp.einsum("pik,i,j,pjl->kl", A, R, aero.downwash_disp, A)
        lag_load = air.density * jnp.kron(weights[None, :], jnp.eye(n))
        lag_rate = jnp.concatenate([N1, N1], axis=0)
        lag_disp = jnp.concatenate([N2, N2], axis=0)
        poles = jnp.repeat(aero.poles, n)
    return GeneralizedAero(
        mass=dy * jnp.einsum("pik,ij,pjl->kl", A, aero.mass, A),
        damping=dy * jnp.einsum("pik,ij,pjl->kl", A, aero.damping, A),
        stiffness=dy * jnp.einsum("pik,ij,pjl->kl", A, aero.stiffness, A),
        lag_load=lag_load,
        lag_rate=lag_rate,
        lag_disp=lag_disp,
        lag_poles=poles,
    )


class Plant(eqx.Module):
    """The open-loop aeroelastic system: As(U), B_D, and the rows that pick out what the
    dampers, the sensors and the energy metric see."""

    polynomial: Float[Array, "3 n_states n_states"]
    """A0, A1, A2 with As(U) = A0 + U A1 + U^2 A2."""
    inputs: Float[Array, "n_states n_dampers"]
    """B_D: the state rates per unit hinge moment of each damper (Eq. 21)."""
    damper_shapes: Float[Array, "n_dampers n_dof"]
    """e3^T A(y_Dj): the aileron deflection beta(y_Dj) = damper_shapes @ q."""
    tip_shapes: Float[Array, "2 n_dof"]
    """Tip plunge W(l) (m) and tip pitch Phi(l) (rad) on q."""
    tip_aileron: Float[Array, " n_dof"]
    """Tip aileron deflection beta(l) (rad) on q."""
    structural_mass: Float[Array, "n_dof n_dof"]
    """Generalized structural mass (no apparent mass), kg."""
    structural_stiffness: Float[Array, "n_dof n_dof"]
    """Generalized structural stiffness."""

    @property
    def n_dof(self) -> int:
        return self.damper_shapes.shape[1]

    @property
    def n_states(self) -> int:
        return self.polynomial.shape[-1]

    @property
    def n_dampers(self) -> int:
        return self.damper_shapes.shape[0]

    # Named slices of X, so that no other module counts offsets.
    @property
    def q(self) -> slice:
        return slice(0, self.n_dof)

    @property
    def qdot(self) -> slice:
        return slice(self.n_dof, 2 * self.n_dof)

    @property
    def lag(self) -> slice:
        return slice(2 * self.n_dof, self.n_states)

    def state_matrix(self, speed: Float[Array, ""]) -> Float[Array, "n_states n_states"]:
        """As(U), Eq. 19, at airspeed ``speed`` (m/s)."""
        A0, A1, A2 = self.polynomial
        return A0 + speed * A1 + speed**2 * A2

    def _on(self, block: slice, rows: Float[Array, "k n_dof"]) -> Float[Array, "k n_states"]:
        return jnp.zeros((rows.shape[0], self.n_states)).at[:, block].set(rows)

    def damper_deflection(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting the hinge deflection beta(y_Dj) (rad) at each damper: what a
        device's linkage turns into its stroke."""
        return self._on(self.q, self.damper_shapes)

    def damper_rate(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting the hinge rate beta_dot(y_Dj) (rad/s): Eq. 25, read modally."""
        return self._on(self.qdot, self.damper_shapes)

    def measurement(self) -> Float[Array, "n_outputs n_states"]:
        """The sensors (docs/conventions.md §7): tip plunge (m), tip pitch (rad), and the
        aileron deflection (rad) at each damper, in that order (2 + n_dampers rows)."""
        return self._on(self.q, jnp.concatenate([self.tip_shapes, self.damper_shapes]))

    def measure(self, x: Float[Array, " n_states"]) -> Float[Array, " n_outputs"]:
        """``measurement() @ x`` without forming the sparse matrix: what a right-hand side
        evaluated at every solver stage should call."""
        return jnp.concatenate([self.tip_shapes @ x[self.q], self.damper_shapes @ x[self.q]])

    def structural_energy_weight(self) -> Float[Array, "n_states n_states"]:
        """blkdiag(K_s, M_s, 0): X^T W X / 2 is the structural energy (docs/conventions.md §4)."""
        W = jnp.zeros((self.n_states, self.n_states))
        W = W.at[self.q, self.q].set(self.structural_stiffness)
        return W.at[self.qdot, self.qdot].set(self.structural_mass)


def assemble(parameters: Parameters, lag: str = "strips") -> Plant:
    """Integrate the structure and sum the strips: everything in As(U) but U itself, with
    the lag states of the paper (``"strips"``) or the equivalent ``"modal"`` ones."""
    wing, model = parameters.wing, parameters.model
    struct = structural_model(wing, model)
    aero = generalized_aero(wing, parameters.air, model, lag)
    n = struct.mass.shape[0]
    nl = aero.lag_poles.shape[0]
    positions = jnp.asarray(parameters.dampers.positions, dtype=float)
    if positions.shape[0]:
        shapes = mode_shapes(wing, model, positions)[0][:, 2, :]
    else:
        shapes = jnp.zeros((0, n))
    tip_all = mode_shapes(wing, model, jnp.reshape(wing.semispan, (1,)))[0][0]
    tip = tip_all[:2, :]
    M = struct.mass + aero.mass
    # One factorisation of M for every speed-independent block of As(U) and B_D.
    blocks = [struct.stiffness, struct.damping, aero.damping, aero.stiffness, aero.lag_load]
    Minv = jnp.linalg.solve(M, jnp.concatenate([*blocks, shapes.T], axis=1))
    MK, MC, MCa, MKa = (Minv[:, i * n : (i + 1) * n] for i in range(4))
    MG = Minv[:, 4 * n : 4 * n + nl]
    Bq = Minv[:, 4 * n + nl :]
    Z = jnp.zeros
    A0 = jnp.block(
        [
            [Z((n, n)), jnp.eye(n), Z((n, nl))],
            [-MK, -MC, Z((n, nl))],
            [Z((nl, n)), aero.lag_rate, Z((nl, nl))],
        ]
    )
    A1 = jnp.block(
        [
            [Z((n, 2 * n + nl))],
            [Z((n, n)), -MCa, Z((n, nl))],
            [aero.lag_disp, Z((nl, n)), -jnp.diag(aero.lag_poles)],
        ]
    )
    A2 = jnp.block([[Z((n, 2 * n + nl))], [-MKa, Z((n, n)), -MG], [Z((nl, 2 * n + nl))]])
    nd = shapes.shape[0]
    B = jnp.concatenate([Z((n, nd)), Bq, Z((nl, nd))], axis=0)
    return Plant(
        polynomial=jnp.stack([A0, A1, A2]),
        inputs=B,
        damper_shapes=shapes,
        tip_shapes=tip,
        tip_aileron=tip_all[2, :],
        structural_mass=struct.mass,
        structural_stiffness=struct.stiffness,
    )
