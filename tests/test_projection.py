"""Drift compensation's velocity projection (Eq. 19) against a tangent space built in the test.

After Gauss-Newton from states off the manifold, the returned v must be the orthogonal projection
of the given v onto null(A(q)) at the *returned* q: Euclidean for the arm (Eq. 19), in the
kinetic-energy metric M(q) for a mechanism (its projections are M-orthogonal: what they remove
changes K at second order only; tests/test_singular_passage.py says why that matters). A(q) is written out here, not taken from
:mod:`reconfsim.chain.closures`: analytic planar kinematics (a four-bar, the double parallelogram),
the Test Set's Jacobian of Andrews' mechanism, or Pinocchio's own constraint Jacobian
(``pin.getConstraintsJacobian`` of ``RigidConstraintModel``s built from frame names) for Talos and
the arm; its null space comes from ``scipy.linalg.null_space`` (an SVD nobody here wrote).

Tolerances. The code's basis is an SVD of dg/dq at the returned q: for point closures that is A
exactly, for welds Jlog6(t_M_a) J = A + O(|g|) with |g| < PROJECTION_TOL = 1e-12. So A v is
round-off, eps |A| |v| ~ 1e-16 (measured <= 6e-16 here), and the two projections differ by
~eps kappa(A) (kappa <= 1e2 at these states). A projector taken at the previous Gauss-Newton
iterate (quadratic convergence: the last step is ~1e-6 to 1e-8) leaves |A v| ~ 1e-9 to 1e-7
|A| |v| (measured): the bound 1e-12 separates the two by three orders or more either side.
"""

from __future__ import annotations

import sys
from importlib.metadata import distribution
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from helpers import planar_joint, planar_link, point_frame

import reconfsim as rs
from reconfsim.chain import mechanism as mechanisms
from reconfsim.chain.closures import Closure, ClosureSet
from reconfsim.chain.mechanism import Mechanism, MechanismSystem
from reconfsim.chain.stepping import IntegratorSettings, simulate
from reconfsim.scenarios.load import load
from reconfsim.scenarios.mechanism import prepare

sys.path.insert(0, str(Path(__file__).parent))
from test_closures import parallelogram_closures, parallelogram_q, parallelogram_urdf  # noqa: E402
from test_mechanisms import ref_G, ref_g  # noqa: E402

# |A v| / (|A|_2 |v|) and |v - N N^T v_in| / |v_in| after a projection (see the docstring)
TANGENT_TOL = 1e-12
C6, C3 = pin.ContactType.CONTACT_6D, pin.ContactType.CONTACT_3D
LOCAL, WORLD_ALIGNED = pin.ReferenceFrame.LOCAL, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def check_tangent(A: np.ndarray, v_in: np.ndarray, v_out: np.ndarray,
                  rcond: float | None = None, M: np.ndarray | None = None) -> None:
    """v_out is in null(A) and is the orthogonal projection of v_in onto it (scipy's basis):
    Euclidean (the arm's Eq. 19), or, with M, in the kinetic-energy metric (a mechanism's:
    v_out = argmin |u - v_in|_M over null(A) = N (N^T M N)^-1 N^T M v_in)."""
    N = scipy.linalg.null_space(A, rcond=rcond)
    scale = np.linalg.norm(v_in)
    assert np.linalg.norm(A @ v_out) <= TANGENT_TOL * np.linalg.norm(A, 2) * scale
    if M is None:
        reference = N @ (N.T @ v_in)
    else:
        reference = N @ np.linalg.solve(N.T @ M @ N, N.T @ (M @ v_in))
    assert np.linalg.norm(v_out - reference) <= TANGENT_TOL * scale


@pytest.fixture
def iterates(monkeypatch):
    """Counts the Gauss-Newton iterates of MechanismSystem.project_qv (one residual and
    Jacobian each, the closure set's one solve): the states below must take several, or a stale
    projector could not differ from the final one."""
    count = [0]
    terms = ClosureSet.residual_terms

    def counted(self, q):
        count[0] += 1
        return terms(self, q)

    monkeypatch.setattr(ClosureSet, "residual_terms", counted)
    return count


