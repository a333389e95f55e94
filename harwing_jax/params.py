"""Model inputs as immutable pytrees, and the named presets.

Every float a user may differentiate is a pytree leaf; every integer that fixes an array
shape (mode counts, strips, quadrature order, number of dampers) is static. Units are SI
throughout; the only place where the paper's cm-based MR damper units are converted is
:func:`mr_from_paper_units`.

Conventions (SPEC 1): plunge h positive down, pitch alpha positive nose-up, aileron beta
positive trailing edge down, all relative to the elastic axis / hinge line; ``a`` and ``c``
are the elastic axis and hinge line in semichords aft of mid-chord.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import numpy as np

__all__ = [
    "Wing",
    "Air",
    "Model",
    "Dampers",
    "MRDamper",
    "Control",
    "Simulation",
    "FlutterSearch",
    "Config",
    "mr_from_paper_units",
    "PRESETS",
    "preset",
    "hu_zhou_2007_literal",
    "hu_zhou_2007",
    "goland",
    "typical_section",
    "CALIBRATED_STIFFNESS_FACTOR",
]


class Wing(eqx.Module):
    """Structural and geometric properties of the wing-aileron, uniform along the span."""

    semichord: float
    """b, m."""
    elastic_axis: float
    """a, semichords aft of mid-chord, in (-1, 1)."""
    hinge: float
    """c, aileron hinge line in semichords aft of mid-chord, in (-1, 1)."""
    semispan: float
    """l, m (for a typical section: the span the section loads are integrated over)."""
    mass: float
    """m, kg per metre of span."""
    static_moment_pitch: float
    """S_alpha about the elastic axis, kg m per metre (positive: centre of mass aft)."""
    static_moment_aileron: float
    """S_beta of the aileron about its hinge, kg m per metre (positive: aft of hinge)."""
    inertia_pitch: float
    """I_alpha of the whole section about the elastic axis, kg m^2 per metre."""
    inertia_aileron: float
    """I_beta of the aileron about its hinge, kg m^2 per metre."""
    bending_stiffness: float
    """k_h = EI, N m^2 (typical section: plunge spring, N/m per metre)."""
    torsion_stiffness: float
    """k_alpha = GJ, N m^2 (typical section: pitch spring, N m/rad per metre)."""
    aileron_stiffness: float
    """k_beta, the aileron's own torsional stiffness acting on Psi', N m^2
    (typical section: hinge spring, N m/rad per metre)."""
    hinge_stiffness: float
    """Distributed hinge spring acting on Psi itself, N m/rad per metre (0: none)."""
    damping_bending: float
    """Modal damping ratio xi_h of bending-dominated modes."""
    damping_torsion: float
    """Modal damping ratio xi_alpha of torsion-dominated modes."""
    damping_aileron: float
    """Modal damping ratio xi_beta of aileron-dominated modes."""


class Air(eqx.Module):
    density: float
    """rho, kg/m^3."""


class Model(eqx.Module):
    """Discretisation: all static, since they fix array shapes."""

    n_bending: int = eqx.field(static=True)
    """N_h, Krylov bending functions (>= 1)."""
    n_torsion: int = eqx.field(static=True)
    """N_alpha, clamped-free torsion sines (>= 1)."""
    n_aileron: int = eqx.field(static=True)
    """N_beta, aileron cosines (0: wing without control surface)."""
    n_strips: int = eqx.field(static=True)
    """Na, equal aerodynamic strips."""
    n_gauss: int = eqx.field(static=True, default=64)
    """Gauss-Legendre points for the exact structural integrals."""
    typical_section: bool = eqx.field(static=True, default=False)
    """A rigid typical section on springs (one strip, no mode shapes): a test case."""

    @property
    def n_dof(self) -> int:
        return self.n_bending + self.n_torsion + self.n_aileron


class Dampers(eqx.Module):
    """Hinge dampers along the span: their stations are differentiable leaves."""

    positions: np.ndarray
    """y_Dj, m from the root, shape (n_dampers,), each in [0, l]."""
    viscous_size: np.ndarray
    """C_D of each passive viscous hinge damper, N m s/rad, shape (n_dampers,)."""
    lever_arm: float
    """r_D, m: MR damper stroke x = r_D beta, hinge moment -r_D f."""
    v_max: float
    """Vmax of the MR damper command, V."""

    @property
    def n_dampers(self) -> int:
        return int(np.shape(self.positions)[0])


class MRDamper(eqx.Module):
    """Modified Bouc-Wen MR damper (SPEC 6), SI units."""

    c0a: float
    """N s/m."""
    c0b: float
    """N s/(m V)."""
    alpha_a: float
    """N/m."""
    alpha_b: float
    """N/(m V)."""
    gamma: float
    """m^-2."""
    beta: float
    """m^-2 (beta_0 of the paper)."""
    A: float
    """Dimensionless."""
    n: float
    """Bouc-Wen exponent, dimensionless."""
    eta: float
    """Voltage-filter rate, 1/s."""


def mr_from_paper_units(
    c0a_N_s_per_cm: float = 0.0064,
    c0b_N_s_per_cm_V: float = 0.0052,
    alpha_a_N_per_cm: float = 8.66,
    alpha_b_N_per_cm_V: float = 8.86,
    gamma_per_cm2: float = 300.0,
    beta_per_cm2: float = 300.0,
    A: float = 120.0,
    n: float = 2.0,
    eta_per_s: float = 80.0,
) -> MRDamper:
    """The one place where the paper's cm-based Bouc-Wen parameters become SI.

    Defaults are the values printed in Section 4.3.1 of Hu & Zhou (2007).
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
    )


