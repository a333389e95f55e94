"""Controllers and the closed loop (static gains now; Riccati, LQG, clipped-optimal next)."""

from .base import AbstractController as AbstractController
from .base import LinearController as LinearController
from .base import NoControl as NoControl
from .base import StaticGain as StaticGain
from .closed_loop import ClosedLoop as ClosedLoop
from .laws import CONTROL_NAMES as CONTROL_NAMES
from .laws import AbstractControl as AbstractControl
from .laws import Passive as Passive
from .laws import Uncontrolled as Uncontrolled
from .laws import closed_loop as closed_loop
from .laws import control_named as control_named
