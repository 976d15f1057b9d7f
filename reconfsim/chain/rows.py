"""Compiled kernels that stack the rows of a closure set (:mod:`reconfsim.chain.closures`).

Python gathers, per frame a closure reads (a "slot"), what Pinocchio computes: the frame
Jacobian and bias acceleration in LOCAL (6 x nv, 6), and, where needed, the pose (R, p) in B;
per weld, its SE(3) log and, for Gauss-Newton, Jlog6. Everything after that (relative twists of
two moving frames, world-aligned point rows, the row selection) runs here, for every closure at
once, so the number of closures costs no Python work beyond Pinocchio's getters.

Layout arrays (built once by ``ClosureSet``):
  kind (K,): KIND_POINT or KIND_WELD; a, t (K,): slots of the closing frame and of the reference
  frame (-1: a fixed pose in B); ref_p (K, 3): the fixed reference point of a point closure to
  the world [m]; start (K + 1,): the closures' first rows; axes (m,): each row's axis in its
  closure's 6-vector (weld: x y z rx ry rz in the frame a's axes) or 3-vector (point: world x y z).
Spatial vectors are [linear; angular].
"""

from __future__ import annotations

import numpy as np
from numba import njit

KIND_POINT = 0
KIND_WELD = 1


@njit(cache=True)
def _relative_placement(Ra, pa, Rt, pt):
    """a_M_t = (o_M_a)^-1 o_M_t as (R, p)."""
    R = np.empty((3, 3))
    p = np.empty(3)
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += Ra[k, i] * (pt[k] - pa[k])
        p[i] = s
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Ra[k, i] * Rt[k, j]
            R[i, j] = s
    return R, p


@njit(cache=True)
def _act(R, p, m, out):
    """out = Ad(M) m for M = (R, p) and a motion m = [v; w]: [R v + p x (R w); R w]."""
    for i in range(3):
        sv = 0.0
        sw = 0.0
        for k in range(3):
            sv += R[i, k] * m[k]
            sw += R[i, k] * m[3 + k]
        out[i] = sv
        out[3 + i] = sw
    wx, wy, wz = out[3], out[4], out[5]
    out[0] += p[1] * wz - p[2] * wy
    out[1] += p[2] * wx - p[0] * wz
    out[2] += p[0] * wy - p[1] * wx


@njit(cache=True)
def _cross_motion(a, b, out):
    """out = a x b for motions a = [v; w]: [w_a x v_b + v_a x w_b; w_a x w_b]."""
    out[0] = a[4] * b[2] - a[5] * b[1] + a[1] * b[5] - a[2] * b[4]
    out[1] = a[5] * b[0] - a[3] * b[2] + a[2] * b[3] - a[0] * b[5]
    out[2] = a[3] * b[1] - a[4] * b[0] + a[0] * b[4] - a[1] * b[3]
    out[3] = a[4] * b[5] - a[5] * b[4]
    out[4] = a[5] * b[3] - a[3] * b[5]
    out[5] = a[3] * b[4] - a[4] * b[3]


@njit(cache=True)
def _weld_jacobian(J, R, p, a, t, out):
    """J_rel = J_a - Ad(a_M_t) J_t (6 x nv, frame a): the relative twist's Jacobian."""
    nv = J.shape[2]
    out[:, :] = J[a]
    if t < 0:
        return
    aR, ap = _relative_placement(R[a], p[a], R[t], p[t])
    col = np.empty(6)
    moved = np.empty(6)
    for j in range(nv):
        for i in range(6):
            col[i] = J[t, i, j]
        _act(aR, ap, col, moved)
        for i in range(6):
            out[i, j] -= moved[i]


@njit(cache=True)
def _point_jacobian(J, R, a, t, out):
    """d(p_a - p_t)/dq in B (rows 0..2 of out): R_f times the linear rows of J_f (LOCAL)."""
    nv = J.shape[2]
    for i in range(3):
        for j in range(nv):
            s = 0.0
            for k in range(3):
                s += R[a, i, k] * J[a, k, j]
            if t >= 0:
                for k in range(3):
                    s -= R[t, i, k] * J[t, k, j]
            out[i, j] = s


@njit(cache=True)
def _twist(J, v):
    """J v (6,) for a 6 x nv Jacobian J: a frame's twist [m/s; rad/s]."""
    tw = np.zeros(6)
    for i in range(6):
        s = 0.0
        for j in range(J.shape[1]):
            s += J[i, j] * v[j]
        tw[i] = s
    return tw


@njit(cache=True)
def _origin_acceleration(J, acc, R, f, v):
    """The classical acceleration of frame f's origin in B at q'' = 0 [m/s^2]:
    R (a + w x u) with (u, w) = J v and a the linear part of the LOCAL bias acceleration."""
    tw = _twist(J[f], v)
    local = np.empty(3)
    local[0] = acc[f, 0] + tw[4] * tw[2] - tw[5] * tw[1]
    local[1] = acc[f, 1] + tw[5] * tw[0] - tw[3] * tw[2]
    local[2] = acc[f, 2] + tw[3] * tw[1] - tw[4] * tw[0]
    out = np.empty(3)
    for i in range(3):
        out[i] = R[f, i, 0] * local[0] + R[f, i, 1] * local[1] + R[f, i, 2] * local[2]
    return out