def mass_at(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """M(q) by Pinocchio's CRBA, symmetrized here (CRBA fills the upper triangle)."""
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def _unit_perp(a):
    return np.array([-np.sin(a), np.cos(a)])


# --- a four-bar (crank-rocker), written out analytically -----------------------------------------
CRANK, COUPLER, ROCKER, GROUND = 0.4, 1.2, 1.0, 1.1  # [m]; s + l = 1.6 < p + q = 2.1: Grashof


def fourbar_urdf() -> str:
    """Crank at the origin, coupler pinned to its tip, rocker pivoted at (GROUND, 0); the loop
    is closed by a 2-D point closure of the coupler's end on the rocker's tip. Joints about z."""
    return "".join(['<robot name="fourbar"><link name="ground"/>',
                    planar_link("crank", CRANK), planar_joint("t0", "ground", "crank", 0.0),
                    planar_link("coupler", COUPLER),
                    planar_joint("t1", "crank", "coupler", CRANK),
                    point_frame("coupler_end", "coupler", COUPLER),
                    planar_link("rocker", ROCKER), planar_joint("t2", "ground", "rocker", GROUND),
                    point_frame("rocker_tip", "rocker", ROCKER), "</robot>"])


def fourbar_index(model):
    return [model.joints[model.getJointId(n)].idx_q for n in ("t0", "t1", "t2")]


def fourbar_g(q, idx):
    """Coupler end minus rocker tip [m] in the plane."""
    t0, t1, t2 = q[idx]
    end = CRANK * np.array([np.cos(t0), np.sin(t0)]) + COUPLER * np.array(
        [np.cos(t0 + t1), np.sin(t0 + t1)])
    return end - (np.array([GROUND, 0.0]) + ROCKER * np.array([np.cos(t2), np.sin(t2)]))


def fourbar_A(q, idx):
    t0, t1, t2 = q[idx]
    A = np.zeros((2, len(q)))
    A[:, idx[0]] = CRANK * _unit_perp(t0) + COUPLER * _unit_perp(t0 + t1)
    A[:, idx[1]] = COUPLER * _unit_perp(t0 + t1)
    A[:, idx[2]] = -ROCKER * _unit_perp(t2)
    return A


def fourbar_closed(t0, idx, nq):
    """A closed configuration at crank angle t0 (circle intersection, one assembly mode)."""
    tip = CRANK * np.array([np.cos(t0), np.sin(t0)])
    d = np.array([GROUND, 0.0]) - tip
    L = np.linalg.norm(d)
    # angle at the crank tip between d and the coupler (law of cosines)
    phi = np.arccos((COUPLER**2 + L**2 - ROCKER**2) / (2 * COUPLER * L))
    c = np.arctan2(d[1], d[0]) + phi
    end = tip + COUPLER * np.array([np.cos(c), np.sin(c)])
    q = np.zeros(nq)
    q[idx] = [t0, c - t0, np.arctan2(end[1], end[0] - GROUND)]
    return q


@pytest.fixture(scope="module")
def fourbar():
    model = pin.buildModelFromXML(fourbar_urdf())
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    system = MechanismSystem(Mechanism(model, (Closure("coupler_end", "rocker_tip", "point",
                                                        ("x", "y"), name="loop"),)))
    return system, fourbar_index(model)


def test_fourbar_projection_is_orthogonal_onto_null_A(fourbar, iterates):
    """A crank-rocker from 12 states 0.1 rad off the loop: q closes (the analytic g), v is the
    orthogonal projection onto null(A(q)) at the returned q, A written out analytically."""
    system, idx = fourbar
    rng = np.random.default_rng(11)
    for t0 in rng.uniform(-np.pi, np.pi, 12):
        q_closed = fourbar_closed(t0, idx, system.nq)
        assert np.abs(fourbar_g(q_closed, idx)).max() < 1e-14  # the reference closes itself
        q = q_closed + 0.1 * rng.normal(size=system.nq)
        v = rng.normal(size=system.nv)
        assert np.linalg.norm(fourbar_g(q, idx)) > 1e-3  # well off the loop
        iterates[0] = 0
        q_out, v_out, rank = system.project_qv(q, v)
        assert iterates[0] >= 3 and rank == 2  # >= 2 Gauss-Newton steps, then the final SVD
        assert np.linalg.norm(fourbar_g(q_out, idx)) < 1e-12
        check_tangent(fourbar_A(q_out, idx), v, v_out, M=mass_at(system.model, q_out))


def test_every_sample_of_a_fourbar_run_is_tangent(fourbar):
    """RK4 with projection after every step (5 ms, 1 s, the four-bar falling under gravity):
    every sample is on the loop and its v in null(A(q)) of that sample (analytic A)."""
    system, idx = fourbar
    x0 = mechanisms.initial_state(system, fourbar_closed(0.7, idx, system.nq),
                                  np.array([15.0, 0.0, 0.0]))
    traj = simulate(system, x0, 1.0, IntegratorSettings(method="rk4", dt=0.005))
    assert not traj.partial and len(traj.t) == 201
    nv = system.nv
    speeds = []
    for x in traj.x:
        q, v = x[:nv], x[nv:2 * nv]
        A = fourbar_A(q, idx)
        assert np.linalg.norm(fourbar_g(q, idx)) < 1e-12
        assert np.linalg.norm(A @ v) <= TANGENT_TOL * np.linalg.norm(A, 2) * np.linalg.norm(v)
        speeds.append(np.linalg.norm(v))
    assert min(speeds) > 0.1  # it moves at every sample: |A v| is measured on real speeds


# --- the double parallelogram: rank 3 of 4 rows (a redundant closure) ----------------------------
def parallelogram_A(q, model, crank=1.0, span=1.5):
    """d/dq of [end - tip2, mid - tip1] (x, y) for test_closures' double parallelogram."""
    i = {n: model.joints[model.getJointId(n)].idx_q for n in ("c0", "c1", "c2", "cp")}
    c0, c1, c2, cp = (q[i[n]] for n in ("c0", "c1", "c2", "cp"))
    A = np.zeros((4, len(q)))
    for rows, frac, other in ((slice(0, 2), 1.0, "c2"), (slice(2, 4), 0.5, "c1")):
        A[rows, i["c0"]] = crank * _unit_perp(c0) + frac * span * _unit_perp(c0 + cp)
        A[rows, i["cp"]] = frac * span * _unit_perp(c0 + cp)
        A[rows, i[other]] = -crank * _unit_perp(q[i[other]])
    return A


def test_redundant_parallelogram_projection_is_orthogonal_onto_null_A(iterates):
    """The double parallelogram (4 rows, rank 3) from 12 states 0.02 rad off its branch, crank
    angles away from the collinear positions 0, pi: back on the branch (c0 = c1 = c2 = -cp,
    checked here), v the orthogonal projection onto the 1-D null(A(q)) at the returned q.
    rcond 1e-10: the redundant singular value is round-off (<= 1e-15 sigma_max measured), the
    smallest genuine one >= 0.08 sigma_max at these angles; any rcond between gives rank 3."""
    model = pin.buildModelFromXML(parallelogram_urdf())
    system = MechanismSystem(Mechanism(model, parallelogram_closures()))
    i = [model.joints[model.getJointId(n)].idx_q for n in ("c0", "c1", "c2", "cp")]
    rng = np.random.default_rng(12)
    for a in rng.choice([-1.0, 1.0], 12) * rng.uniform(0.4, 2.7, 12):
        q = parallelogram_q(model, a) + 0.02 * rng.normal(size=4)
        v = rng.normal(size=4)
        iterates[0] = 0
        q_out, v_out, rank = system.project_qv(q, v)
        assert iterates[0] >= 3 and rank == 3
        c0, c1, c2, cp = q_out[i]
        assert max(abs(c1 - c0), abs(c2 - c0), abs(cp + c0)) < 1e-9
        A = parallelogram_A(q_out, model)
        s = np.linalg.svd(A, compute_uv=False)
        assert s[3] < 1e-15 * s[0] and s[2] > 0.08 * s[0]
        check_tangent(A, v, v_out, rcond=1e-10, M=mass_at(model, q_out))


# --- Andrews' squeezing mechanism: the Test Set's own Jacobian -----------------------------------
def test_andrews_projection_is_orthogonal_onto_the_test_sets_null_space(iterates):
    """Andrews' mechanism (6 rows on 7 joints) from 12 states 0.05 rad off the manifold, speeds
    ~50 rad/s as in its run: g of the Test Set closes, v is the orthogonal projection onto the
    null space of the Test Set's G(q) (complex step, exact to round-off) at the returned q."""
    exp = prepare(load("andrews"))
    system, idx = exp.system, exp.testset_index
    offsets = np.asarray(exp.scenario.testset.offsets)
    rng = np.random.default_rng(13)
    for _ in range(12):
        q = exp.x0[:system.nv] + 0.05 * rng.normal(size=system.nv)
        v = 50.0 * rng.normal(size=system.nv)
        iterates[0] = 0
        q_out, v_out, rank = system.project_qv(q, v)
        assert iterates[0] >= 3 and rank == 6
        q_ts = q_out[idx] - offsets
        assert np.abs(ref_g(q_ts)).max() < 1e-12
        A = np.zeros((6, system.nv))
        A[:, idx] = ref_G(q_ts)
        check_tangent(A, v, v_out, M=mass_at(system.model, q_out))


# --- Talos and the arm: Pinocchio's own constraint Jacobian --------------------------------------
class PinocchioClosures:
    """``RigidConstraintModel``s from frame names (6-D in LOCAL, 3-D in LOCAL_WORLD_ALIGNED, to
    the world or to another frame at a placement in it) and their stacked Jacobian at q."""

    def __init__(self, model, specs):
        self.model, self.data = model, model.createData()
        self.models = pin.StdVec_RigidConstraintModel()
        for kind, a, b, placement in specs:
            fa = model.frames[model.getFrameId(a)]
            if b is None:
                joint2, placement2 = 0, placement
            else:
                fb = model.frames[model.getFrameId(b)]
                joint2, placement2 = fb.parentJoint, fb.placement * placement
            self.models.append(pin.RigidConstraintModel(
                kind, model, fa.parentJoint, fa.placement, joint2, placement2,
                LOCAL if kind == C6 else WORLD_ALIGNED))
        self.datas = pin.StdVec_RigidConstraintData()
        for cm in self.models:
            self.datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.models, self.datas)
        self.settings = pin.ProximalSettings(1e-14, 0.0, 1)

    def jacobian(self, q):
        # constraintDynamics places the constraint frames at q; its q'' is not used
        zero = np.zeros(self.model.nv)
        pin.constraintDynamics(self.model, self.data, q, zero, zero, self.models, self.datas,
                               self.settings)
        return pin.getConstraintsJacobian(self.model, self.data, self.models, self.datas)


