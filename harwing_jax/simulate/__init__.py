"""Time-domain runs: the closed loop of wing, devices and controller, and the hysteresis
loop of one MR damper under a prescribed stroke."""

from .damper_loop import DamperLoop as DamperLoop
from .damper_loop import damper_loop as damper_loop
from .integrator import Integrator as Integrator
from .run import DIVERGED_ENERGY_RATIO as DIVERGED_ENERGY_RATIO
from .run import REST_RESOLUTION as REST_RESOLUTION
from .run import EnergyTrace as EnergyTrace
from .run import History as History
from .run import at_rest as at_rest
from .run import decaying as decaying
from .run import end_index as end_index
from .run import energy_growth_rate as energy_growth_rate
from .run import growth_rate as growth_rate
from .run import growth_window as growth_window
from .run import held as held
from .run import replace_controller as replace_controller
from .run import run as run
from .run import run_energy as run_energy