@njit(cache=True)
def stack_motion(J, acc, R, p, v, kind, a, t, start, axes):
    """(A (m x nv), A' q' (m,)): Eq. (8) and the bias acceleration of every closure, stacked.

    Weld rows (frame a's axes), with X = Ad(a_M_t) and v_rel = J_rel v:
    d/dt v_rel = a_a - X a_t + v_rel x (X v_t), since d/dt X = -ad(v_rel) X.
    Point rows (world axes): the difference of the two origins' classical accelerations.

    Args:
        J, acc: per slot, the frame Jacobian (6 x nv) and bias acceleration (6,) in LOCAL
            (after ``pin.computeAllTerms``); R, p: per slot, the pose in B (read only for
            closures that need it: a moving reference, or a point closure).
        v: q' (nv,).
    """
    K = kind.shape[0]
    nv = J.shape[2]
    m = axes.shape[0]
    A = np.empty((m, nv))
    gamma = np.empty(m)
    rel = np.empty((6, nv))
    bias = np.empty(6)
    for k in range(K):
        ak, tk = a[k], t[k]
        if kind[k] == KIND_WELD:
            _weld_jacobian(J, R, p, ak, tk, rel)
            for i in range(6):
                bias[i] = acc[ak, i]
            if tk >= 0:
                aR, ap = _relative_placement(R[ak], p[ak], R[tk], p[tk])
                moved = np.empty(6)
                _act(aR, ap, acc[tk], moved)
                v_t_a = np.empty(6)
                _act(aR, ap, _twist(J[tk], v), v_t_a)
                v_rel = _twist(rel, v)
                cross = np.empty(6)
                _cross_motion(v_rel, v_t_a, cross)
                for i in range(6):
                    bias[i] += cross[i] - moved[i]
        else:
            _point_jacobian(J, R, ak, tk, rel)
            acc_a = _origin_acceleration(J, acc, R, ak, v)
            for i in range(3):
                bias[i] = acc_a[i]
            if tk >= 0:
                acc_t = _origin_acceleration(J, acc, R, tk, v)
                for i in range(3):
                    bias[i] -= acc_t[i]
        for r in range(start[k], start[k + 1]):
            A[r] = rel[axes[r]]
            gamma[r] = bias[axes[r]]
    return A, gamma


@njit(cache=True)
def stack_jacobian(J, R, p, kind, a, t, start, axes):
    """A (m x nv), Eq. (8) per closure, from the slots' LOCAL Jacobians and poses."""
    return _stacked_jacobian(J, R, p, np.zeros((0, 6, 6)), False, kind, a, t, start, axes)


@njit(cache=True)
def stack_residual(p, logs, kind, a, t, ref_p, start, axes):
    """g (m,) [m, rad]: weld rows from each weld's log6(t_M_a) (``logs``, (K, 6)); point rows
    p_a - p_t in B (p_t the fixed ``ref_p`` for the world)."""
    K = kind.shape[0]
    g = np.empty(axes.shape[0])
    for k in range(K):
        for r in range(start[k], start[k + 1]):
            i = axes[r]
            if kind[k] == KIND_WELD:
                g[r] = logs[k, i]
            elif t[k] >= 0:
                g[r] = p[a[k], i] - p[t[k], i]
            else:
                g[r] = p[a[k], i] - ref_p[k, i]
    return g


@njit(cache=True)
def stack_residual_jacobian(J, R, p, jlogs, kind, a, t, start, axes):
    """dg/dq (m x nv), exact off the manifold: S Jlog6(t_M_a) J_rel for welds (``jlogs``,
    (K, 6, 6)); the point rows' Jacobian is exact everywhere."""
    return _stacked_jacobian(J, R, p, jlogs, True, kind, a, t, start, axes)


@njit(cache=True)
def _stacked_jacobian(J, R, p, jlogs, with_jlog, kind, a, t, start, axes):
    """The rows of every closure's relative Jacobian, the welds' times their Jlog6 with
    ``with_jlog``."""
    K = kind.shape[0]
    nv = J.shape[2]
    G = np.empty((axes.shape[0], nv))
    rel = np.empty((6, nv))
    for k in range(K):
        if kind[k] == KIND_WELD:
            _weld_jacobian(J, R, p, a[k], t[k], rel)
            full = jlogs[k] @ rel if with_jlog else rel
        else:
            _point_jacobian(J, R, a[k], t[k], rel)
            full = rel
        for r in range(start[k], start[k + 1]):
            G[r] = full[axes[r]]
    return G
