"""harwing_jax: a differentiable flutter model of a HAR wing with aileron and hinge dampers.

Float64 is required: call ``jax.config.update("jax_enable_x64", True)`` before use (the
``harwing`` command, the tests and the studies do); importing the package does not.
"""

from . import aerodynamics as aerodynamics
from . import aeroelastic as aeroelastic
from . import config as config
from . import control as control
from . import flutter as flutter
from . import params as params
from . import structure as structure
from .aeroelastic import Aeroelastic as Aeroelastic
from .aeroelastic import assemble as assemble
from .config import load_config as load_config
from .config import validate as validate
from .control import make_system as make_system
from .flutter import calibrate_stiffness_factor as calibrate_stiffness_factor
from .flutter import critical_point as critical_point
from .flutter import eigen_sweep as eigen_sweep
from .flutter import flutter_point as flutter_point
from .flutter import flutter_speed_gradient as flutter_speed_gradient
from .flutter import sweep as sweep
from .params import Config as Config
from .params import preset as preset

__version__ = "0.1.0"
