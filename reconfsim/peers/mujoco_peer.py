"""MuJoCo: the same URDF through MuJoCo's URDF import, the dock as a weld equality between a
site at the EE frame and a site at the dock pose (``MjSpec``), contacts and gravity off,
generalized forces through ``qfrc_applied``; its default integrator (semi-implicit Euler) at a
fixed ``opt.timestep``.

Settings: MuJoCo's default ``solref``/``solimp`` (a soft weld: time constant 0.02 s), a stiff
weld (``solref`` time constant 2 timesteps, MuJoCo's stable floor; ``solimp`` 0.99-0.9999), and
the stiff weld under MuJoCo's RK4 instead of its default semi-implicit Euler.
"""

from __future__ import annotations

import time

import numpy as np

from .problem import Problem

# keep the URDF's bodies as they are: no merged fixed links (the EE link stays a body), no
# inertia balancing, no visual meshes (reconfsim's geometry is primitives)
COMPILER = ('<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false" '
            'strippath="true"/></mujoco>')


def _with_compiler(urdf: str) -> str:
    start = urdf.index("<robot")
    end = urdf.index(">", start) + 1
    return urdf[:end] + COMPILER + urdf[end:]


def build(problem: Problem, timestep: float, stiff: bool = False, integrator: str = "EULER"):
    """(model, data, qpos index, dof index) in Pinocchio's joint order; ``integrator`` one of
    MuJoCo's ``mjtIntegrator`` names without the prefix (EULER, its default; RK4; IMPLICITFAST)."""
    import mujoco

    spec = mujoco.MjSpec.from_string(_with_compiler(problem.urdf))
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator}")
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT  # no contacts in the peers
    ee = spec.body(problem.ee_link)
    ee.add_site(name="reconfsim_ee", pos=[0.0, 0.0, 0.0])
    d = problem.dock
    wxyz = np.roll(pin_quat(d.rotation), 1)
    spec.worldbody.add_site(name="reconfsim_dock", pos=d.translation.tolist(), quat=wxyz.tolist())
    eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_SITE,
                           name1="reconfsim_ee", name2="reconfsim_dock")
    if stiff:
        eq.solref = [2 * timestep, 1.0]
        eq.solimp = [0.99, 0.9999, 0.001, 0.5, 2.0]
    model = spec.compile()
    data = mujoco.MjData(model)
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in problem.joint_names]
    if min(jid) < 0:
        raise ValueError("a joint of the problem is missing in MuJoCo's model")
    return model, data, model.jnt_qposadr[jid], model.jnt_dofadr[jid]


def pin_quat(R: np.ndarray) -> np.ndarray:
    """[x, y, z, w] of a rotation matrix (Pinocchio's order)."""
    import pinocchio as pin

    return pin.Quaternion(R).coeffs()


def mass_matrix(problem: Problem, q: np.ndarray) -> np.ndarray:
    """MuJoCo's M(q) in Pinocchio's joint order."""
    import mujoco

    model, data, qi, di = build(problem, 1e-3)
    data.qpos[qi] = q
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)  # MuJoCo 4: (model, data, dst)
    return M[np.ix_(di, di)]


def simulate(problem: Problem, timestep: float, stiff: bool = False, integrator: str = "EULER"):
    """(Q, V) at the problem's sample times and the wall time of the stepping [s]. The torque is
    set by MuJoCo's control callback at each evaluation's own time (RK4's stages included)."""
    import mujoco

    model, data, qi, di = build(problem, timestep, stiff, integrator)
    data.qpos[qi], data.qvel[di] = problem.q0, problem.v0
    mujoco.mj_forward(model, data)
    times = problem.sample_times
    per_sample = problem.steps_per_sample(timestep)
    Q, V = np.empty((len(times), len(qi))), np.empty((len(times), len(di)))
    Q[0], V[0] = data.qpos[qi], data.qvel[di]
    tau = problem.tau
    if tau is not None:
        def control(m, d):
            d.qfrc_applied[di] = tau(d.time)

        mujoco.set_mjcb_control(control)
    try:
        start = time.perf_counter()
        for k in range(1, len(times)):
            mujoco.mj_step(model, data, per_sample)
            Q[k], V[k] = data.qpos[qi], data.qvel[di]
        wall = time.perf_counter() - start
    finally:
        mujoco.set_mjcb_control(None)
    return Q, V, wall