def test_talos_projection_against_pinocchios_constraint_jacobian(iterates):
    """Talos (32 joints): a foot welded to the world, the hands welded to each other, a foot and
    an elbow held by 3-D points (18 rows). From 6 states 0.05 rad off the manifold, v is the
    orthogonal projection onto the null space of Pinocchio's constraint Jacobian at q."""
    share = distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots/talos_data/robots/talos_reduced.urdf")
    model = pin.buildModelFromUrdf(str(share))
    rng = np.random.default_rng(3)
    q0 = pin.neutral(model) + 0.3 * rng.normal(size=model.nq)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    pose = {f.name: data.oMf[i] for i, f in enumerate(model.frames)}
    specs = [("weld", "leg_left_6_link", None, pin.SE3(pose["leg_left_6_link"])),
             ("weld", "arm_left_7_link", "arm_right_7_link",
              pose["arm_right_7_link"].actInv(pose["arm_left_7_link"])),
             ("point", "leg_right_6_link", None, pin.SE3(pose["leg_right_6_link"])),
             ("point", "arm_left_4_link", "torso_2_link",
              pose["torso_2_link"].actInv(pose["arm_left_4_link"]))]
    six, three = ("x", "y", "z", "rx", "ry", "rz"), ("x", "y", "z")
    system = MechanismSystem(Mechanism(model, tuple(
        Closure(a, b, kind, six if kind == "weld" else three, M, f"c{k}")
        for k, (kind, a, b, M) in enumerate(specs))))
    ref = PinocchioClosures(model, [(C6 if kind == "weld" else C3, a, b, M)
                                    for kind, a, b, M in specs])
    for _ in range(6):
        q = q0 + 0.05 * rng.normal(size=model.nv)
        v = rng.normal(size=model.nv)
        iterates[0] = 0
        q_out, v_out, rank = system.project_qv(q, v)
        assert iterates[0] >= 3 and rank == 18
        check_tangent(ref.jacobian(q_out), v, v_out, M=mass_at(system.model, q_out))


