"""Obstacles around the arm (a scenario's ``[[obstacle]]`` tables): fixed boxes, cylinders and
spheres in B, added to the arm's collision and visual models as geometry of Pinocchio's
universe, each on its own frame ``obstacle_<name>``, so that the clearance checks them as it
checks the satellite (:mod:`reconfsim.arm.collision`: the universe's geometry is the
"satellite" side of a pair). Frames: B; sizes [m]; rpy [rad] (roll, pitch, yaw about x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

# a shape's size entries: box [x y z] full lengths; cylinder [radius, length] along its z axis;
# sphere [radius]
SIZES = {"box": 3, "cylinder": 2, "sphere": 1}
OBSTACLE_RGBA = np.array([0.55, 0.35, 0.75, 0.8])


@dataclass(frozen=True)
class Obstacle:
    """A fixed shape in B.

    Attributes:
        name: unique among the obstacles (its frame is ``obstacle_<name>``).
        shape: one of :data:`SIZES`; size: as :data:`SIZES` says [m].
        position: its centre in B [m]; rpy: its orientation [rad].
    """

    name: str
    shape: str
    size: tuple[float, ...]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def placement(self) -> pin.SE3:
        return pin.SE3(pin.rpy.rpyToMatrix(np.array(self.rpy, float)),
                       np.array(self.position, float))

    def geometry(self):
        import coal

        s = self.size
        return {"box": lambda: coal.Box(*s), "cylinder": lambda: coal.Cylinder(*s),
                "sphere": lambda: coal.Sphere(*s)}[self.shape]()


def add_obstacles(model: pin.Model, geometry_models, obstacles) -> None:
    """Add each obstacle's frame to ``model`` and its shape to every one of ``geometry_models``
    (the visual and the collision model), on the universe."""
    for ob in obstacles:
        frame = model.addFrame(pin.Frame(f"obstacle_{ob.name}", 0, 0, ob.placement(),
                                         pin.FrameType.OP_FRAME))
        for gm in geometry_models:
            g = pin.GeometryObject(f"obstacle_{ob.name}", 0, frame, ob.placement(),
                                   ob.geometry())
            g.meshColor = OBSTACLE_RGBA
            gm.addGeometryObject(g)


def to_dicts(obstacles) -> list[dict]:
    """The obstacles as JSON-ready tables (stored with a result, read back by a replay)."""
    return [{"name": o.name, "shape": o.shape, "size": list(o.size),
             "position": list(o.position), "rpy": list(o.rpy)} for o in obstacles]


def from_dicts(items) -> tuple[Obstacle, ...]:
    return tuple(Obstacle(d["name"], d["shape"], tuple(d["size"]), tuple(d["position"]),
                          tuple(d["rpy"])) for d in items)
