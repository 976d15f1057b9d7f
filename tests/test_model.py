"""The canonical xacro model (PHYSICS.md section 2), its arguments, and locking."""

import numpy as np
import pinocchio as pin
import pytest

import reconfsim as rs
from reconfsim.arm.model import check_urdf

JOINT_ORDER = ("th1", "th2", "cyl1_twist", "cyl1_length", "th3", "cyl2_twist", "cyl2_length",
               "th4", "th5", "th6")


def test_canonical_joint_order_masses_and_limits(arm):
    model = arm.model
    assert arm.joint_names == JOINT_ORDER
    assert model.nq == model.nv == 10
    assert arm.passive_names == ("L1", "alpha1", "L2", "alpha2")
    assert [arm.joint_names[i] for i in arm.passive] == ["cyl1_length", "cyl1_twist",
                                                          "cyl2_length", "cyl2_twist"]
    # 6 joints + 2 housings at 2 kg, and 2 x (0.95 + 1.0) m of tube at 1 kg/m
    assert sum(I.mass for I in model.inertias) == pytest.approx(19.9, abs=1e-12)
    lengths = [model.joints[model.getJointId(j)].idx_q for j in ("cyl1_length", "cyl2_length")]
    assert np.allclose(model.lowerPositionLimit[lengths], 0.9)
    assert np.allclose(model.upperPositionLimit[lengths], 2.0)
    others = [i for i in range(10) if i not in lengths]
    assert np.allclose(model.upperPositionLimit[others], 2 * np.pi)
    assert np.all(model.gravity.linear == 0.0)


def test_canonical_dock_pose(arm, q0):
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    oM_ee = data.oMf[arm.ee_frame]
    assert np.allclose(oM_ee.translation, [1.6, 0.2, 0.4], atol=1e-12)
    assert np.allclose(oM_ee.rotation, np.eye(3), atol=1e-12)


def test_length_coordinate_is_the_joint_distance(arm, q0):
    """cylN_length's coordinate is the th2 -> th3 distance, whatever the twists are."""
    model, data = arm.model, arm.model.createData()
    q = q0.copy()
    q[arm.passive] = [1.37, 0.8, 1.61, -0.4]
    pin.forwardKinematics(model, data, q)
    p = {n: data.oMi[model.getJointId(n)].translation for n in ("th2", "th3", "th4")}
    assert np.linalg.norm(p["th3"] - p["th2"]) == pytest.approx(1.37, abs=1e-12)
    assert np.linalg.norm(p["th4"] - p["th3"]) == pytest.approx(1.61, abs=1e-12)


def test_model_arguments_change_the_model():
    heavy = rs.load_arm({"tube_density": 2.0, "joint_mass": 3.0})
    assert sum(I.mass for I in heavy.model.inertias) == pytest.approx(8 * 3.0 + 2 * 3.9, abs=1e-12)
    tall = rs.load_arm({"d1": 0.3})
    data = tall.model.createData()
    pin.framesForwardKinematics(tall.model, data, tall.q_from(rs.canonical_theta0(), [1, 0, 1, 0]))
    assert data.oMf[tall.ee_frame].translation[2] == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("args, key", [
    ({"tube_density": -1.0}, "tube_density"),
    ({"joint_mass": 0.0}, "joint_mass"),
    ({"length_max": 2.5}, "length_max"),
    ({"length_min": 1.5, "length_max": 1.2}, "length_min"),
    ({"no_such_arg": 1.0}, "no_such_arg"),
    ({"d4": float("nan")}, "d4"),
    ({"extra_modules": 1.5}, "extra_modules"),
    ({"extra_modules": -1}, "extra_modules"),
])
def test_bad_model_argument_gives_one_line_error_naming_it(args, key):
    with pytest.raises(rs.ReconfsimError) as err:
        rs.expand_urdf(args)
    message = str(err.value)
    assert f": {key}:" in message and "\n" not in message
    assert "reconf6.urdf.xacro" in message


def test_extra_modules_lengthen_the_chain_for_the_bench():
    """Each extra module adds a pitch joint and a cylinder (3 DOF) and its 4.9 kg; 0 is the arm."""
    assert rs.expand_urdf({"extra_modules": 0}) == rs.expand_urdf()
    base = pin.buildModelFromXML(rs.expand_urdf())
    for k in (1, 3):
        model = pin.buildModelFromXML(rs.expand_urdf({"extra_modules": k}))
        assert model.nv == 10 + 3 * k
        extra_mass = sum(I.mass for I in model.inertias) - sum(I.mass for I in base.inertias)
        assert extra_mass == pytest.approx(k * (2 * 2.0 + 1.95), abs=1e-12)
        assert model.names[-3:].tolist() == ["th4", "th5", "th6"]
    with pytest.raises(rs.ReconfsimError, match="extra_modules"):
        rs.load_arm({"extra_modules": 1})


def test_malformed_urdf_is_rejected():
    with pytest.raises(rs.ReconfsimError, match="malformed URDF"):
        check_urdf("<robot name='x'><link name='a'/><joint name='j' type='revolute'>",
                   "broken.urdf")


def test_locking_one_cylinder_gives_the_reduced_model(arm):
    locked = rs.load_arm(unlocked=["cyl1"], locked_psi={"L2": 1.3, "alpha2": 0.2})
    assert locked.model.nq == 8
    assert locked.passive_names == ("L1", "alpha1")
    assert locked.locked_q == {"cyl2_length": 1.3, "cyl2_twist": 0.2}
    theta = rs.canonical_theta0() + 0.1
    q_red = locked.q_from(theta, [1.2, 0.5])
    q_full = arm.q_from(theta, [1.2, 0.5, 1.3, 0.2])
    d_red, d_full = locked.model.createData(), arm.model.createData()
    pin.framesForwardKinematics(locked.model, d_red, q_red)
    pin.framesForwardKinematics(arm.model, d_full, q_full)
    assert np.allclose(d_red.oMf[locked.ee_frame].homogeneous,
                       d_full.oMf[arm.ee_frame].homogeneous, atol=1e-12)
    # same inertia seen by the remaining joints
    M_red = pin.crba(locked.model, d_red, q_red)
    M_full = pin.crba(arm.model, d_full, q_full)
    keep = [arm.joint_names.index(n) for n in locked.joint_names]
    assert np.allclose(M_red, M_full[np.ix_(keep, keep)], atol=1e-12)


def test_crba_fills_the_full_symmetric_matrix(arm, q0):
    """The dynamics kernel reads all of data.M; PHYSICS.md warns this may change across versions."""
    data = arm.model.createData()
    pin.computeAllTerms(arm.model, data, q0 + 0.1, np.ones(10))
    assert np.array_equal(data.M, data.M.T)
    assert np.all(np.linalg.eigvalsh(data.M) > 0)
