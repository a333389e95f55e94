"""The open-loop aeroelastic model: structure, aerodynamics, and the plant As(U)."""

from .aerodynamics import section_aero as section_aero
from .aerodynamics import t_functions as t_functions
from .aeroelastic import LAG_REALIZATIONS as LAG_REALIZATIONS
from .aeroelastic import GeneralizedAero as GeneralizedAero
from .aeroelastic import Plant as Plant
from .aeroelastic import assemble as assemble
from .aeroelastic import compact_lag as compact_lag
from .aeroelastic import generalized_aero as generalized_aero
from .aeroelastic import plant_states as plant_states
from .aeroelastic import strip_stations as strip_stations
from .structure import StructuralModel as StructuralModel
from .structure import mode_shapes as mode_shapes
from .structure import structural_model as structural_model
