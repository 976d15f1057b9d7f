"""Drake: the same URDF through Drake's parser into a discrete ``MultibodyPlant`` (fixed
``time_step``, the SAP solver, which handles the weld), the base link welded to the world, the
dock as ``AddWeldConstraint`` between the world at the dock pose and the EE link, gravity off and
no scene graph (no contact); the torque function as a first-order-hold ``TrajectorySource`` into
the plant's applied generalized force port (Drake's velocity order, mapped by joint name).
"""

from __future__ import annotations

import time

import numpy as np

from .problem import Problem


def build(problem: Problem, time_step: float):
    """(diagram, plant, position index, velocity index) in Pinocchio's joint order: index i of
    Pinocchio's joint i in Drake's q and v."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import DiscreteContactApproximation, MultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=time_step))
    Parser(plant).AddModelsFromString(problem.urdf, "urdf")
    base = plant.GetFrameByName(_base_link(problem.urdf))
    plant.WeldFrames(plant.world_frame(), base)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.AddWeldConstraint(plant.world_body(), RigidTransform(problem.dock.homogeneous),
                            plant.GetBodyByName(problem.ee_link), RigidTransform())
    plant.Finalize()
    joints = [plant.GetJointByName(n) for n in problem.joint_names]
    qi = np.array([j.position_start() for j in joints])
    vi = np.array([j.velocity_start() for j in joints])
    if problem.tau_knots is not None:
        t, tau = problem.tau_knots
        drake_tau = np.zeros((plant.num_velocities(), len(t)))
        drake_tau[vi] = np.asarray(tau).T
        source = builder.AddSystem(TrajectorySource(
            PiecewisePolynomial.FirstOrderHold(np.asarray(t), drake_tau)))
        builder.Connect(source.get_output_port(), plant.get_applied_generalized_force_input_port())
    return builder.Build(), plant, qi, vi


def _base_link(urdf: str) -> str:
    """The URDF's root link (the one that is no joint's child)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf)
    links = [e.get("name") for e in root.findall("link")]
    children = {e.find("child").get("link") for e in root.findall("joint")}
    return next(n for n in links if n not in children)


def _at(problem: Problem, q: np.ndarray):
    """(diagram, plant, its context at q (Pinocchio's order), velocity index): the caller holds
    the diagram, which owns the plant."""
    diagram, plant, qi, vi = build(problem, 1e-3)
    context = plant.CreateDefaultContext()
    qd = np.zeros(plant.num_positions())
    qd[qi] = q
    plant.SetPositions(context, qd)
    return diagram, plant, context, vi


def mass_matrix(problem: Problem, q: np.ndarray) -> np.ndarray:
    """Drake's M(q) in Pinocchio's joint order."""
    diagram, plant, context, vi = _at(problem, q)
    return plant.CalcMassMatrix(context)[np.ix_(vi, vi)]


def simulate(problem: Problem, time_step: float):
    """(Q, V) at the problem's sample times and the wall time of the stepping [s]."""
    from pydrake.systems.analysis import Simulator

    diagram, plant, qi, vi = build(problem, time_step)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    qd, vd = np.zeros(plant.num_positions()), np.zeros(plant.num_velocities())
    qd[qi], vd[vi] = problem.q0, problem.v0
    plant.SetPositions(plant_context, qd)
    plant.SetVelocities(plant_context, vd)
    simulator.Initialize()
    times = problem.sample_times
    Q, V = np.empty((len(times), len(qi))), np.empty((len(times), len(vi)))
    Q[0], V[0] = problem.q0, problem.v0
    start = time.perf_counter()
    for k in range(1, len(times)):
        simulator.AdvanceTo(times[k])
        Q[k] = plant.GetPositions(plant_context)[qi]
        V[k] = plant.GetVelocities(plant_context)[vi]
    return Q, V, time.perf_counter() - start


def ee_pose(problem: Problem, q: np.ndarray) -> np.ndarray:
    """The EE link's world pose (4 x 4) at q in Drake's kinematics."""
    diagram, plant, context, _ = _at(problem, q)
    return plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(problem.ee_link)).GetAsMatrix4()
