"""Design on top of the analyses: calibration now; damper optimisation next."""

from .calibrate import calibrate_stiffness as calibrate_stiffness
