"""The ``harwing`` command, one module per command family."""

from .app import build_parser as build_parser
from .app import entry as entry
from .app import main as main
