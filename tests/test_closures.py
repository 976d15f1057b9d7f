"""General loop closures and force elements: several closures at once against Pinocchio's
constraintDynamics (Talos from example-robot-data), the arm's dock as one closure against Eq. (9),
exact Jacobians and bias accelerations against finite differences, a closure Jacobian that is
rank-deficient everywhere (a double parallelogram), springs, dampers, time-dependent torques,
and mechanism scenarios from a user's files."""

from importlib.metadata import distribution

import numpy as np
import pinocchio as pin
import pytest
from conftest import consistent_states
from helpers import planar_joint, planar_link, point_frame, refused_edit

import reconfsim as rs
from reconfsim import cli
from reconfsim.chain.closures import Closure
from reconfsim.chain.forces import JointTorque
from reconfsim.chain.mechanism import Mechanism, MechanismSystem, initial_state
from reconfsim.chain.oracles import ProximalClosures, ProximalWeld, kkt_with
from reconfsim.chain.stepping import IntegratorSettings, simulate

SIX = ("x", "y", "z", "rx", "ry", "rz")


def forced(system, q, v, tau):
    """(q'', lambda, rank) of the system at (q, v) with an extra generalized force tau."""
    torques = [JointTorque(n, float(t)) for n, t in zip(list(system.model.names)[1:], tau)]
    mech = system.mechanism
    other = MechanismSystem(Mechanism(system.model, mech.closures, mech.springs,
                                      tuple(torques)))
    return other.evaluate(0.0, q, v)[:3]


# --- several closures at once: Talos (32 joints, a tree), nobody here wrote it ---------------
@pytest.fixture(scope="module")
def talos():
    share = distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots/talos_data/robots/talos_reduced.urdf")
    model = pin.buildModelFromUrdf(str(share))  # fixed base, every joint 1-DOF
    rng = np.random.default_rng(3)
    q0 = pin.neutral(model) + 0.3 * rng.normal(size=model.nq)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    pose = {f.name: data.oMf[i] for i, f in enumerate(model.frames)}

    def rel(a, b):  # b_M_a at q0: a closure between two moving frames, closed at q0
        return pose[b].actInv(pose[a])

    closures = (
        Closure("leg_left_6_link", None, "weld", SIX, pin.SE3(pose["leg_left_6_link"]), "lfoot"),
        Closure("arm_left_7_link", "arm_right_7_link", "weld", SIX,
                rel("arm_left_7_link", "arm_right_7_link"), "hands"),
        Closure("leg_right_6_link", None, "point", ("x", "y", "z"),
                pin.SE3(pose["leg_right_6_link"]), "rfoot"),
        Closure("arm_left_4_link", "torso_2_link", "point", ("x", "y", "z"),
                rel("arm_left_4_link", "torso_2_link"), "elbow"))
    return MechanismSystem(Mechanism(model, closures)), q0