class Control(eqx.Module):
    """Controller design weights (used by the LQR/LQG design of the control layer)."""

    design_speed: float | None
    """Fixed design airspeed, m/s; None schedules the design on the simulated speed."""
    state_weight: float
    """Scalar on the structural-energy state weight blkdiag(K, M, 0)."""
    input_weight: float
    """r in R = r I, 1/(N m)^2 scale."""
    process_noise: float
    """Intensity of the process noise entering at the damper inputs, (N m)^2 s."""
    measurement_noise: float
    """Intensity of the measurement noise, (m or rad)^2 s."""


class Simulation(eqx.Module):
    duration: float
    """s."""
    initial_aileron_deg: float
    """Tip aileron deflection of the initial condition, degrees."""
    rtol: float
    atol: float


class FlutterSearch(eqx.Module):
    """The speed range a flutter search scans (a property of the preset)."""

    speed_min: float
    """m/s, > 0."""
    speed_max: float
    """m/s, > speed_min."""
    n_speeds: int = eqx.field(static=True, default=200)
    """Grid points of the bracketing scan before the bisection refinement."""


class Config(eqx.Module):
    """Everything that defines one run; a pytree whose float leaves are differentiable."""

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


# Stiffness factor F that makes the uncontrolled Table 1 wing flutter at 12.5 m/s.
# Computed by `harwing calibrate --target-flutter-speed 12.5` on the literal preset;
# tests/test_flutter.py::test_stored_calibration_factor_is_recomputed recomputes it.
CALIBRATED_STIFFNESS_FACTOR = 2017.7982304010


def _default_mr() -> MRDamper:
    return mr_from_paper_units()


def _default_control() -> Control:
    return Control(
        design_speed=None,
        state_weight=1.0,
        input_weight=1.0,
        process_noise=1.0,
        measurement_noise=1e-6,
    )


def _default_simulation() -> Simulation:
    return Simulation(duration=8.0, initial_aileron_deg=10.0, rtol=1e-8, atol=1e-10)


def hu_zhou_2007_literal() -> Config:
    """Table 1 of Hu & Zhou (2007) read literally, sea-level air (SPEC 5)."""
    semispan = 4.0
    wing = Wing(
        semichord=0.5,
        elastic_axis=0.2,
        hinge=0.6,
        semispan=semispan,
        mass=51.1,
        static_moment_pitch=11.685,
        static_moment_aileron=1.5,
        inertia_pitch=3.5234,
        inertia_aileron=0.2,
        bending_stiffness=43.572,
        torsion_stiffness=96.032,
        aileron_stiffness=20.834,
        hinge_stiffness=0.0,
        damping_bending=0.03,
        damping_torsion=0.08,
        damping_aileron=0.02,
    )
    return Config(
        wing=wing,
        air=Air(density=1.225),
        model=Model(n_bending=2, n_torsion=1, n_aileron=1, n_strips=20),
        dampers=Dampers(
            positions=np.array([semispan / 3.0, semispan]),
            viscous_size=np.array([5.0, 5.0]),
            lever_arm=1.0,
            v_max=4.0,
        ),
        mr=_default_mr(),
        control=_default_control(),
        simulation=_default_simulation(),
        flutter=FlutterSearch(speed_min=0.01, speed_max=2.0),
        name="hu-zhou-2007-literal",
    )


def scale_stiffness(cfg: Config, factor: float) -> Config:
    """The same wing with k_h, k_alpha, k_beta (and the hinge spring) times ``factor``."""
    w = cfg.wing
    wing = dataclasses.replace(
        w,
        bending_stiffness=w.bending_stiffness * factor,
        torsion_stiffness=w.torsion_stiffness * factor,
        aileron_stiffness=w.aileron_stiffness * factor,
        hinge_stiffness=w.hinge_stiffness * factor,
    )
    return dataclasses.replace(cfg, wing=wing)


