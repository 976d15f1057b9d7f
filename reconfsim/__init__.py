"""reconfsim: a Pinocchio-based simulator of a 6-DOF reconfigurable space manipulator.

Paper: Merat, Aghili, Su, "Modeling, Control and Simulation of a 6-DOF Reconfigurable Space
Manipulator with Lockable Cylindrical Joints". Corrections: docs/PHYSICS.md.
"""

from .constraint import DIRECTIONS, DockConstraint, projector
from .dynamics import ClosedChainDynamics, projected_acceleration
from .errors import ReconfsimError, SingularConfigurationError
from .experiment import Experiment, diagnose, prepare
from .model import ACTIVE_JOINTS, CYLINDERS, Arm, canonical_theta0, expand_urdf, load_arm
from .oracles import ProximalWeld, kkt_acceleration
from .pipeline import RunResult, execute, run_scenario
from .results import format_summary, summarize, trajectory_arrays, write_run
from .scenarios import Scenario, builtin_names
from .scenarios import load as load_scenario
from .simulate import ClosedLoop, ControlLaw, IntegratorSettings, Trajectory, simulate
from .store import Result, read_result

__version__ = "0.1.0"

__all__ = [
    "ACTIVE_JOINTS", "CYLINDERS", "DIRECTIONS", "Arm", "ClosedChainDynamics", "ClosedLoop",
    "ControlLaw", "DockConstraint", "Experiment", "IntegratorSettings", "ProximalWeld",
    "ReconfsimError", "Result", "RunResult", "Scenario", "SingularConfigurationError",
    "Trajectory", "builtin_names", "canonical_theta0", "diagnose", "execute", "expand_urdf",
    "format_summary", "kkt_acceleration", "load_arm", "load_scenario", "prepare",
    "projected_acceleration", "projector", "read_result", "run_scenario", "simulate",
    "summarize", "trajectory_arrays", "write_run", "__version__",
]
