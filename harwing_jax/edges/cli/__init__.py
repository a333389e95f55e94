"""The ``harwing`` command, one module per command family."""

from .main import build_parser as build_parser
from .main import main as main
