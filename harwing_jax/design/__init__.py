"""Design on top of the analyses: the stiffness calibration, and the damper design's
objectives (:mod:`.objectives`, found by name in :mod:`.registry`), variables
(:mod:`.space`), start designs (:mod:`.starts`) and optimisers (:mod:`.optimize`: the
active-set SQP of :mod:`.sqp` and projected Adam of :mod:`.adam`), all pure and jittable
but for the host-side choice of starts."""

from .calibrate import calibrate_stiffness as calibrate_stiffness
from .objectives import AbstractObjective as AbstractObjective
from .objectives import Evaluation as Evaluation
from .objectives import FlutterMargin as FlutterMargin
from .objectives import FlutterSpeed as FlutterSpeed
from .objectives import LyapunovEnergy as LyapunovEnergy
from .objectives import ks_max as ks_max
from .optimize import METHODS as METHODS
from .optimize import History as History
from .optimize import OptimizerSettings as OptimizerSettings
from .optimize import StartState as StartState
from .optimize import advance as advance
from .optimize import begin as begin
from .problem import Problem as Problem
from .problem import kkt as kkt
from .qp import QPSolution as QPSolution
from .qp import solve_qp as solve_qp
from .space import VARIABLES as VARIABLES
from .space import DesignSpace as DesignSpace
from .space import project_budget as project_budget
from .starts import Start as Start
from .starts import edge_starts as edge_starts
from .starts import latin_starts as latin_starts
from .starts import polish_moves as polish_moves
from .time_energy import TimeEnergy as TimeEnergy
from .time_energy import TimeEnergySettings as TimeEnergySettings
