"""reconfsim: a Pinocchio-based simulator of a 6-DOF reconfigurable space manipulator.

Paper: Merat, Aghili, Su, "Modeling, Control and Simulation of a 6-DOF Reconfigurable Space
Manipulator with Lockable Cylindrical Joints". Corrections: shared/PHYSICS.md.
"""

from .constraint import DIRECTIONS, DockConstraint, projector
from .dynamics import ClosedChainDynamics, projected_acceleration
from .errors import ReconfsimError, SingularConfigurationError
from .experiment import Experiment, RunResult, diagnose, prepare, run_scenario
from .model import ACTIVE_JOINTS, CYLINDERS, Arm, canonical_theta0, expand_urdf, load_arm
from .scenarios import Scenario, builtin_names
from .scenarios import load as load_scenario
from .simulate import ClosedLoop, ControlLaw, IntegratorSettings, Trajectory, simulate

__version__ = "0.1.0"

__all__ = [
    "ACTIVE_JOINTS", "CYLINDERS", "DIRECTIONS", "Arm", "ClosedChainDynamics", "ClosedLoop",
    "ControlLaw", "DockConstraint", "Experiment", "IntegratorSettings", "ReconfsimError",
    "RunResult", "Scenario", "SingularConfigurationError", "Trajectory", "builtin_names",
    "canonical_theta0", "diagnose", "expand_urdf", "load_arm", "load_scenario", "prepare",
    "projected_acceleration", "projector", "run_scenario", "simulate", "__version__",
]
