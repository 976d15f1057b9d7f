"""The replay scene of a result folder: the arm (and the estimate's ghost) in meshcat, the dock,
the camera, the keyframes of an animation; :class:`Run` is a result read back for display.
Shared by :mod:`reconfsim.output.replay.viewer` and :mod:`reconfsim.output.replay.mission`
(whose scene extends it).
Imports meshcat: imported only for ``replay``, ``--viz`` and ``--html``."""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import meshcat.animation
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from ...arm.model import Arm

GHOST_RGBA = (0.55, 0.8, 1.0, 0.35)
CONTACT_RGBA = (0.9, 0.05, 0.05, 1.0)  # a body in contact (collision.Clearance) in a replay
VIEW_CENTER = np.array([1.0, 0.2, 0.05])    # point of B the camera orbits around [m]
CAMERA_OFFSET = np.array([0.7, -1.9, 0.9])  # camera position relative to VIEW_CENTER, in B [m]


@dataclass
class Run:
    """A result folder read back for display.

    Attributes:
        arm: the arm rebuilt from the stored URDF (same reduction as the run).
        t: sample times (N,) [s].
        q: configurations (N, nq) in Pinocchio order [rad, m].
        q_hat: q with psi replaced by psi_hat (N, nq), or None (no estimator in "free" runs).
        ghost: (N,) True where max |psi_hat - psi| > GHOST_THRESHOLD.
        dock: dock pose D in B (4, 4).
        partial: the run stopped early.
        message: the run's final message.
    """

    arm: Arm
    t: np.ndarray
    q: np.ndarray
    q_hat: np.ndarray | None
    ghost: np.ndarray
    dock: np.ndarray
    partial: bool
    message: str


class Scene:
    """The arm, the ghost, the base and dock triads in one meshcat visualizer."""

    def __init__(self, vis: meshcat.Visualizer, arm: Arm, oM_dock: np.ndarray,
                 with_ghost: bool):
        self.vis, self.arm = vis, arm
        vis.delete()
        self.robot = MeshcatVisualizer(arm.model, None, arm.visual_model)
        self.robot.initViewer(viewer=vis)
        self.robot.loadViewerModel(rootNodeName="arm")
        self.ghost = None
        if with_ghost:
            self.ghost = MeshcatVisualizer(arm.model, None, arm.visual_model.copy())
            self.ghost.initViewer(viewer=vis)
            self.ghost.loadViewerModel(rootNodeName="estimate", visual_color=list(GHOST_RGBA))
            vis["estimate"].set_property("visible", False)
        # bodies in contact are drawn red in a replay: a red copy of the arm, each part hidden
        self.contact = MeshcatVisualizer(arm.model, None, arm.visual_model.copy())
        self.contact.initViewer(viewer=vis)
        self.contact.loadViewerModel(rootNodeName="contact", visual_color=list(CONTACT_RGBA))
        for g in arm.visual_model.geometryObjects:
            vis["contact/visuals/" + g.name].set_property("visible", False)
        vis["B"].set_object(mg.triad(0.4))
        vis["dock"].set_object(mg.triad(0.3))
        vis["dock"].set_transform(np.asarray(oM_dock, float))
        # The camera orbits around the origin of the viewer, so shift the scene to put
        # VIEW_CENTER there; the grid and meshcat's own axes are hidden (B has its triad).
        shift = np.eye(4)
        shift[:3, 3] = -VIEW_CENTER
        vis.set_transform(shift)
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        dx, dy, dz = CAMERA_OFFSET  # the camera node is rotated: (x, y, z)_B -> (x, z, -y)
        vis["/Cameras/default/rotated/<object>"].set_property("position", [dx, dz, -dy])

    def placements(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Node path (relative to ``arm/visuals``) -> pose in B (4, 4) of each geometry at q."""
        m, gm = self.arm.model, self.arm.visual_model
        data, gdata = self.robot.data, self.robot.visual_data
        pin.forwardKinematics(m, data, q)
        pin.updateGeometryPlacements(m, data, gm, gdata)
        return {g.name: gdata.oMg[i].homogeneous for i, g in enumerate(gm.geometryObjects)}

    def show(self, q: np.ndarray, q_hat: np.ndarray | None = None, ghost: bool = False):
        """Place the arm at q and, when ``ghost``, the estimate at q_hat [rad, m]."""
        self.robot.display(q)
        if self.ghost is not None:
            if ghost and q_hat is not None:
                self.ghost.display(q_hat)
            self.vis["estimate"].set_property("visible", bool(ghost))

    def animation(self, run: Run, idx: np.ndarray, speed: float) -> meshcat.animation.Animation:
        """The keyframes of samples ``idx``; keyframe time t [s] plays at t / speed."""
        from ...arm.collision import Clearance

        anim = meshcat.animation.Animation(default_framerate=speed)
        clearance = Clearance(self.arm)
        touching = {i: clearance.in_contact(run.q[i]) for i in idx}
        ever = set().union(*touching.values())
        for i in idx:
            frame = anim.at_frame(self.vis, float(run.t[i]))
            for name, T in self.placements(run.q[i]).items():
                frame["arm/visuals/" + name].set_transform(T)
                if name in ever:  # swap the part for its red copy while it is in contact
                    frame["contact/visuals/" + name].set_transform(T)
                    red = name in touching[i]
                    frame["contact/visuals/" + name].set_property("visible", "boolean", red)
                    frame["arm/visuals/" + name].set_property("visible", "boolean", not red)
            if self.ghost is not None and run.q_hat is not None:
                for name, T in self.placements(run.q_hat[i]).items():
                    frame["estimate/visuals/" + name].set_transform(T)
                frame["estimate"].set_property("visible", "boolean", bool(run.ghost[i]))
        return anim