def test_arm_closure_set_projection_against_pinocchios_constraint_jacobian(arm, q0):
    """The arm's stacked closures (ClosureSet.project): the dock (6-D weld of ee) and the
    elbow (3-D point of link2) held where they are at q0, 9 rows on 10 joints. From 24 states
    0.1 rad off the manifold (>= 2 Gauss-Newton steps, counted by project), q closes the
    dock (pin.log6 here) and the elbow, and v is the orthogonal projection onto the null space
    of Pinocchio's constraint Jacobian at the returned q."""
    model = arm.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)
    ee, elbow = model.frames[arm.ee_frame].name, "link2"
    oM_dock = pin.SE3(data.oMf[arm.ee_frame])
    oM_elbow = pin.SE3(data.oMf[model.getFrameId(elbow)])
    c = rs.DockConstraint(arm, oM_dock, extra=(Closure(elbow, None, "point", ("x", "y", "z"),
                                                       oM_elbow, "elbow"),))
    ref = PinocchioClosures(model, [(C6, ee, None, oM_dock), (C3, elbow, None, oM_elbow)])
    rng = np.random.default_rng(14)
    done = 0
    for _ in range(24):  # bounded: a broken Gauss-Newton fails here instead of looping
        q = pin.integrate(model, q0, 0.1 * rng.normal(size=model.nv))
        v = rng.normal(size=model.nv)
        try:
            q_out, v_out, it = c.project(q, v)
        except rs.SingularConfigurationError:  # a start Gauss-Newton cannot close: another
            continue
        done += 1
        assert it >= 2
        pin.framesForwardKinematics(model, data, q_out)
        assert np.linalg.norm(pin.log6(oM_dock.actInv(data.oMf[arm.ee_frame])).vector) < 1e-12
        assert np.linalg.norm(data.oMf[model.getFrameId(elbow)].translation
                              - oM_elbow.translation) < 1e-12
        check_tangent(ref.jacobian(q_out), v, v_out)
    assert done >= 20  # measured: all 24 starts close


