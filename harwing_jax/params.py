"""Model inputs as immutable pytrees, each field with its unit and allowed range.

Two kinds of field (see :mod:`harwing_jax.rules`):

- **leaves**: floats and float vectors of the physics, the damper design and the controller
  weights. They are pytree leaves, so ``jax.grad`` differentiates them and new values reuse
  compiled code.
- **settings**: integers that fix array shapes (mode and strip counts, the Bouc-Wen exponent)
  and the numbers of a search or a solve (speed range, grid size, tolerances, duration). They
  are static: never traced, never differentiated.

:class:`Parameters` holds what the numerics see (wing, air, model, dampers, mr, control);
:class:`Config` is one run as a user describes it: the parameters plus the settings of the
flutter search and the simulation, and the name of the preset it started from. The design
variables that an optimiser moves (damper stations, viscous sizes, lever arm) are a pytree
of their own, :class:`Dampers`.

Units are SI throughout; the only place where the paper's cm-based MR damper units are
converted is :func:`mr_from_paper_units`. Conventions (docs/conventions.md §1): plunge h
positive down, pitch alpha positive nose-up, aileron beta positive trailing edge down; ``a``
and ``c`` are the elastic axis and hinge line in semichords aft of mid-chord.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
from jaxtyping import ArrayLike, Float

from .rules import Choice, Flag, Integer, Real, Reals, leaf, setting

__all__ = [
    "INITIAL_MODES",
    "Wing",
    "Air",
    "Model",
    "Dampers",
    "MRDamper",
    "Control",
    "Simulation",
    "FlutterSearch",
    "Parameters",
    "Config",
    "mr_from_paper_units",
    "scale_stiffness",
    "SPEED_LOWEST",
    "SPEED_HIGHEST",
]

SPEED_LOWEST = 1e-6
"""The lowest speed (m/s) a flutter search may start at (``flutter.speed_min``)."""
SPEED_HIGHEST = 1e6
"""The highest speed (m/s) a flutter search may reach (``flutter.speed_max``).

Both bounds lie far outside any wing this model describes (the presets search 0.01 to 250
m/s; the aerodynamics are incompressible, so anything above ~100 m/s is already a numerical
exercise) and far inside what float64 resolves: the search was checked to give the same
flutter speed for every preset from 1e-20 up to 1e9 m/s, while at 1e-300 or 1e300 m/s the
state matrix overflows (U^2, b/U). Within them a search spans at most 12 decades, so it
needs at most 8 * 12 + 1 = 97 probes (:func:`harwing_jax.services.resources.grid_size`)."""

_POSITIVE = Real(gt=0)
_NON_NEGATIVE = Real(ge=0)
_ANY = Real()
_RATIO = Real(ge=0, lt=1)
_CHORD = "semichords aft of mid-chord"

INITIAL_MODES = ("at-flutter-speed", "at-speed")
"""The readings of the initial condition's critical eigenvector (``simulation.initial_mode``)."""


