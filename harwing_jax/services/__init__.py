"""Services: a run as a user describes it (a :class:`~harwing_jax.params.Config`), checked
once and handed to the pure programs of :mod:`harwing_jax.programs`; reports in plain
numbers."""

from . import api as api
from . import batch as batch
from . import calibration as calibration
from . import describing as describing
from . import initial_condition as initial_condition
from . import prepare as prepare
from . import runner as runner
from . import stability_map as stability_map
from . import sweep as sweep
from . import timedomain as timedomain
