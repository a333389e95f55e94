"""Calibration of the wing's stiffness scale to a target flutter speed (docs/conventions.md
§5; the README's "Table 1 finding").

Newton on log U_f(log F) = log target, with the exact implicit derivative of the flutter
speed. For this model U_f is exactly proportional to sqrt(F) (no time scale but sqrt(K/M) and
b/U), so the starting guess (target/U_f(1))^2 is already the answer and Newton confirms it in
one or two steps; the search range is scaled by sqrt(F) to follow the flutter point.
"""

from __future__ import annotations

import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float, Int

from ..control import AbstractScheme
from ..params import Parameters, scale_stiffness
from ..programs import SearchRange, flutter_point
from ..status import Status

__all__ = ["calibrate_stiffness"]


def calibrate_stiffness(
    parameters: Parameters,
    scheme: AbstractScheme,
    target_speed: Float[Array, ""],
    factor_guess: Float[Array, ""],
    search: SearchRange,
) -> tuple[Float[Array, ""], Int[Array, ""], Int[Array, ""]]:
    """(F, status, Newton steps): the stiffness factor that puts the flutter speed of
    ``parameters`` closed by ``scheme`` at ``target_speed`` (m/s); the status is FOUND or
    NOT_CONVERGED. The search range of the unscaled wing follows the flutter point by
    sqrt(F)."""

    def residual(log_f, _):
        s = jnp.exp(0.5 * log_f)
        scaled = SearchRange(search.speed_min * s, search.speed_max * s, search.n_speeds)
        point = flutter_point(scale_stiffness(parameters, s**2), scheme, scaled)
        return jnp.log(point.flutter_speed) - jnp.log(target_speed)

    sol = optx.root_find(
        residual,
        optx.Newton(rtol=1e-13, atol=1e-13),
        jnp.log(factor_guess),
        max_steps=20,
        throw=False,
    )
    converged = sol.result == optx.RESULTS.successful
    status = jnp.where(converged, Status.FOUND, Status.NOT_CONVERGED)
    return jnp.exp(sol.value), status, sol.stats["num_steps"]
