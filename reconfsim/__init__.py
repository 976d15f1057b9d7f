"""reconfsim: a Pinocchio-based simulator of a 6-DOF reconfigurable space manipulator.

Paper: Merat, Aghili, Su, "Modeling, Control and Simulation of a 6-DOF Reconfigurable Space
Manipulator with Lockable Cylindrical Joints". Corrections: docs/PHYSICS.md.
"""

import sys as _sys

from .cache import use_kernel_cache as _use_kernel_cache

_use_kernel_cache()  # before any module compiles a kernel (reconfsim.cache: why)

# Under ``python -m reconfsim`` the names are imported on first use (PEP 562), so the CLI's own
# handlers are in place before numpy, Pinocchio and numba load: a Ctrl-C during those imports
# is one line ("interrupted while starting"), not a traceback. (runpy imports the package while
# argv[0] is still "-m".) Everywhere else they are imported here, as usual: ``simulate`` is
# both a submodule and a function, and only an import here keeps the name the function.
_EXPORTS = {
    "constraint": ("DIRECTIONS", "DockConstraint", "projector"),
    "dynamics": ("ClosedChainDynamics", "projected_acceleration"),
    "errors": ("ReconfsimError", "SingularConfigurationError"),
    "experiment": ("Experiment", "diagnose", "prepare"),
    "model": ("ACTIVE_JOINTS", "CYLINDERS", "Arm", "canonical_theta0", "expand_urdf",
              "load_arm"),
    "oracles": ("ProximalWeld", "kkt_acceleration"),
    "plan_report": ("plan",),
    "pipeline": ("RunResult", "format_summary", "run"),
    "results": ("summarize", "trajectory_arrays", "write_run"),
    "scenarios": ("Scenario", "builtin_names", "load_scenario"),
    "simulate": ("ClosedLoop", "ControlLaw", "IntegratorSettings", "Trajectory", "simulate"),
    "store": ("Result", "read_result"),
    "viz": ("write_replay_html",),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}
_ALIASES = {"load_scenario": "load", "plan": "plan_scenario"}


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'reconfsim' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{module}", __name__), _ALIASES.get(name, name))
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if _sys.argv[:1] != ["-m"]:
    for _name in _MODULE_OF:
        __getattr__(_name)
    del _name


__version__ = "0.1.0"

__all__ = [
    "ACTIVE_JOINTS", "CYLINDERS", "DIRECTIONS", "Arm", "ClosedChainDynamics", "ClosedLoop",
    "ControlLaw", "DockConstraint", "Experiment", "IntegratorSettings", "ProximalWeld",
    "ReconfsimError", "Result", "RunResult", "Scenario", "SingularConfigurationError",
    "Trajectory", "builtin_names", "canonical_theta0", "diagnose", "expand_urdf",
    "format_summary", "kkt_acceleration", "load_arm", "load_scenario", "prepare",
    "plan", "projected_acceleration", "projector", "read_result", "run", "simulate",
    "summarize", "trajectory_arrays", "write_replay_html", "write_run", "__version__",
]
