"""Analyses of linear systems of the airspeed: flutter points, tracked eigen sweeps."""

from .criteria import OSCILLATORY_TOL as OSCILLATORY_TOL
from .criteria import is_oscillatory as is_oscillatory
from .flutter import CriticalPoint as CriticalPoint
from .flutter import critical_point as critical_point
from .sweep import Sweep as Sweep
from .sweep import eigen_sweep as eigen_sweep
from .sweep import eigenvalues_over as eigenvalues_over
from .sweep import track_modes as track_modes
