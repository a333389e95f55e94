"""A design optimisation request, checked whole before any work: the objective and its
policy's defaults (:mod:`harwing_jax.design.registry`), the control, the variables, the
budget and target, the speed, the starts and steps, and the memory it needs.

Errors name the argument (``budget``, ``speed``, ...); the command line adds its flag.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from ...config.validation import SPEED_HIGHEST
from ...control import AbstractScheme
from ...design import METHODS, VARIABLES, AbstractObjective, OptimizerSettings
from ...design.registry import objective_named
from ...model import compact_lag
from ...params import Config
from ...programs import SearchRange
from ..api import flutter
from ..prepare import check_devices, check_speed, resolve_scheme, resolve_search, state_count
from ..resources import check_memory

__all__ = ["MAX_STARTS", "MAX_STEPS", "DesignRequest", "check_count", "parse_variables"]

MAX_STARTS = 64
MAX_STEPS = 10000


def parse_variables(text) -> tuple[str, ...]:
    """``"positions,viscous_size"`` (or a sequence of names) as a tuple of names, in the
    order of :data:`~harwing_jax.design.VARIABLES`."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else list(text)
    bad = [n for n in names if n not in VARIABLES]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(
            f"variables: {','.join(map(str, names)) or '(none)'} is invalid: a comma-separated "
            f"list of {', '.join(VARIABLES)}, each once"
        )
    return tuple(n for n in VARIABLES if n in names)


