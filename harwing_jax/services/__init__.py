"""Services: a run as a user describes it (a :class:`~harwing_jax.params.Config`), checked
once and handed to the pure programs of :mod:`harwing_jax.programs`; reports in plain
numbers."""

from . import api as api
from . import batch as batch
from . import calibration as calibration
from . import prepare as prepare
from . import sweep as sweep
from . import timedomain as timedomain