class Wing(eqx.Module):
    """Structural and geometric properties of the wing-aileron, uniform along the span."""

    semichord: float = leaf("m", _POSITIVE)
    """b, m."""
    elastic_axis: float = leaf(_CHORD, Real(gt=-1, lt=1))
    """a, semichords aft of mid-chord, in (-1, 1)."""
    hinge: float = leaf(_CHORD, Real(gt=-1, lt=1))
    """c, aileron hinge line in semichords aft of mid-chord, in (-1, 1)."""
    semispan: float = leaf("m", _POSITIVE)
    """l, m (for a typical section: the span the section loads are integrated over)."""
    mass: float = leaf("kg/m", _POSITIVE)
    """m, kg per metre of span."""
    static_moment_pitch: float = leaf("kg m/m", _ANY)
    """S_alpha about the elastic axis, kg m per metre (positive: centre of mass aft)."""
    static_moment_aileron: float = leaf("kg m/m", _ANY)
    """S_beta of the aileron about its hinge, kg m per metre (positive: aft of hinge)."""
    inertia_pitch: float = leaf("kg m^2/m", _POSITIVE)
    """I_alpha of the whole section about the elastic axis, kg m^2 per metre."""
    inertia_aileron: float = leaf("kg m^2/m", _NON_NEGATIVE)
    """I_beta of the aileron about its hinge, kg m^2 per metre (> 0 with an aileron)."""
    bending_stiffness: float = leaf("N m^2", _POSITIVE)
    """k_h = EI, N m^2 (typical section: plunge spring, N/m per metre)."""
    torsion_stiffness: float = leaf("N m^2", _POSITIVE)
    """k_alpha = GJ, N m^2 (typical section: pitch spring, N m/rad per metre)."""
    aileron_stiffness: float = leaf("N m^2", _NON_NEGATIVE)
    """k_beta, the aileron's own torsional stiffness acting on Psi', N m^2
    (typical section: hinge spring, N m/rad per metre; > 0 with an aileron)."""
    hinge_stiffness: float = leaf("N m/rad per m", _NON_NEGATIVE)
    """Distributed hinge spring acting on Psi itself, N m/rad per metre (0: none)."""
    damping_bending: float = leaf("", _RATIO)
    """Modal damping ratio xi_h of bending-dominated modes, in [0, 1)."""
    damping_torsion: float = leaf("", _RATIO)
    """Modal damping ratio xi_alpha of torsion-dominated modes, in [0, 1)."""
    damping_aileron: float = leaf("", _RATIO)
    """Modal damping ratio xi_beta of aileron-dominated modes, in [0, 1)."""


class Air(eqx.Module):
    density: float = leaf("kg/m^3", _POSITIVE)
    """rho, kg/m^3."""


class Model(eqx.Module):
    """Discretisation: all settings, since they fix array shapes."""

    n_bending: int = setting("", Integer(1, 16))
    """N_h, Krylov bending functions."""
    n_torsion: int = setting("", Integer(1, 16))
    """N_alpha, clamped-free torsion sines."""
    n_aileron: int = setting("", Integer(0, 16))
    """N_beta, aileron cosines (0: wing without control surface)."""
    n_strips: int = setting("", Integer(1, 400))
    """Na, equal aerodynamic strips."""
    n_gauss: int = setting("", Integer(8, 512), default=64)
    """Gauss-Legendre points for the exact structural integrals."""
    typical_section: bool = setting("", Flag(), default=False)
    """A rigid typical section on springs (one strip, no mode shapes): a test case."""

    @property
    def n_dof(self) -> int:
        return self.n_bending + self.n_torsion + self.n_aileron


class Dampers(eqx.Module):
    """The damper design: where the hinge dampers sit and how large they are. These are the
    variables a design optimisation moves; every one is a differentiable leaf.

    With one aileron shape (``model.n_aileron = 1``) every station sees the same aileron
    motion, so the positions have no effect; placement needs ``n_aileron >= 2``."""

    positions: Float[ArrayLike, " n_dampers"] = leaf("m", Reals(), vector=True)
    """y_Dj, m from the root, each in [0, l]."""
    viscous_size: Float[ArrayLike, " n_dampers"] = leaf(
        "N m s/rad", Reals(ge=0, broadcast=True), vector=True
    )
    """C_D of each passive viscous hinge damper, N m s/rad."""
    lever_arm: float = leaf("m", _POSITIVE)
    """r_D, m: MR damper stroke x = r_D beta(y_Dj), hinge moment -r_D f."""

    @property
    def n_dampers(self) -> int:
        return int(self.positions.shape[0])