def check_count(name: str, value, hi: int, lo: int = 1) -> int:
    """An integer in [lo, hi]; ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r} is invalid: an integer in [{lo}, {hi}]")
    return int(value)


def _positive(name: str, value, unit: str, hi: float = math.inf) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is invalid: a number > 0 ({unit})") from None
    if not (math.isfinite(v) and 0 < v <= hi):
        upper = "" if hi == math.inf else f" and <= {hi:g}"
        raise ValueError(f"{name} = {value!r} is invalid: must be finite, > 0{upper} ({unit})")
    return v


@dataclasses.dataclass(frozen=True)
class DesignRequest:
    """Everything an optimisation needs, checked and with every default filled in."""

    cfg: Config
    objective: type[AbstractObjective]
    control: str
    scheme: AbstractScheme
    search: SearchRange
    variables: tuple[str, ...]
    budget: float
    """N m s/rad; inf where the sizes do not move."""
    target_speed: float | None
    """Problem (b): the least total size with no flutter below this (m/s)."""
    speed: float | None
    """m/s, where the objective's policy uses one (:class:`~harwing_jax.design.SpeedPolicy`)."""
    starts: int
    """Spread starts: the configured design and a Latin hypercube."""
    edges: bool
    """Whether the edges of the box are starts too, and the best design is polished."""
    steps: int
    seed: int
    method: str
    devices: int
    settings: OptimizerSettings
    notes: tuple[str, ...] = ()
    """What the request decided on the user's behalf, in words."""

    @property
    def name(self) -> str:
        return self.objective.name

    @classmethod
    def build(
        cls,
        cfg: Config,
        *,
        objective="flutter-speed",
        variables=None,
        control=None,
        budget=None,
        target_speed=None,
        speed=None,
        starts=None,
        steps=None,
        seed=0,
        method=None,
        devices=1,
        edges=None,
        settings: OptimizerSettings | None = None,
    ) -> DesignRequest:
        """Check a request and fill in its defaults from the objective's policy; a
        ValueError naming the argument for anything out of range, before any work."""
        obj = objective_named(objective)
        notes = []
        control = obj.controls[0] if control is None else control
        if control not in obj.controls:
            raise ValueError(
                f"control: the {obj.name} objective closes the loop with "
                f"{', '.join(obj.controls)} (got {control!r})"
            )
        n = cfg.dampers.n_dampers
        if n == 0:
            raise ValueError("dampers.positions: the configuration has no dampers to optimise")
        rigid = cfg.model.n_aileron < 2
        if variables is None:
            variables = obj.default_variables
            if rigid and "positions" in variables and len(variables) > 1:
                variables = tuple(v for v in variables if v != "positions")
                notes.append(
                    f"positions left out: with model.n_aileron = {cfg.model.n_aileron} every "
                    "damper station sees the same aileron motion, so they cannot change "
                    f"anything; optimising {', '.join(variables)} (set model.n_aileron >= 2 "
                    "to place the dampers)"
                )
        variables = parse_variables(variables)
        if "positions" in variables and rigid:
            raise ValueError(
                f"variables: positions cannot change anything with model.n_aileron = "
                f"{cfg.model.n_aileron}: every damper station sees the same aileron motion (or "
                "none); set model.n_aileron >= 2 or leave positions out"
            )
        outside = [v for v in variables if v not in obj.variables]
        if outside:
            raise ValueError(
                f"variables: {', '.join(outside)} cannot be moved by the {obj.name} objective; "
                f"allowed: {', '.join(obj.variables)}"
            )
        method = obj.methods[0] if method is None else method
        if method not in obj.methods:
            why = "" if method in METHODS else " (unknown)"
            raise ValueError(
                f"method: {method!r}{why} is invalid for the {obj.name} objective; allowed: "
                f"{', '.join(obj.methods)}"
            )
        starts = check_count(
            "starts", obj.default_starts if starts is None else starts, MAX_STARTS
        )
        steps = check_count("steps", obj.default_steps if steps is None else steps, MAX_STEPS)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ValueError(f"seed = {seed!r} is invalid: an integer >= 0")
        devices = check_devices(devices)
        sizes = "viscous_size" in variables
        total = float(np.sum(cfg.dampers.viscous_size))
        if budget is not None and not sizes:
            raise ValueError(
                "budget: it bounds the total viscous size, which the variables "
                f"{','.join(variables)} do not move; add viscous_size or leave the budget out"
            )
        if target_speed is not None:
            if not obj.serves_target_speed:
                raise ValueError(
                    f"target_speed: problem (b) (the least total size with no flutter below "
                    f"a speed) uses the flutter-speed objective, not {obj.name}"
                )
            if not sizes:
                raise ValueError("target_speed: problem (b) sizes the dampers: add viscous_size")
            if budget is not None:
                raise ValueError(
                    "budget: problem (b) finds the least budget itself; give --target-speed "
                    "or --budget, not both"
                )
            target_speed = _positive("target_speed", target_speed, "m/s", SPEED_HIGHEST)
        if budget is None:
            budget = total if sizes else math.inf
            if sizes and not budget > 0:
                raise ValueError(
                    "budget: the configured total viscous size is 0, so there is no default "
                    "budget to share; give one (N m s/rad)"
                )
        else:
            budget = _positive("budget", budget, "N m s/rad")
        scheme = resolve_scheme(cfg, control, linear=obj.needs_state_matrix)
        search = resolve_search(cfg)
        check_memory(
            state_count(cfg, scheme, compact_lag(cfg.model)),
            probes=search.n_speeds,
            what="the design optimisation's flutter searches",
        )
        speed = cls._speed(obj, cfg, control, search, speed)
        return cls(
            cfg=cfg,
            objective=obj,
            control=control,
            scheme=scheme,
            search=search,
            variables=variables,
            budget=budget,
            target_speed=target_speed,
            speed=speed,
            starts=starts,
            edges=starts > 1 if edges is None else bool(edges),
            steps=steps,
            seed=int(seed),
            method=method,
            devices=devices,
            settings=dataclasses.replace(
                settings or OptimizerSettings(), steps=steps, method=method
            ),
            notes=tuple(notes),
        )

    @staticmethod
    def _speed(obj, cfg, control, search, speed) -> float | None:
        policy = obj.speed_policy
        lo, hi = float(search.speed_min), float(search.speed_max)
        if policy is None:
            if speed is not None:
                raise ValueError(f"speed: the {obj.name} objective takes no speed")
            return None
        if speed is None:
            reference = "none" if policy.reference == "uncontrolled" else control
            which = "uncontrolled wing" if reference == "none" else "configured design"
            rep = flutter(cfg, reference)
            if not rep.found:
                raise ValueError(
                    f"speed: the {which} has no flutter point in [{lo:g}, {hi:g}] m/s to place "
                    f"{policy.role} at {policy.factor:g} x its flutter speed; give one"
                )
            speed = policy.factor * rep.flutter_speed_m_s
        else:
            speed = check_speed(speed, "speed")
        if policy.above_search_min:
            if not lo < speed <= hi:
                raise ValueError(
                    f"speed = {speed:g} m/s is invalid for {policy.role}: must lie in "
                    f"({lo:g}, {hi:g}] m/s, the flutter search range (flutter.speed_min, "
                    "flutter.speed_max)"
                )
        elif not speed <= SPEED_HIGHEST:
            raise ValueError(f"speed = {speed:g} m/s is invalid: must be <= {SPEED_HIGHEST:g} m/s")
        return float(speed)
