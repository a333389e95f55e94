"""Controllers and the closed loop: static gains, Riccati designs, LQR/LQG, the Eq. 26 fit."""

from . import riccati as riccati
from .base import AbstractController as AbstractController
from .base import LinearController as LinearController
from .base import NoControl as NoControl
from .base import StaticGain as StaticGain
from .closed_loop import ClosedLoop as ClosedLoop
from .laws import CONTROL_NAMES as CONTROL_NAMES
from .laws import AbstractControl as AbstractControl
from .laws import Active as Active
from .laws import Passive as Passive
from .laws import Uncontrolled as Uncontrolled
from .laws import closed_loop as closed_loop
from .laws import control_named as control_named
from .lqg import LQG as LQG
from .lqg import FixedLQG as FixedLQG
from .lqg import ViscousFit as ViscousFit
from .lqg import design_lqg as design_lqg
from .lqg import design_speed as design_speed
from .lqg import fit_viscous as fit_viscous
from .lqg import kalman_design as kalman_design
from .lqg import kalman_gain as kalman_gain
from .lqg import lqr_design as lqr_design
from .lqg import lqr_gain as lqr_gain
from .riccati import CareInfo as CareInfo
from .riccati import solve_care as solve_care
from .riccati import solve_lyapunov as solve_lyapunov
