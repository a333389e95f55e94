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
        """As(U), Eq. 19, at airspeed ``speed`` (m/s)."""
        U = speed
        n, nl = self.n_dof, self.lag_poles.shape[0]
        Minv = jnp.linalg.inv(self.mass)
        K = self.structure.stiffness + U**2 * self.aero_stiffness
        C = self.structure.damping + U * self.aero_damping
        top = jnp.concatenate([jnp.zeros((n, n)), jnp.eye(n), jnp.zeros((n, nl))], axis=1)
        mid = jnp.concatenate([-Minv @ K, -Minv @ C, -(U**2) * Minv @ self.lag_load], axis=1)
        bot = jnp.concatenate(
            [U * self.lag_disp, self.lag_rate, -U * jnp.diag(self.lag_poles)], axis=1
        )
        return jnp.concatenate([top, mid, bot], axis=0)

    def input_matrix(self) -> Float[Array, "n_states n_dampers"]:
        """B_D of Eq. 21: concentrated hinge moments (N m, trailing edge down)."""
        n, nl = self.n_dof, self.lag_poles.shape[0]
        Bq = jnp.linalg.solve(self.mass, self.damper_shapes.T)
        nd = self.n_dampers
        return jnp.concatenate([jnp.zeros((n, nd)), Bq, jnp.zeros((nl, nd))], axis=0)

    def damper_deflection(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting beta(y_Dj) from the state."""
        nl = self.lag_poles.shape[0]
        z = jnp.zeros_like(self.damper_shapes)
        return jnp.concatenate([self.damper_shapes, z, jnp.zeros((self.n_dampers, nl))], axis=1)

    def damper_rate(self) -> Float[Array, "n_dampers n_states"]:
        """Rows selecting beta_dot(y_Dj) from the state (Eq. 25, read modally)."""
        nl = self.lag_poles.shape[0]
        z = jnp.zeros_like(self.damper_shapes)
        return jnp.concatenate([z, self.damper_shapes, jnp.zeros((self.n_dampers, nl))], axis=1)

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
    return Aeroelastic(
        structure=struct,
        mass=struct.mass + Ma,
        aero_damping=Ca,
        aero_stiffness=Ka,
        lag_load=G,
        lag_rate=Lr,
        lag_disp=Ld,
        lag_poles=poles,
        damper_shapes=shapes,
    )
