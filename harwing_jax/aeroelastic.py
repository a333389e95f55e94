"""The aeroelastic state-space model As(U) of Eq. 17-21 and its damper inputs.

State X = [q, qd, xa_1, ..., xa_Na] with two Jones lag states per strip:

    M qdd + (C_s + U C_a) qd + (K_s + U^2 K_a) q = -U^2 sum_i G_i xa_i + B_q u
    xa_i' = -U P xa_i + {1,1} (S1^T A_i qd + U S2^T A_i q)

where every strip sum carries the strip width dy = l/Na (SPEC 3). Everything that does not
depend on U is assembled once in :func:`assemble`; :meth:`Aeroelastic.state_matrix` is then
a cheap function of U, so sweeps vmap over it without re-integrating the structure.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .aerodynamics import section_aero
from .params import Config
from .structure import StructuralModel, mode_shapes, structural_model

__all__ = ["Aeroelastic", "assemble", "strip_stations"]


def strip_stations(semispan: Array, n_strips: int) -> Float[Array, " n_strips"]:
    """Strip midpoints y_i = (i - 1/2) l / Na, m."""
    return (jnp.arange(n_strips) + 0.5) * semispan / n_strips


class Aeroelastic(eqx.Module):
    """The speed-independent pieces of As(U), B_D and the damper output selectors."""

    structure: StructuralModel
    mass: Float[Array, "n_dof n_dof"]
    """Structural plus apparent mass, kg."""
    aero_damping: Float[Array, "n_dof n_dof"]
    """Multiplied by U."""
    aero_stiffness: Float[Array, "n_dof n_dof"]
    """Multiplied by U^2."""
    lag_load: Float[Array, "n_dof n_lag"]
    """Generalized loads of all lag states (G_i side by side), multiplied by U^2."""
    lag_rate: Float[Array, "n_lag n_dof"]
    """Lag-state input from qd."""
    lag_disp: Float[Array, "n_lag n_dof"]
    """Lag-state input from q, multiplied by U."""
    lag_poles: Float[Array, " n_lag"]
    """Decay rates of the lag states per unit speed, 1/m."""
    damper_shapes: Float[Array, "n_dampers n_dof"]
    """e3^T A(y_Dj): the aileron deflection beta(y_Dj) = damper_shapes @ q."""
    polynomial: Float[Array, "3 n_states n_states"]
    """A0, A1, A2 with As(U) = A0 + U A1 + U^2 A2."""
    inputs: Float[Array, "n_states n_dampers"]
    """B_D."""

    @property
    def n_dof(self) -> int:
        return self.mass.shape[0]

    @property
    def n_states(self) -> int:
        return 2 * self.n_dof + self.lag_poles.shape[0]

    @property
    def n_dampers(self) -> int:
        return self.damper_shapes.shape[0]

    def state_matrix(self, speed: Float[Array, ""]) -> Float[Array, "n_states n_states"]:
        """As(U), Eq. 19, at airspeed ``speed`` (m/s): A0 + U A1 + U^2 A2 exactly, since
        the mass matrix does not depend on U (the polynomial is formed once in assemble)."""
        A0, A1, A2 = self.polynomial
        return A0 + speed * A1 + speed**2 * A2

    def input_matrix(self) -> Float[Array, "n_states n_dampers"]:
        """B_D of Eq. 21: concentrated hinge moments (N m, trailing edge down)."""
        return self.inputs

    def _select(self, block: int) -> Float[Array, "n_dampers n_states"]:
        rows = jnp.zeros((self.n_dampers, self.n_states))
        return rows.at[:, block * self.n_dof : (block + 1) * self.n_dof].set(self.damper_shapes)

    def damper_deflection(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting beta(y_Dj) from the state."""
        return self._select(0)

    def damper_rate(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting beta_dot(y_Dj) from the state (Eq. 25, read modally)."""
        return self._select(1)

    def structural_energy_weight(self) -> Float[Array, "n_states n_states"]:
        """blkdiag(K_s, M_s, 0): X^T W X / 2 is the structural energy (SPEC 7)."""
        n = self.n_dof
        W = jnp.zeros((self.n_states, self.n_states))
        W = W.at[:n, :n].set(self.structure.stiffness)
        return W.at[n : 2 * n, n : 2 * n].set(self.structure.mass)


def assemble(cfg: Config) -> Aeroelastic:
    """Integrate the structure and sum the strips: everything in As(U) but U itself."""
    wing, model = cfg.wing, cfg.model
    struct = structural_model(cfg)
    Na = model.n_strips
    dy = wing.semispan / Na
    y = strip_stations(wing.semispan, Na)
    A, _ = mode_shapes(wing, model, y)  # (Na, 3, n_dof)
    aero = section_aero(wing, cfg.air.density)
    Ma = dy * jnp.einsum("pik,ij,pjl->kl", A, aero.mass, A)
    Ca = dy * jnp.einsum("pik,ij,pjl->kl", A, aero.damping, A)
    Ka = dy * jnp.einsum("pik,ij,pjl->kl", A, aero.stiffness, A)
    n = struct.mass.shape[0]
    # Lag states ordered strip by strip: (strip, pole) flattened.
    G = dy * jnp.einsum("pik,ij->kpj", A, aero.lag_load).reshape(n, 2 * Na)
    ones = jnp.ones(2)
    Lr = jnp.einsum("j,i,pik->pjk", ones, aero.downwash_rate, A).reshape(2 * Na, n)
    Ld = jnp.einsum("j,i,pik->pjk", ones, aero.downwash_disp, A).reshape(2 * Na, n)
    poles = jnp.tile(aero.poles, Na)
    positions = jnp.asarray(cfg.dampers.positions, dtype=float)
    if positions.shape[0]:
        Ad, _ = mode_shapes(wing, model, positions)
        shapes = Ad[:, 2, :]
    else:
        shapes = jnp.zeros((0, n))
    M = struct.mass + Ma
    nl = 2 * Na
    # One factorisation of M for every speed-independent block of As(U) and B_D.
    Minv = jnp.linalg.solve(
        M, jnp.concatenate([struct.stiffness, struct.damping, Ca, Ka, G, shapes.T], axis=1)
    )
    MK, MC, MCa, MKa = (Minv[:, i * n : (i + 1) * n] for i in range(4))
    MG = Minv[:, 4 * n : 4 * n + nl]
    Bq = Minv[:, 4 * n + nl :]
    Z = jnp.zeros
    A0 = jnp.block(
        [
            [Z((n, n)), jnp.eye(n), Z((n, nl))],
            [-MK, -MC, Z((n, nl))],
            [Z((nl, n)), Lr, Z((nl, nl))],
        ]
    )
    A1 = jnp.block(
        [[Z((n, 2 * n + nl))], [Z((n, n)), -MCa, Z((n, nl))], [Ld, Z((nl, n)), -jnp.diag(poles)]]
    )
    A2 = jnp.block([[Z((n, 2 * n + nl))], [-MKa, Z((n, n)), -MG], [Z((nl, 2 * n + nl))]])
    nd = shapes.shape[0]
    B = jnp.concatenate([Z((n, nd)), Bq, Z((nl, nd))], axis=0)
    return Aeroelastic(
        structure=struct,
        mass=M,
        aero_damping=Ca,
        aero_stiffness=Ka,
        lag_load=G,
        lag_rate=Lr,
        lag_disp=Ld,
        lag_poles=poles,
        damper_shapes=shapes,
        polynomial=jnp.stack([A0, A1, A2]),
        inputs=B,
    )
