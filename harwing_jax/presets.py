"""The named configurations: the paper's wing (literal and calibrated) and two benchmarks.

A preset is a function returning a fresh :class:`~harwing_jax.params.Config`; each carries a
flutter search range suited to it (docs/conventions.md §5).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .params import (
    Air,
    Config,
    Control,
    Dampers,
    FlutterSearch,
    Model,
    MRDamper,
    Simulation,
    Wing,
    mr_from_paper_units,
    scale_stiffness,
)

__all__ = [
    "CALIBRATED_STIFFNESS_FACTOR",
    "DEFAULT_PRESET",
    "PRESETS",
    "goland",
    "hu_zhou_2007",
    "hu_zhou_2007_literal",
    "preset",
    "typical_section",
]

DEFAULT_PRESET = "hu-zhou-2007"

# Stiffness factor F that makes the uncontrolled Table 1 wing flutter at 12.5 m/s.
# Computed by `harwing calibrate --target-flutter-speed 12.5` on the literal preset;
# tests/test_flutter.py::test_stored_calibration_factor_is_recomputed recomputes it.
CALIBRATED_STIFFNESS_FACTOR = 2017.7982304010

# Eq. 26: the viscous hinge dampers closest to the LQR gain of the hu-zhou-2007 wing designed
# at its flutter speed, 12.5 m/s, with the default weights (harwing_jax.control.lqg.
# fit_viscous); tests/test_control_schemes.py recomputes it. N m s/rad per damper.
EQ26_VISCOUS_SIZE = 4.1741919459

LEVER_ARM = 0.2
"""r_D, m (docs/conventions.md §6). The paper gives none. At 1 m (damper force in N equal to
hinge moment in N m) the 0 V Bouc-Wen friction (alpha_a z_u r_D = 3.87 N m) alone holds the
aileron at the paper's 10 degree initial deflection (at 16 m/s its rate over the last half of
the run stays below 1e-5 rad/s): clipped-optimal and Vmax then decay at every speed up to
31 m/s, so the 'does not decay' criterion measures friction locking. At 0.2 m (0.77
N m at 0 V) the 0 V damper no longer holds the 10 degree aileron (mr-off flutters at 14.97
m/s) and every MR scheme has a flutter speed to compare; the README's sensitivity table gives
0.05 to 1 m."""


def _mr() -> MRDamper:
    return mr_from_paper_units()


def _control() -> Control:
    # Bryson's rule on the hu-zhou-2007 wing (the paper gives no weights): the state weight
    # 0.6 = 1 / (2 E0) for E0 = 0.83 J (the 10 degree initial condition has 0.7533 J, which
    # would give 0.664; 0.6 is kept since every pinned controlled result uses it); the
    # input weight 1 / M_sat^2, M_sat = r_D (alpha_a + alpha_b v_max) z_u = 3.94 N m the
    # largest hinge moment an MR damper on LEVER_ARM delivers, so the LQG asks for moments
    # the dampers can give. W/V = 1e6: a larger ratio only speeds up the estimator's poles.
    return Control(
        design_speed=None,
        state_weight=0.6,
        input_weight=0.064,
        process_noise=1.0,
        measurement_noise=1e-6,
    )


def _simulation() -> Simulation:
    return Simulation(duration=8.0, initial_aileron_deg=10.0, rtol=1e-8, atol=1e-10)


def _no_dampers() -> Dampers:
    return Dampers(positions=np.zeros((0,)), viscous_size=np.zeros((0,)), lever_arm=1.0)


def _config(name, wing, density, model, dampers, speeds) -> Config:
    """A preset's Config: its wing, air, model, dampers and flutter search range, with the
    paper's MR damper and the default controller weights and simulation settings."""
    return Config(
        wing=wing,
        air=Air(density=density),
        model=model,
        dampers=dampers,
        mr=_mr(),
        control=_control(),
        simulation=_simulation(),
        flutter=FlutterSearch(speed_min=speeds[0], speed_max=speeds[1]),
        name=name,
    )


def hu_zhou_2007_literal() -> Config:
    """Table 1 of Hu & Zhou (2007) read literally, sea-level air (docs/conventions.md §5)."""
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
    dampers = Dampers(
        positions=[semispan / 3.0, semispan], viscous_size=[5.0, 5.0], lever_arm=LEVER_ARM
    )
    model = Model(n_bending=2, n_torsion=1, n_aileron=1, n_strips=20)
    return _config("hu-zhou-2007-literal", wing, 1.225, model, dampers, (0.01, 2.0))


def hu_zhou_2007() -> Config:
    """Table 1 with the stiffnesses scaled by the calibrated factor F (the default)."""
    base = scale_stiffness(hu_zhou_2007_literal(), CALIBRATED_STIFFNESS_FACTOR)
    dampers = dataclasses.replace(
        base.dampers, viscous_size=np.full(base.dampers.n_dampers, EQ26_VISCOUS_SIZE)
    )
    return dataclasses.replace(
        base,
        dampers=dampers,
        flutter=FlutterSearch(speed_min=0.5, speed_max=40.0),
        name="hu-zhou-2007",
    )


def goland() -> Config:
    """The Goland (1945) cantilever wing, no control surface (docs/conventions.md §5)."""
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
    model = Model(n_bending=4, n_torsion=3, n_aileron=0, n_strips=30)
    return _config("goland", wing, 1.225, model, _no_dampers(), (10.0, 250.0))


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
    model = Model(n_bending=1, n_torsion=1, n_aileron=0, n_strips=1, typical_section=True)
    return _config("typical-section", wing, rho, model, _no_dampers(), (0.05, 5.0))


PRESETS = {
    "hu-zhou-2007": hu_zhou_2007,
    "hu-zhou-2007-literal": hu_zhou_2007_literal,
    "goland": goland,
    "typical-section": typical_section,
}


def preset(name: str) -> Config:
    """The named preset; raises ValueError listing the names that exist."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"preset: unknown name {name!r}; allowed: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]()