def hu_zhou_2007() -> Config:
    """Table 1 with the stiffnesses scaled by the calibrated factor F (the default)."""
    base = scale_stiffness(hu_zhou_2007_literal(), CALIBRATED_STIFFNESS_FACTOR)
    return dataclasses.replace(
        base,
        flutter=FlutterSearch(speed_min=0.5, speed_max=40.0),
        name="hu-zhou-2007",
    )


def goland() -> Config:
    """The Goland (1945) cantilever wing, no control surface (SPEC 5)."""
    chord = 1.8288
    b = chord / 2.0
    mass = 35.71
    x_ea = 0.33 * chord
    x_cg = 0.43 * chord
    wing = Wing(
        semichord=b,
        elastic_axis=x_ea / b - 1.0,
        hinge=0.6,  # unused: there is no aileron (n_aileron = 0)
        semispan=6.096,
        mass=mass,
        static_moment_pitch=mass * (x_cg - x_ea),
        static_moment_aileron=0.0,
        inertia_pitch=8.64,
        inertia_aileron=0.0,
        bending_stiffness=9.77e6,
        torsion_stiffness=0.987e6,
        aileron_stiffness=0.0,
        hinge_stiffness=0.0,
        damping_bending=0.0,
        damping_torsion=0.0,
        damping_aileron=0.0,
    )
    return Config(
        wing=wing,
        air=Air(density=1.225),
        model=Model(n_bending=4, n_torsion=3, n_aileron=0, n_strips=30),
        dampers=Dampers(
            positions=np.zeros((0,)), viscous_size=np.zeros((0,)), lever_arm=1.0, v_max=4.0
        ),
        mr=_default_mr(),
        control=_default_control(),
        simulation=_default_simulation(),
        flutter=FlutterSearch(speed_min=10.0, speed_max=250.0),
        name="goland",
    )


def typical_section() -> Config:
    """Hodges & Pierce's typical section (Introduction to Structural Dynamics and
    Aeroelasticity, Sec. 5.5): a = -1/5, e = -1/10, mu = 20, r^2 = 6/25, sigma = 2/5,
    made dimensional with b = 1 m, rho = 1 kg/m^3 and omega_theta = 1 rad/s, so that the
    flutter speed in m/s is the reduced speed U/(b omega_theta)."""
    b, rho, omega_theta = 1.0, 1.0, 1.0
    a, e, mu, r2, sigma = -0.2, -0.1, 20.0, 6.0 / 25.0, 0.4
    mass = mu * np.pi * rho * b**2
    inertia = r2 * mass * b**2
    wing = Wing(
        semichord=b,
        elastic_axis=a,
        hinge=0.6,  # unused: no aileron
        semispan=1.0,
        mass=mass,
        static_moment_pitch=mass * (e - a) * b,
        static_moment_aileron=0.0,
        inertia_pitch=inertia,
        inertia_aileron=0.0,
        bending_stiffness=mass * (sigma * omega_theta) ** 2,
        torsion_stiffness=inertia * omega_theta**2,
        aileron_stiffness=0.0,
        hinge_stiffness=0.0,
        damping_bending=0.0,
        damping_torsion=0.0,
        damping_aileron=0.0,
    )
    return Config(
        wing=wing,
        air=Air(density=rho),
        model=Model(n_bending=1, n_torsion=1, n_aileron=0, n_strips=1, typical_section=True),
        dampers=Dampers(
            positions=np.zeros((0,)), viscous_size=np.zeros((0,)), lever_arm=1.0, v_max=4.0
        ),
        mr=_default_mr(),
        control=_default_control(),
        simulation=_default_simulation(),
        flutter=FlutterSearch(speed_min=0.05, speed_max=5.0),
        name="typical-section",
    )


PRESETS = {
    "hu-zhou-2007": hu_zhou_2007,
    "hu-zhou-2007-literal": hu_zhou_2007_literal,
    "goland": goland,
    "typical-section": typical_section,
}


def preset(name: str) -> Config:
    """The named preset; raises ValueError listing the names that exist."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(
            f"preset: unknown name {name!r}; allowed: {', '.join(sorted(PRESETS))}"
        ) from None


def as_arrays(tree):
    """The same pytree with every float leaf a float64 JAX array, so that it can be
    differentiated (equinox's filtered transforms only differentiate arrays)."""
    import jax.numpy as jnp
    import jax.tree_util as jtu

    def convert(x):
        if isinstance(x, bool | int) and not isinstance(x, float):
            return x
        if isinstance(x, float | np.floating) or (
            isinstance(x, np.ndarray) and np.issubdtype(x.dtype, np.floating)
        ):
            return jnp.asarray(x, dtype=jnp.float64)
        return x

    return jtu.tree_map(convert, tree)
