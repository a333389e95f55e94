"""Calibration of the wing's stiffness scale to a target flutter speed (SPEC 5).

Newton on log U_f(log F) = log target, with the exact implicit derivative of the flutter
speed. For this model U_f is exactly proportional to sqrt(F) (no time scale but sqrt(K/M) and
b/U), so the starting guess (target/U_f(1))^2 is already the answer and Newton confirms it in
one or two steps; the search range is scaled by sqrt(F) to follow the flutter point.
"""

from __future__ import annotations

import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float, Int

from ..analysis import critical_point
from ..control import AbstractScheme, build_loop
from ..model import compact_lag
from ..params import Parameters, scale_stiffness

__all__ = ["calibrate_stiffness"]


def calibrate_stiffness(
    parameters: Parameters,
    control: AbstractScheme,
    target_speed: Float[Array, ""],
    factor_guess: Float[Array, ""],
    speed_min: Float[Array, ""],
    speed_max: Float[Array, ""],
    n_speeds: int,
) -> tuple[Float[Array, ""], optx.RESULTS, Int[Array, ""]]:
    """(F, Newton's result, steps): the stiffness factor that puts the flutter speed of
    ``parameters`` closed by ``control`` at ``target_speed`` (m/s). The search range of the
    unscaled wing, [speed_min, speed_max], follows the flutter point by sqrt(F)."""

    def residual(log_f, _):
        s = jnp.exp(0.5 * log_f)
        system = build_loop(
            scale_stiffness(parameters, s**2), control, compact_lag(parameters.model)
        )
        cp = critical_point(system, speed_min * s, speed_max * s, n_speeds)
        return jnp.log(cp.flutter_speed) - jnp.log(target_speed)

    sol = optx.root_find(
        residual,
        optx.Newton(rtol=1e-13, atol=1e-13),
        jnp.log(factor_guess),
        max_steps=20,
        throw=False,
    )
    return jnp.exp(sol.value), sol.result, sol.stats["num_steps"]
