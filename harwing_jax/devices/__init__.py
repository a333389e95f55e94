"""Hinge devices at the damper stations: viscous dampers, Bouc-Wen MR dampers, ideal actuators."""

from .actuator import IdealActuator as IdealActuator
from .base import AbstractHingeDevice as AbstractHingeDevice
from .base import HingeGains as HingeGains
from .base import NoDevice as NoDevice
from .mr_damper import MRHingeDamper as MRHingeDamper
from .mr_damper import force as force
from .mr_damper import hinge_moment_of_force as hinge_moment_of_force
from .mr_damper import hysteretic_stiffness as hysteretic_stiffness
from .mr_damper import saturation_z as saturation_z
from .mr_damper import stroke_of_deflection as stroke_of_deflection
from .mr_damper import u_rate as u_rate
from .mr_damper import viscous_coefficient as viscous_coefficient
from .mr_damper import z_rate as z_rate
from .viscous import ViscousDamper as ViscousDamper