def talos_states(system, q0, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = q0 + 0.05 * rng.normal(size=system.nv)
        q, v, _ = system.project_qv(q, rng.normal(size=system.nv))
        out.append((q, v, rng.normal(size=system.nv)))
    return out


def test_several_closures_match_constraint_dynamics(talos):
    """6-D to the world, 6-D between the two hands, 3-D to the world, 3-D between the elbow and
    the torso (18 rows on 32 joints): q'' and the multipliers equal pin.constraintDynamics with
    four RigidConstraintModels on random consistent states. Tolerance: two exact solvers in
    double precision (measured 7e-14 on q'', 3e-13 on lambda, relative)."""
    system, q0 = talos
    oracle = ProximalClosures(system.model, system.closures)
    for q, v, tau in talos_states(system, q0, 10, seed=4):
        assert np.abs(system.residual(q)).max() < 1e-12
        qdd, lam, rank = forced(system, q, v, tau)
        qdd_pin, lam_pin = oracle.acceleration(q, v, tau)
        assert rank == 18
        assert np.abs(qdd - qdd_pin).max() < 1e-9 * np.abs(qdd_pin).max()
        assert np.abs(lam - lam_pin).max() < 1e-9 * np.abs(lam_pin).max()


def test_jacobians_and_bias_against_finite_differences(talos):
    """dg/dq (exact off the manifold, Gauss-Newton's) against central differences of g, and
    A' q' against central differences of A(q) q' along any q' (q'' = 0). FD truncation O(h^2)
    with h = 1e-6: ~1e-9 relative."""
    system, q0 = talos
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(3):
        q = q0 + 0.2 * rng.normal(size=system.nv)  # off the manifold
        v = rng.normal(size=system.nv)
        G = system.closures.residual_jacobian(q)
        G_fd = np.array([(system.residual(q + h * dq) - system.residual(q - h * dq)) / (2 * h)
                         for dq in np.eye(system.nv)]).T
        assert np.abs(G - G_fd).max() < 1e-7 * np.abs(G).max()
        # v off null(A) too: A' q' is kinematics, and the weld's v_rel x (X v_t) term (zero on
        # consistent states) then counts
        q = system.project_qv(q0 + 0.05 * rng.normal(size=system.nv), v)[0]
        pin.computeAllTerms(system.model, system.data, q, v)
        A, gamma = system.closures.motion_terms(system.data, v)
        gamma_fd = (system.jacobian(q + h * v) @ v - system.jacobian(q - h * v) @ v) / (2 * h)
        assert np.abs(gamma - gamma_fd).max() < 1e-6 * max(1.0, np.abs(gamma).max())



def test_partial_closures_kinematics_and_kkt(talos):
    """Closures Pinocchio's RigidConstraintModel cannot express: an orientation-only weld
    (rx ry rz) between the left hand and the torso and a 2-D point (x, z) of the right hand to the
    world. g off the manifold against log3 of the relative rotation and the hand's displacement
    (written out here), dg/dq and A' q' against finite differences (FD truncation O(h^2),
    h = 1e-6), and q'' against pin.forwardDynamics' KKT solve with the same A and A' q' (two
    exact solvers)."""
    system0, q0 = talos
    model = system0.mechanism.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    pose = {f.name: data.oMf[i] for i, f in enumerate(model.frames)}
    closures = (Closure("arm_left_7_link", "torso_2_link", "weld", ("rx", "ry", "rz"),
                        pose["torso_2_link"].actInv(pose["arm_left_7_link"]), "wrist"),
                Closure("arm_right_7_link", None, "point", ("x", "z"),
                        pin.SE3(pose["arm_right_7_link"]), "hand"))
    system = MechanismSystem(Mechanism(model, closures))
    assert system.m == 5
    rng = np.random.default_rng(9)
    h = 1e-6
    kkt_data = system.model.createData()
    hand, wrist, torso = (model.getFrameId(n) for n in ("arm_right_7_link", "arm_left_7_link",
                                                         "torso_2_link"))
    off = model.createData()  # pose holds views into data: poses at q0 stay there
    for _ in range(3):
        q_off = q0 + 0.05 * rng.normal(size=system.nv)
        # g off the manifold, written out: the rotation part of log6 is log3 of the relative
        # rotation; the point rows are the hand's displacement along world x and z (round-off)
        pin.framesForwardKinematics(model, off, q_off)
        g_ref = np.concatenate((
            pin.log3(pose["arm_left_7_link"].rotation.T @ pose["torso_2_link"].rotation
                     @ off.oMf[torso].rotation.T @ off.oMf[wrist].rotation),
            (off.oMf[hand].translation - pose["arm_right_7_link"].translation)[[0, 2]]))
        assert np.abs(g_ref).max() > 1e-3  # well off the manifold
        assert np.abs(system.residual(q_off) - g_ref).max() < 1e-14
        q = system.project_qv(q_off, np.zeros(system.nv))[0]
        v, tau = rng.normal(size=system.nv), rng.normal(size=system.nv)
        G_fd = np.array([(system.residual(q + h * dq) - system.residual(q - h * dq)) / (2 * h)
                         for dq in np.eye(system.nv)]).T
        pin.computeAllTerms(system.model, system.data, q, v)
        A, gamma = system.closures.motion_terms(system.data, v)
        gamma_fd = (system.jacobian(q + h * v) @ v - system.jacobian(q - h * v) @ v) / (2 * h)
        assert np.abs(A - G_fd).max() < 1e-7 * np.abs(A).max()
        assert np.abs(gamma - gamma_fd).max() < 1e-6 * max(1.0, np.abs(gamma).max())
        v = system.project_qv(q, v)[1]
        qdd, lam, rank = forced(system, q, v, tau)
        pin.computeAllTerms(system.model, system.data, q, v)
        A, gamma = system.closures.motion_terms(system.data, v)
        qdd_kkt, lam_kkt = kkt_with(system.model, kkt_data, q, v, tau, A, gamma)
        assert rank == 5
        assert np.abs(qdd - qdd_kkt).max() < 1e-9 * np.abs(qdd_kkt).max()
        assert np.abs(lam - lam_kkt).max() < 1e-9 * np.abs(lam_kkt).max()

# --- the arm's dock as one closure ------------------------------------------------------------
def test_arm_dock_as_one_closure_is_eq9(constraint, q0):
    """The canonical arm's 6-D dock as a weld closure: q'' and the dock wrench equal the arm's
    own Eq. (9) path (ClosedChainDynamics) and pin.constraintDynamics, on random consistent
    states. Tolerance: two exact solvers, cond(KKT) ~1e3 times eps on |q''| ~ 10."""
    model = constraint.model
    mech = Mechanism(model, (Closure("ee", None, "weld", SIX, constraint.oM_dock, "dock"),))
    system = MechanismSystem(mech)
    arm_dyn = rs.ClosedChainDynamics(constraint)
    prox = ProximalWeld(model, constraint.frame, constraint.oM_dock)
    for q, v, tau in consistent_states(constraint, q0, 20, seed=6):
        qdd, lam, rank = forced(system, q, v, tau)
        qdd_arm, lam_arm = arm_dyn.evaluate(q, v, tau)
        assert rank == 6
        assert np.abs(qdd - qdd_arm).max() < 1e-9
        assert np.abs(qdd - prox.acceleration(q, v, tau)).max() < 1e-9
        assert np.abs(lam - lam_arm).max() < 1e-8


def elbow_closures(arm, q0):
    """The arm's dock (6-D) and a 3-D point closure of the elbow (th3's body) to the world,
    both held where they are at q0: 9 independent rows on the full arm's 10 joints, 1 DOF.
    (A point closure between two of the docked arm's bodies is redundant with the dock in one
    row: the stacked rows would have rank 8, which ``prepare`` refuses.)"""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    elbow = Closure("link2", None, "point", ("x", "y", "z"),
                    pin.SE3(data.oMf[arm.model.getFrameId("link2")]), "elbow")
    return rs.DockConstraint(arm, data.oMf[arm.ee_frame], extra=(elbow,))


def test_arm_dock_and_a_second_closure_match_constraint_dynamics(arm, q0):
    """The arm's dock is the first closure of a list: with a second closure, the stacked Eq. (9) of the arm's own path (ClosedChainDynamics, the closed loop's
    kernels), its drift compensation (15)-(19) and its wrenches equal pin.constraintDynamics
    with two RigidConstraintModels (CONTACT_6D, CONTACT_3D) on random consistent states.
    Tolerance: two exact solvers, cond(KKT) ~1e4 times eps on |q''| ~ 10 (measured ~1e-12)."""
    c = elbow_closures(arm, q0)
    assert c.r == c.m == 9 and len(c.closures) == 2
    oracle = ProximalClosures(arm.model, c)
    dyn = rs.ClosedChainDynamics(c)
    for q, v, tau in consistent_states(c, q0, 12, seed=8, spread=0.2):
        assert np.abs(c.residual(q)).max() < 1e-12  # the stacked projection closed all 9 rows
        assert np.abs(c.velocity_jacobian(q) @ v).max() < 1e-12
        qdd, lam = dyn.evaluate(q, v, tau)
        qdd_pin, lam_pin = oracle.acceleration(q, v, tau)
        assert np.abs(qdd - qdd_pin).max() < 1e-9 * max(1.0, np.abs(qdd_pin).max())
        assert np.abs(lam - lam_pin).max() < 1e-9 * max(1.0, np.abs(lam_pin).max())


def test_arm_with_two_closures_conserves_energy_and_closes(arm, q0):
    """A free run (tau = 0) of the arm docked by x y z (a spherical dock) with the elbow held
    on a vertical line (a point closure in x, y to the world): 5 rows, 5 DOF. Dormand-Prince at
    rtol 1e-9: K stays within 1e-7 of K0 over 3 s (about rtol per step over ~180 steps; measured
    5e-9), every row of both closures within 1e-10, and the diagnosed dock force and elbow
    force equal pin.forwardDynamics' KKT multipliers for constraints written in the test."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    elbow = Closure("link2", None, "point", ("x", "y"),
                    pin.SE3(data.oMf[arm.model.getFrameId("link2")]), "elbow")
    c = rs.DockConstraint(arm, data.oMf[arm.ee_frame], ("x", "y", "z"), extra=(elbow,))
    system = rs.ClosedLoop(arm, c)
    rng = np.random.default_rng(2)
    _, v0, _ = c.project(q0, rng.normal(size=arm.model.nv))
    v0 *= np.sqrt(1.0 / system.dynamics.kinetic_energy(q0, v0))  # K0 = 1 J
    traj = simulate(system, np.concatenate((q0, v0)), 3.0,
                    IntegratorSettings(method="adaptive", dt=0.01, rtol=1e-9, atol=1e-11))
    nq = arm.model.nq
    K = [system.dynamics.kinetic_energy(x[:nq], x[nq:]) for x in traj.x]
    assert not traj.partial and len(traj.t) == 301
    assert np.abs(np.array(K) - 1.0).max() < 1e-7
    assert max(np.abs(c.residual(x[:nq])).max() for x in traj.x) < 1e-10
    exp = rs.Experiment(None, arm, c, system, traj.x[0], None)
    diag = rs.diagnose(exp, traj)
    assert diag["closure_residual"].shape == (301, 5)
    assert np.abs(diag["closure_residual"]).max() < 1e-10
    assert np.abs(diag["kinetic_energy"] - 1.0).max() < 1e-7
    # the dock's force and the elbow's against pin.forwardDynamics' KKT multipliers, with the
    # constraints written here: the EE origin fixed (3 rows in the EE frame: a spherical dock
    # holds no moment), the elbow fixed along world x, y; gamma = their classical accelerations
    # at q'' = 0. Two exact solvers on states within 1e-10 of the manifold (measured 3e-15).
    model, kkt = arm.model, arm.model.createData()
    elbow_id = model.getFrameId("link2")
    for i in (0, 75, 150, 225, 300):
        q, v = traj.x[i, :nq], traj.x[i, nq:]
        pin.computeAllTerms(model, kkt, q, v)
        pin.updateFramePlacements(model, kkt)
        A = np.vstack((pin.getFrameJacobian(model, kkt, arm.ee_frame, pin.LOCAL)[:3],
                       pin.getFrameJacobian(model, kkt, elbow_id, pin.LOCAL_WORLD_ALIGNED)[:2]))
        gamma = np.concatenate((
            pin.getFrameClassicalAcceleration(model, kkt, arm.ee_frame, pin.LOCAL).linear,
            pin.getFrameClassicalAcceleration(model, kkt, elbow_id,
                                              pin.LOCAL_WORLD_ALIGNED).linear[:2]))
        pin.forwardDynamics(model, kkt, diag["tau"][i], A, gamma, 0.0)
        lam = kkt.lambda_c.copy()
        scale = np.abs(lam).max()
        assert scale > 1e-3  # the loops carry forces: K0 = 1 J of motion
        assert np.abs(diag["wrench"][i, :3] - lam[:3]).max() < 1e-9 * scale
        assert np.abs(diag["closure_wrench"][i] - lam[3:]).max() < 1e-9 * scale


FREE_TWO_CLOSURES = """
name = "free-two-closures"
mode = "free"
[free]
kinetic_energy = 0.032
psi_rate = { L1 = 1.0, alpha1 = 0.5, L2 = -0.5, alpha2 = 0.2 }
[dock]
directions = ["x", "y", "z"]
[[closure]]
name = "elbow"
frame = "link2"
directions = ["x", "y"]
[sim]
duration = 2.0
integrator = "adaptive"
"""


def test_arm_scenario_declares_a_closure(tmp_path):
    """An arm scenario's [[closure]] (the elbow on a vertical line, after a spherical dock) runs
    by ``run``: K conserved (Dormand-Prince at its default rtol 1e-9: std K / K0 below 1e-9,
    measured 6.5e-11), the closure's rows closed to round-off, its residual and wrench saved."""
    path = tmp_path / "free2.toml"
    path.write_text(FREE_TWO_CLOSURES)
    out = tmp_path / "out"
    assert cli.main(["run", "--scenario", str(path), "--out", str(out), "--no-plots"]) == 0
    d = np.load(out / "trajectory.npz")
    K = d["kinetic_energy"]
    assert K.std() / K[0] < 1e-9
    assert list(d["closure_rows"]) == ["elbow.x", "elbow.y"]
    assert np.abs(d["closure_residual"]).max() < 1e-10
    assert d["closure_wrench"].shape == (len(d["t"]), 2)
    assert np.abs(d["closure_wrench"]).max() > 1e-6  # the elbow is held: it carries a force


@pytest.mark.parametrize("edit, message", [
    (('frame = "link2"', 'frame = "nope"'), "closure[0].frame: no frame 'nope'"),
    (('frame = "link2"', 'frame = "link2"\nkind = "hinge"'), "closure[0].kind: must be one of"),
    (('frame = "link2"', 'frame = "link2"\nplace = 1.0'), "closure[0].place: unknown key"),
    (('directions = ["x", "y"]\n[sim]', 'directions = ["x", "y", "z"]\nto = "shoulder_yaw"\n'
      '[sim]'), "closure: the dock's and the closures' 6 rows have rank 5"),
    (('directions = ["x", "y", "z"]\n[[closure]]', 'directions = ["x", "y", "z", "rx"]\n'
      '[[closure]]'), "dock.directions: [x y z rx] is not a lower pair"),
    (('directions = ["x", "y"]\n[sim]', 'directions = ["x", "y", "z", "rx"]\nkind = "weld"\n'
      '[sim]'), "closure: Eq. (3) needs m <= r <= n_a; got m = 4 unlocked passive joints, "
     "r = 7"),
    (('directions = ["x", "y"]\n[sim]', 'directions = ["x", "x", "y"]\n[sim]'),
     "closure[0].directions: must be distinct, non-empty, from x, y, z"),
])
def test_arm_closure_bad_input_is_one_line(tmp_path, capsys, edit, message):
    err = refused_edit(tmp_path, capsys, FREE_TWO_CLOSURES, edit)
    assert err.startswith(f"error: bad.toml: {message}"), err


# --- rank-deficient everywhere: a double parallelogram ---------------------------------------
def parallelogram_urdf(crank=1.0, span=1.5):
    """Three equal cranks from ground pivots at x = 0, span/2, span, and a coupler pinned to
    the first: closed at the other two cranks' tips by 2-D point closures, 4 rows on 4 joints,
    rank 3 at every configuration (the middle crank is redundant), 1 DOF."""
    parts = ['<robot name="parallelogram"><link name="ground"/>']
    for i, x in enumerate((0.0, span / 2, span)):
        parts += [planar_link(f"crank{i}", crank, 1.0 + 0.5 * i),
                  planar_joint(f"c{i}", "ground", f"crank{i}", x),
                  point_frame(f"tip{i}", f"crank{i}", crank)]
    parts += [planar_link("coupler", span, 2.0), planar_joint("cp", "crank0", "coupler", crank),
              point_frame("mid", "coupler", span / 2), point_frame("end", "coupler", span),
              "</robot>"]
    return "".join(parts)


def parallelogram_closures():
    return (Closure("end", "tip2", "point", ("x", "y"), name="outer"),
            Closure("mid", "tip1", "point", ("x", "y"), name="middle"))


def parallelogram_q(model, a):
    q = np.zeros(model.nq)
    for name, value in (("c0", a), ("c1", a), ("c2", a), ("cp", -a)):
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def test_redundant_closure_conserves_energy_over_10_s():
    """The double parallelogram swinging under gravity for 10 s (RK4, 2 ms, projection after
    every step): the closure Jacobian has rank 3 of 4 rows at every sample, and K + U_gravity
    stays constant to 1e-10 of its swing (measured 7e-12; RK4's O(h^4) error and the
    projection's O(h^5) per step)."""
    model = pin.buildModelFromXML(parallelogram_urdf())
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    system = MechanismSystem(Mechanism(model, parallelogram_closures()))
    q = parallelogram_q(model, -1.2)
    v = parallelogram_q(model, 2.0)  # every crank at 2 rad/s, the coupler translating
    x0 = initial_state(system, q, v)
    assert system.project_qv(q, v)[2] == 3
    traj = simulate(system, x0, 10.0, IntegratorSettings(method="rk4", dt=0.002))
    assert not traj.partial
    nv = system.nv
    E = np.array([system.kinetic_energy(x[:nv], x[nv:]) + system.potential_energy(x[:nv])
                  for x in traj.x])
    K = np.array([system.kinetic_energy(x[:nv], x[nv:]) for x in traj.x])
    assert K.max() - K.min() > 1.0  # it swings: energy moves between K and U
    assert np.abs(E - E[0]).max() < 1e-10 * (K.max() - K.min())
    ranks = [system.project_qv(x[:nv], x[nv:])[2] for x in traj.x[::50]]
    assert set(ranks) == {3}


def test_redundant_closures_match_proximal_constraint_dynamics():
    """The double parallelogram closed by two 3-D point closures (6 rows: the z rows vanish and
    one planar row is redundant, rank 3): q'' and the minimum-norm multipliers equal Pinocchio's
    proximal constraintDynamics (mu = 1e-4, 200 iterations, which converges to the
    least-squares multipliers) at random consistent states. Measured 1e-15 on q'', 3e-11 on
    lambda (relative); the proximal iteration's own convergence sets the lambda tolerance."""
    model = pin.buildModelFromXML(parallelogram_urdf())
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    closures = tuple(Closure(c.frame, c.to, "point", ("x", "y", "z"), name=c.name)
                     for c in parallelogram_closures())
    system = MechanismSystem(Mechanism(model, closures))
    oracle = ProximalClosures(system.model, system.closures, mu=1e-4, iterations=200)
    rng = np.random.default_rng(8)
    for _ in range(5):
        q = parallelogram_q(model, rng.uniform(-3, 3)) + 0.01 * rng.normal(size=4)
        q, v, _ = system.project_qv(q, rng.normal(size=4))
        tau = rng.normal(size=4)
        qdd, lam, rank = forced(system, q, v, tau)
        qdd_pin, lam_pin = oracle.acceleration(q, v, tau)
        assert rank == 3
        assert np.abs(qdd - qdd_pin).max() < 1e-10 * np.abs(qdd).max()
        assert np.abs(lam - lam_pin).max() < 1e-8 * np.abs(lam).max()


def test_plan_refuses_a_dock_search_with_closures(tmp_path, capsys):
    """A [[closure]] holds its frame where the arm starts, which a dock search moves: ``plan``
    says so in one line (exit 2) instead of planning other docks without the closure."""
    path = tmp_path / "pinned.toml"
    text = FREE_TWO_CLOSURES.replace('mode = "free"', "").replace(
        "[free]\nkinetic_energy = 0.032\npsi_rate = { L1 = 1.0, alpha1 = 0.5, L2 = -0.5, "
        "alpha2 = 0.2 }", "[target]\npsi = { L1 = 1.2 }")
    path.write_text(text)
    assert cli.main(["plan", "--scenario", str(path)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: pinned.toml: closure: the dock search moves") and "\n" not in err
