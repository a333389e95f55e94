"""Pure programs: jittable, validation-free, differentiable functions of the parameter
pytrees that every service calls, and that a user's own objective can call under
``jax.jit``, ``jax.grad``, ``jax.vmap`` or ``jax.lax.scan``.

Inputs are :class:`~harwing_jax.params.Parameters` (float leaves as arrays: see
:func:`as_arrays`), a scheme (:mod:`harwing_jax.control.registry`), and settings; outputs
carry a :class:`~harwing_jax.status.Status` instead of raising (or raise at run time where a
program takes ``throw=True``).
"""

from .flutter import SearchRange as SearchRange
from .flutter import analyse as analyse
from .flutter import as_arrays as as_arrays
from .flutter import flutter_loop as flutter_loop
from .flutter import flutter_point as flutter_point
from .flutter import flutter_value_and_grad as flutter_value_and_grad
from .flutter import invalid_field as invalid_field
from .sweep import complete_sweep as complete_sweep
from .sweep import eigenvalues_chunked as eigenvalues_chunked
from .sweep import silent_poles as silent_poles
from .sweep import tracked_sweep as tracked_sweep

# The time-domain programs need diffrax: imported on first use (PEP 562), so that the
# flutter path does not load it.
_LAZY = {
    name: ("harwing_jax.programs.runs", name)
    for name in (
        "RunOptions",
        "closed_loop_run",
        "design_growth_rates",
        "growth_rates",
        "initial_state",
        "initial_states",
        "run_loop",
        "structural_energy",
        "uncontrolled_plant",
    )
}


def __getattr__(name: str):
    from ..lazy import load

    return load(globals(), _LAZY, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
