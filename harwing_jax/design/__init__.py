"""Design on top of the analyses: the stiffness calibration, and the damper design's
objectives (:mod:`.objectives`, found by name in :mod:`.registry`), variables
(:mod:`.space`), start designs (:mod:`.starts`) and optimisers (:mod:`.optimize`: the
active-set SQP of :mod:`.sqp` and projected Adam of :mod:`.adam`), all pure and jittable
but for the host-side choice of starts."""

# Imported on first use (PEP 562): the calibration needs optimistix, the optimisers optax,
# the time-domain objective diffrax; a flutter call needs none of them.
_LAZY = {
    "calibrate_stiffness": ("harwing_jax.design.calibrate", "calibrate_stiffness"),
    "AbstractObjective": ("harwing_jax.design.objectives", "AbstractObjective"),
    "Evaluation": ("harwing_jax.design.objectives", "Evaluation"),
    "FlutterMargin": ("harwing_jax.design.objectives", "FlutterMargin"),
    "FlutterSpeed": ("harwing_jax.design.objectives", "FlutterSpeed"),
    "LyapunovEnergy": ("harwing_jax.design.objectives", "LyapunovEnergy"),
    "ks_max": ("harwing_jax.design.objectives", "ks_max"),
    "METHODS": ("harwing_jax.design.optimize", "METHODS"),
    "History": ("harwing_jax.design.optimize", "History"),
    "OptimizerSettings": ("harwing_jax.design.optimize", "OptimizerSettings"),
    "StartState": ("harwing_jax.design.optimize", "StartState"),
    "advance": ("harwing_jax.design.optimize", "advance"),
    "begin": ("harwing_jax.design.optimize", "begin"),
    "Problem": ("harwing_jax.design.problem", "Problem"),
    "kkt": ("harwing_jax.design.problem", "kkt"),
    "QPSolution": ("harwing_jax.design.qp", "QPSolution"),
    "solve_qp": ("harwing_jax.design.qp", "solve_qp"),
    "VARIABLES": ("harwing_jax.design.space", "VARIABLES"),
    "DesignSpace": ("harwing_jax.design.space", "DesignSpace"),
    "project_budget": ("harwing_jax.design.space", "project_budget"),
    "SemiActiveSpeed": ("harwing_jax.design.semi_active", "SemiActiveSpeed"),
    "Start": ("harwing_jax.design.starts", "Start"),
    "edge_starts": ("harwing_jax.design.starts", "edge_starts"),
    "latin_starts": ("harwing_jax.design.starts", "latin_starts"),
    "polish_moves": ("harwing_jax.design.starts", "polish_moves"),
    "TimeEnergy": ("harwing_jax.design.time_energy", "TimeEnergy"),
    "TimeEnergySettings": ("harwing_jax.design.time_energy", "TimeEnergySettings"),
}


def __getattr__(name: str):
    from ..lazy import load

    return load(globals(), _LAZY, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
