"""harwing_jax: a differentiable flutter model of a HAR wing with aileron and hinge dampers.

Float64 is required: call ``jax.config.update("jax_enable_x64", True)`` before use (the
``harwing`` command, the tests and the studies do); importing the package does not.

Importing the package does one thing to the process: unless ``XLA_FLAGS`` already says
otherwise, it asks XLA for single-threaded Eigen kernels on the CPU
(``--xla_cpu_multi_thread_eigen=false``): the matrices here are too small for threads to pay.
It takes effect only if JAX has not started its CPU backend yet. (jaxlib spreads a batched
LAPACK call over XLA's CPU thread pool and waits for it there, so batched calls that occupy
every thread of the pool at once deadlock; the programs keep at most one in flight, see
:mod:`harwing_jax.analysis.spectrum` and :mod:`harwing_jax.services.batch`.)
"""

import os as _os

if "xla_cpu_multi_thread_eigen" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (
        _os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false"
    ).strip()

__version__ = "0.2.0"

# Every public name is imported on first use (PEP 562), JAX included: the ``harwing``
# command checks the environment JAX reads at its import (JAX_NUM_CPU_DEVICES) before
# anything imports JAX, and the flutter path should not pay for the time domain (diffrax),
# the optimisers (optax, optimistix) or the plots.
_MODULES = (
    "analysis",
    "config",
    "control",
    "design",
    "devices",
    "model",
    "params",
    "presets",
    "programs",
    "services",
    "simulate",
    "status",
)
_NAMES = {
    "analysis": ("CriticalPoint", "Sweep", "critical_point", "eigen_sweep"),
    "config": ("load_config", "to_toml", "validate"),
    "control": (
        "AbstractController",
        "AbstractScheme",
        "ClosedLoop",
        "Passive",
        "Uncontrolled",
        "scheme_named",
    ),
    "devices": ("AbstractHingeDevice", "ViscousDamper"),
    "model": ("Plant", "assemble"),
    "params": ("Config", "Parameters"),
    "presets": ("preset",),
    "services.api": (
        "FlutterReport",
        "flutter",
        "flutter_point",
        "flutter_speed_gradient",
        "system",
    ),
    "services.calibration": ("calibrate",),
    "services.describing": ("describing_boundary",),
    "services.design": ("optimize", "semi_active_design"),
    "services.stability_map": ("stability_map",),
    "services.sweep": ("sweep",),
    "status": ("Status",),
}
_LAZY = {name: (f"harwing_jax.{name}", None) for name in _MODULES}
_LAZY.update(
    (name, (f"harwing_jax.{module}", name)) for module, names in _NAMES.items() for name in names
)


def __getattr__(name: str):
    from .lazy import load

    return load(globals(), _LAZY, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
