"""Hinge devices at the damper stations (viscous now; the Bouc-Wen MR damper next)."""

from .base import AbstractHingeDevice as AbstractHingeDevice
from .base import HingeGains as HingeGains
from .base import NoDevice as NoDevice
from .viscous import ViscousDamper as ViscousDamper
