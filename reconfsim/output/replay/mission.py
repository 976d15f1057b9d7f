"""Meshcat replay of a whole mission: the scene of :mod:`reconfsim.output.replay.viewer` plus

* ``dock``: the port's triad, visible only while the arm is docked;
* ``locks/<group>/locked`` and ``locks/<group>/unlocked``: a red (locked) or green (unlocked)
  translucent sleeve on each lock group's first joint (the one nearest the base: a canonical
  cylinder's twist, at its housing), whichever matches the sample's lock state.

Poses are 4x4 transforms in B [m]. Like :mod:`reconfsim.output.replay.viewer` this imports
meshcat, so it is
imported only for ``replay`` and ``--html``.
"""

from __future__ import annotations

from pathlib import Path

import meshcat
import meshcat.geometry as mg
import numpy as np

from .scene import Run, Scene

LOCKED_RGB, UNLOCKED_RGB = 0xD62728, 0x2CA02C
SLEEVE_RADIUS = 0.09  # [m] just outside a canonical housing drum (radius 0.064 m, length 0.1 m)
# a mission spans ~4 m (the unfolded arm reaching out): the camera stands farther back than
# the docked replays' (viz.VIEW_CENTER, viz.CAMERA_OFFSET), in B [m]
VIEW_CENTER = np.array([1.5, 0.2, 0.8])
CAMERA_OFFSET = np.array([1.6, -4.4, 2.0])


def is_mission(run_dir: Path) -> bool:
    """Whether a result folder holds a mission (it has per-sample phases)."""
    path = Path(run_dir) / "trajectory.npz"
    try:
        with np.load(path, allow_pickle=False) as npz:
            return "phase_kinds" in npz.files
    except (OSError, ValueError):
        return False


class MissionScene(Scene):
    """The replay scene of a mission: the arm (and ghost), the port shown while docked, the
    lock groups coloured by lock state.

    Args:
        vis: the meshcat visualizer.
        run: the result read by :func:`reconfsim.output.replay.viewer.load_run` (the full
            arm, every group unlocked).
        run_dir: its folder, for the per-sample ``docked`` and ``locked`` flags.
    """

    def __init__(self, vis: meshcat.Visualizer, run: Run, run_dir: Path):
        super().__init__(vis, run.arm, np.nan_to_num(run.dock, nan=0.0), run.q_hat is not None)
        with np.load(Path(run_dir) / "trajectory.npz", allow_pickle=False) as npz:
            self.docked = np.asarray(npz["docked"], bool)
            self.locked = np.asarray(npz["locked"], bool)
            # results written before lock groups had their name: "cylinders"
            self.cylinders = [str(c) for c in npz["lock_groups" if "lock_groups" in npz.files
                                                  else "cylinders"]]
        shift = np.eye(4)
        shift[:3, 3] = -VIEW_CENTER
        vis.set_transform(shift)
        dx, dy, dz = CAMERA_OFFSET  # the camera node is rotated: (x, y, z)_B -> (x, z, -y)
        vis["/Cameras/default/rotated/<object>"].set_property("position", [dx, dz, -dy])
        model = run.arm.model
        # each group's joint nearest the base (canonical: a cylinder's twist, at its housing)
        locks = run.arm.description.locks
        self.housing = [min(model.getJointId(j) for _, j in locks[c]) for c in self.cylinders]
        for c in self.cylinders:
            for state, rgb in (("locked", LOCKED_RGB), ("unlocked", UNLOCKED_RGB)):
                vis[f"locks/{c}/{state}"].set_object(
                    mg.Sphere(SLEEVE_RADIUS),
                    mg.MeshLambertMaterial(color=rgb, transparent=True, opacity=0.6))

    def housing_poses(self, q: np.ndarray) -> list[np.ndarray]:
        """Pose in B (4, 4) of each cylinder's housing joint at q."""
        import pinocchio as pin

        pin.forwardKinematics(self.arm.model, self.robot.data, q)
        return [self.robot.data.oMi[j].homogeneous for j in self.housing]

    def show_states(self, i: int, q: np.ndarray) -> None:
        """Set the dock's and the sleeves' visibility and poses to sample i (a still view)."""
        self.vis["dock"].set_property("visible", bool(self.docked[i]))
        for k, (c, T) in enumerate(zip(self.cylinders, self.housing_poses(q))):
            for state in ("locked", "unlocked"):
                node = self.vis[f"locks/{c}/{state}"]
                node.set_transform(T)
                node.set_property("visible", bool(self.locked[i, k]) == (state == "locked"))

    def show(self, q, q_hat=None, ghost=False):
        super().show(q, q_hat, ghost)
        self.show_states(0, q)

    def animation(self, run: Run, idx: np.ndarray, speed: float):
        """The arm's keyframes plus, per frame, the dock's visibility and the sleeves' state."""
        anim = super().animation(run, idx, speed)
        for i in idx:
            frame = anim.at_frame(self.vis, float(run.t[i]))
            frame["dock"].set_property("visible", "boolean", bool(self.docked[i]))
            for k, (c, T) in enumerate(zip(self.cylinders, self.housing_poses(run.q[i]))):
                for state in ("locked", "unlocked"):
                    node = frame[f"locks/{c}/{state}"]
                    node.set_transform(T)
                    node.set_property("visible", "boolean",
                                      bool(self.locked[i, k]) == (state == "locked"))
        return anim
