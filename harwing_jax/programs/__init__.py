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
from .runs import RunOptions as RunOptions
from .runs import closed_loop_run as closed_loop_run
from .runs import growth_rates as growth_rates
from .runs import initial_state as initial_state
from .runs import initial_states as initial_states
from .runs import run_loop as run_loop
from .runs import structural_energy as structural_energy
from .runs import uncontrolled_plant as uncontrolled_plant
from .sweep import complete_sweep as complete_sweep
from .sweep import eigenvalues_chunked as eigenvalues_chunked
from .sweep import silent_poles as silent_poles
from .sweep import tracked_sweep as tracked_sweep
