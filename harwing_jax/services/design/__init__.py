"""The design service: where the dampers go and how large they are.

:func:`optimize` (also ``harwing_jax.optimize``) checks a request whole
(:class:`DesignRequest`), runs its local searches through compiled programs
(:mod:`.search`), verifies every start (:mod:`.verify`) and reports
(:class:`OptimizeReport`); problem (b), the least size for a target speed, is
:mod:`.budget`; :func:`objective_map` draws the objective over two damper positions;
:func:`semi_active_design` places the MR dampers for the semi-active wing's boundary (the
``semi-active-speed`` objective, which :func:`optimize` hands to it)."""

from .budget import BUDGET_RTOL as BUDGET_RTOL
from .budget import least_budget as least_budget
from .objective_map import objective_map as objective_map
from .optimize import optimize as optimize
from .report import DesignResult as DesignResult
from .report import OptimizeHistory as OptimizeHistory
from .report import OptimizeReport as OptimizeReport
from .report import StartResult as StartResult
from .request import DesignRequest as DesignRequest
from .request import parse_variables as parse_variables
from .search import space_of as space_of
from .semi_active import semi_active_design as semi_active_design
from .semi_active_report import SemiActiveDesignReport as SemiActiveDesignReport
