"""Design on top of the analyses: the stiffness calibration, and the damper design's
objectives (:mod:`.objectives`), variables (:mod:`.space`) and optimiser (:mod:`.optimize`),
all pure and jittable."""

from .calibrate import calibrate_stiffness as calibrate_stiffness
from .objectives import AbstractObjective as AbstractObjective
from .objectives import Evaluation as Evaluation
from .objectives import FlutterMargin as FlutterMargin
from .objectives import FlutterSpeed as FlutterSpeed
from .objectives import LyapunovEnergy as LyapunovEnergy
from .objectives import ks_max as ks_max
from .optimize import STOP_REASONS as STOP_REASONS
from .optimize import History as History
from .optimize import OptimizerSettings as OptimizerSettings
from .optimize import Problem as Problem
from .optimize import StartState as StartState
from .optimize import advance as advance
from .optimize import begin as begin
from .space import VARIABLES as VARIABLES
from .space import DesignSpace as DesignSpace
from .space import project_budget as project_budget
from .space import spread_starts as spread_starts
from .time_energy import TimeEnergy as TimeEnergy
from .time_energy import TimeEnergySettings as TimeEnergySettings