class MRDamper(eqx.Module):
    """Modified Bouc-Wen MR damper with its first-order voltage filter (Eq. 22), SI units.

    f = c0(u) xdot + alpha(u) z,  zdot = -gamma |xdot| z |z|^(n-1) - beta xdot |z|^n + A xdot,
    alpha = alpha_a + alpha_b u,  c0 = c0a + c0b u,  udot = -eta (u - v),  0 <= v <= v_max.
    """

    c0a: float = leaf("N s/m", _NON_NEGATIVE)
    c0b: float = leaf("N s/(m V)", _NON_NEGATIVE)
    alpha_a: float = leaf("N/m", _NON_NEGATIVE)
    alpha_b: float = leaf("N/(m V)", _NON_NEGATIVE)
    gamma: float = leaf("1/m^2", _ANY)
    beta: float = leaf("1/m^2", _ANY)
    """beta_0 of the paper."""
    A: float = leaf("", _POSITIVE)
    """Dimensionless."""
    n: int = setting("", Integer(1, 10))
    """Bouc-Wen exponent: an integer, so |z|^(n-1) z has a clean derivative at z = 0."""
    eta: float = leaf("1/s", _POSITIVE)
    """Voltage-filter rate, 1/s."""
    v_max: float = leaf("V", _POSITIVE, toml="dampers.v_max")
    """Largest command voltage, V (TOML key ``dampers.v_max``, docs/conventions.md §9)."""


def mr_from_paper_units(
    c0a_N_s_per_cm: float = 0.0064,
    c0b_N_s_per_cm_V: float = 0.0052,
    alpha_a_N_per_cm: float = 8.66,
    alpha_b_N_per_cm_V: float = 8.86,
    gamma_per_cm2: float = 300.0,
    beta_per_cm2: float = 300.0,
    A: float = 120.0,
    n: int = 2,
    eta_per_s: float = 80.0,
    v_max: float = 4.0,
) -> MRDamper:
    """The one place where the paper's cm-based Bouc-Wen parameters become SI.

    Defaults are the values printed in Section 4.3.1 of Hu & Zhou (2007); ``v_max`` is the
    voltage axis of their Fig. 8.
    """
    per_cm = 100.0  # 1/cm = 100/m
    return MRDamper(
        c0a=c0a_N_s_per_cm * per_cm,
        c0b=c0b_N_s_per_cm_V * per_cm,
        alpha_a=alpha_a_N_per_cm * per_cm,
        alpha_b=alpha_b_N_per_cm_V * per_cm,
        gamma=gamma_per_cm2 * per_cm**2,
        beta=beta_per_cm2 * per_cm**2,
        A=A,
        n=n,
        eta=eta_per_s,
        v_max=v_max,
    )


def _optional_speed(value):
    # None (absent in TOML) is stored as NaN, so that a scheduled and a fixed design speed
    # give the same tree structure and can share compiled code or a vmapped batch.
    return math.nan if value is None else value


class Control(eqx.Module):
    """Weights and noise of the LQR/LQG design (docs/conventions.md §7)."""

    design_speed: float = eqx.field(
        converter=_optional_speed,
        metadata={"unit": "m/s", "rule": Real(gt=0, optional=True), "toml": None},
    )
    """Fixed design airspeed, m/s; NaN (None, absent) schedules the design on the speed."""
    state_weight: float = leaf("", _POSITIVE)
    """Scalar on the structural-energy state weight blkdiag(K, M, 0)."""
    input_weight: float = leaf("1/(N m)^2", _POSITIVE)
    """r in R = r I."""
    process_noise: float = leaf("(N m)^2 s", _POSITIVE)
    """Intensity of the process noise entering at the damper inputs."""
    measurement_noise: float = leaf("(m or rad)^2 s", _POSITIVE)
    """Intensity of the measurement noise."""

    @property
    def scheduled(self) -> bool:
        """True when the design follows the airspeed (no fixed design speed)."""
        return math.isnan(float(self.design_speed))


