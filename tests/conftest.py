"""Shared fixtures: the canonical arm docked at its canonical start, random consistent states, and
an empty working folder for the command line."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

import reconfsim as rs


@pytest.fixture
def work(tmp_path, monkeypatch):
    """An empty working folder (runs/ defaults land here)."""
    folder = tmp_path / "work"
    folder.mkdir()
    monkeypatch.chdir(folder)
    return folder


@pytest.fixture(scope="session")
def arm() -> rs.Arm:
    return rs.load_arm()


@pytest.fixture(scope="session")
def q0(arm) -> np.ndarray:
    return arm.q_from(rs.canonical_theta0(), [1.0, 0.0, 1.0, 0.0])


@pytest.fixture(scope="session")
def constraint(arm, q0) -> rs.DockConstraint:
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, q0)
    return rs.DockConstraint(arm, data.oMf[arm.ee_frame])


def consistent_states(constraint: rs.DockConstraint, q0: np.ndarray, n: int, seed: int = 0,
                      spread: float = 0.3):
    """n random (q, v, tau): q on the manifold near q0, v in null(A), tau ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    model = constraint.model
    out = []
    while len(out) < n:
        q = pin.integrate(model, q0, spread * rng.normal(size=model.nv))
        q = np.clip(q, model.lowerPositionLimit, model.upperPositionLimit)
        try:
            q, v, _ = constraint.project(q, rng.normal(size=model.nv))
        except rs.SingularConfigurationError:
            continue
        out.append((q, v, rng.normal(size=model.nv)))
    return out


# The accepted sets, written out by class (the reference for is_lower_pair): every set whose free
# directions form a subgroup of SE(3). Rigid; rotations held with any translations (prismatic,
# planar-translation, spatial translation); spherical; revolute; cylindrical; planar; one free
# rotation with all translations.
ROT = ("rx", "ry", "rz")
LOWER_PAIRS = sorted({tuple(sorted(s, key=rs.DIRECTIONS.index)) for s in (
    [ROT + t for n in range(4) for t in itertools.combinations(("x", "y", "z"), n)]
    + [("x", "y", "z")] + [("x", "y", "z") + p for p in itertools.combinations(ROT, 2)]
    + [("x", "y", "rx", "ry"), ("x", "z", "rx", "rz"), ("y", "z", "ry", "rz")]
    + [("x", "ry", "rz"), ("y", "rx", "rz"), ("z", "rx", "ry")]
    + [("ry", "rz"), ("rx", "rz"), ("rx", "ry")])})