def test_a_closure_near_its_singular_position_keeps_its_rank():
    """Close to the double parallelogram's collinear positions (cranks 1-2 mrad off) its smallest
    genuine singular value is 1e-4 to 1e-3 of the largest: a closure close to singular, not a
    redundant one, so the rank stays 3 and v is still the orthogonal projection onto the 1-D
    null(A) (a rank threshold above 1e-3 would drop a real constraint and let |A v| reach
    ~1e-4 |A| |v|). rcond 1e-10 as above: the redundant value is round-off."""
    model = pin.buildModelFromXML(parallelogram_urdf())
    system = MechanismSystem(Mechanism(model, parallelogram_closures()))
    rng = np.random.default_rng(15)
    for a in (2e-3, -2e-3, np.pi - 1e-3):
        q = parallelogram_q(model, a)  # exactly on the branch
        A = parallelogram_A(q, model)
        s = np.linalg.svd(A, compute_uv=False)
        assert 1e-4 < s[2] / s[0] < 1e-3 and s[3] < 1e-15 * s[0]
        for _ in range(4):
            v = rng.normal(size=4)
            q_out, v_out, rank = system.project_qv(q, v)
            assert rank == 3
            check_tangent(parallelogram_A(q_out, model), v, v_out, rcond=1e-10,
                          M=mass_at(model, q_out))
