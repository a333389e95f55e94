"""harwing_jax: a differentiable flutter model of a HAR wing with aileron and hinge dampers.

Float64 is required: call ``jax.config.update("jax_enable_x64", True)`` before use (the
``harwing`` command, the tests and the studies do); importing the package does not.

Importing the package does one thing to the process: unless ``XLA_FLAGS`` already says
otherwise, it asks XLA for single-threaded Eigen kernels on the CPU
(``--xla_cpu_multi_thread_eigen=false``): the matrices here are too small for threads to pay.
It takes effect only if JAX has not started its CPU backend yet. (jaxlib spreads a batched
LAPACK call over XLA's CPU thread pool and waits for it there, so batched calls that occupy
every thread of the pool at once deadlock; the programs keep at most one in flight, see
:mod:`harwing_jax.analysis.spectrum` and :mod:`harwing_jax.services.batch`.)
"""

import os as _os

if "xla_cpu_multi_thread_eigen" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (
        _os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
    ).strip()

from . import analysis as analysis
from . import config as config
from . import control as control
from . import devices as devices
from . import model as model
from . import params as params
from . import presets as presets
from . import programs as programs
from . import status as status
from .analysis import CriticalPoint as CriticalPoint
from .analysis import Sweep as Sweep
from .analysis import critical_point as critical_point
from .analysis import eigen_sweep as eigen_sweep
from .config import load_config as load_config
from .config import to_toml as to_toml
from .config import validate as validate
from .control import AbstractController as AbstractController
from .control import AbstractScheme as AbstractScheme
from .control import ClosedLoop as ClosedLoop
from .control import Passive as Passive
from .control import Uncontrolled as Uncontrolled
from .control import scheme_named as scheme_named
from .devices import AbstractHingeDevice as AbstractHingeDevice
from .devices import ViscousDamper as ViscousDamper
from .model import Plant as Plant
from .model import assemble as assemble
from .params import Config as Config
from .params import Parameters as Parameters
from .presets import preset as preset
from .services.api import FlutterReport as FlutterReport
from .services.api import flutter as flutter
from .services.api import flutter_point as flutter_point
from .services.api import flutter_speed_gradient as flutter_speed_gradient
from .services.api import system as system
from .status import Status as Status

__version__ = "0.2.0"

# The rest is imported on first use (PEP 562): the flutter path should not pay for the
# time domain (diffrax), the optimisers (optax, optimistix) or the plots.
_LAZY = {
    "design": ("harwing_jax.design", None),
    "services": ("harwing_jax.services", None),
    "simulate": ("harwing_jax.simulate", None),
    "calibrate": ("harwing_jax.services.calibration", "calibrate"),
    "describing_boundary": ("harwing_jax.services.describing", "describing_boundary"),
    "optimize": ("harwing_jax.services.design", "optimize"),
    "stability_map": ("harwing_jax.services.stability_map", "stability_map"),
    "sweep": ("harwing_jax.services.sweep", "sweep"),
}


def __getattr__(name: str):
    from .lazy import load

    return load(globals(), _LAZY, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