class Simulation(eqx.Module):
    """Settings of a time-domain run."""

    duration: float = setting("s", _POSITIVE)
    initial_aileron_deg: float = setting("deg", Real(gt=-90, lt=90))
    """Tip aileron deflection of the initial condition, degrees; not used when
    ``initial_energy`` is given."""
    rtol: float = setting("", Real(ge=1e-13, le=1e-3))
    """Relative tolerance of the solver. Looser than 1e-6, a verdict is checked by a rerun
    100 times tighter (docs/conventions.md §8); looser than 1e-3, the clipped-optimal
    run is wrong by metres per second, so it is refused."""
    atol: float = setting("", Real(gt=0, le=1e-3))
    """Absolute tolerance of the solver, on the states (m, rad and modal coordinates); the
    initial state must exceed it 1e4 times (docs/conventions.md §8)."""
    sample_rate: float = setting("Hz", Real(ge=10, le=1e6), default=1000.0)
    """Rate at which a sampled (digital) law such as clipped-optimal is evaluated and held."""
    initial_mode: str = setting("", Choice(INITIAL_MODES), default="at-flutter-speed")
    """Which critical eigenvector the initial condition is (docs/conventions.md §8): that of
    the uncontrolled wing at its own flutter speed, the same state at every simulated speed
    (``"at-flutter-speed"``), or that at the simulated speed (``"at-speed"``)."""
    initial_energy: float | None = setting("J", Real(gt=0, le=1e9, optional=True), default=None)
    """Structural energy of the initial condition, J; None (absent): the size is set by
    ``initial_aileron_deg`` instead."""


class FlutterSearch(eqx.Module):
    """The speed range a flutter search scans (a property of the preset)."""

    speed_min: float = setting("m/s", _POSITIVE)
    """In [1e-6, 1e6] m/s (``config.validation.SPEED_LOWEST``, ``SPEED_HIGHEST``)."""
    speed_max: float = setting("m/s", _POSITIVE)
    """Must exceed speed_min; in [1e-6, 1e6] m/s as well."""
    n_speeds: int = setting("", Integer(3, 1000), default=16)
    """Probes of the geometric grid that brackets the crossings before the refinement."""


class Parameters(eqx.Module):
    """What the numerics see: a pytree whose float leaves are all differentiable."""

    wing: Wing
    air: Air
    model: Model
    dampers: Dampers
    mr: MRDamper
    control: Control


class Config(eqx.Module):
    """Everything that defines one run: the parameters, the settings, the preset's name."""

    wing: Wing
    air: Air
    model: Model
    dampers: Dampers
    mr: MRDamper
    control: Control
    simulation: Simulation
    flutter: FlutterSearch
    name: str = eqx.field(static=True, default="custom")
    """Preset the configuration was built from (provenance only)."""

    @property
    def parameters(self) -> Parameters:
        # Built once per Config (a few hundred microseconds each, and every service asks
        # several times a call); the Config is immutable, so the cached one stays right.
        cached = self.__dict__.get("_parameters")
        if cached is None:
            cached = Parameters(
                wing=self.wing,
                air=self.air,
                model=self.model,
                dampers=self.dampers,
                mr=self.mr,
                control=self.control,
            )
            object.__setattr__(self, "_parameters", cached)
        return cached


PARAMETER_SECTIONS = tuple(f.name for f in dataclasses.fields(Parameters))
SETTING_SECTIONS = ("simulation", "flutter")


def scale_stiffness(tree, factor):
    """The same Config or Parameters with k_h, k_alpha, k_beta and the hinge spring times
    ``factor`` (which may be traced: the calibration differentiates through it)."""
    w = tree.wing
    wing = dataclasses.replace(
        w,
        bending_stiffness=w.bending_stiffness * factor,
        torsion_stiffness=w.torsion_stiffness * factor,
        aileron_stiffness=w.aileron_stiffness * factor,
        hinge_stiffness=w.hinge_stiffness * factor,
    )
    return dataclasses.replace(tree, wing=wing)
