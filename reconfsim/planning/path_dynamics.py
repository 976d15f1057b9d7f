"""Inverse dynamics of the docked chain along a straight path in psi: what the motors must give
for a timing s(t) of psi(s) = psi_a + s (psi_b - psi_a), s in [0, 1].

Along the path theta(s) solves Phi(theta, psi(s)) = 0 (Eq. 5; the planner's continuation), and
with W = [Q; I] (the columns of q' in Pinocchio's v order, Q = -A_theta^-1 A_psi the active
rates per passive rate, Eq. 8 solved for theta'):

    q' = W d,   A q'' + gamma(q, q') = 0 with psi'' = 0,   so theta'' = -A_theta^-1 gamma,
    q. = q' s.,  q.. = q' s.. + q'' s.^2.

The ten equations M q.. + h = S^T tau + A^T lambda (Eq. 9, no friction) projected on W (A W = 0
removes the dock's reaction) leave the k = 4 equations of the motion of psi,

    Q^T tau = W^T (M q.. + h) = a u + b x + c,   u = s.., x = s.^2,
    a = W^T M q',  b = W^T (M q'' + C(q, q') q'),  c = W^T G(q),

and n_a - k = 2 free internal forces (motor torques that only load the dock: Q^T tau = 0). The
torques the motors can give, |tau_i| <= e_i, map to the generalized forces Q^T E [-1, 1]^n_a,
a zonotope: its facets are normal to every k - 1 of its generators (the columns of Q^T E), so
the exact set of feasible (u, x) is the linear constraint F (a u + b x + c) <= g with one row
pair per such subset (:func:`force_zonotope`). A timing within it has a split for every point:
:func:`split_torque` picks the least weighted-norm torques within the limits: the one that
best uses each motor's limit where the timing needs all of it (the smallest largest fraction
max_i |tau_i| / e_i, :func:`minimax_split`), and continuous along the path.

Refused (one-line errors): a dock and closures that leave A_theta non-square (r != n_a; then
theta(psi) is not unique), and joint friction (its Coulomb part is not linear in (u, x)).
Joint order: theta in ``Arm.active`` order, psi in ``Arm.passive_names`` order; SI units.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..core.errors import ReconfsimError


@dataclass
class PathPoints:
    """The path's terms at grid points s (N,) of one straight segment.

    Attributes:
        s: the grid (N,); psi (N, k), theta (N, n_a), q (N, nq): the configuration there.
        dq: q'(s) (N, nv) in v order; ddq: q''(s) (N, nv).
        Q: theta' per psi' (N, n_a, k).
        a, b, c: the coefficients of Q^T tau = a u + b x + c (N, k).
        gravity: G(q) (N, nv) [N, N m].
    """

    s: np.ndarray
    psi: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    Q: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    gravity: np.ndarray


def check_timeable(exp, key: str = "--time-optimal") -> None:
    """Refuse what the inverse dynamics along a path does not model (see the module docstring)."""
    arm, c, sc = exp.arm, exp.constraint, exp.scenario
    if c.r != len(arm.active):
        raise ReconfsimError.at(sc.source, key, f"the dock and closures hold {c.r} directions "
                                f"for {len(arm.active)} motors: theta(psi) is not unique; "
                                f"allowed: r = {len(arm.active)} (A_theta square)")
    if exp.system.friction is not None:
        raise ReconfsimError.at(sc.source, key, "the scenario has joint friction, which the "
                                "timing does not model (its Coulomb part is not linear in the "
                                "path's acceleration and squared speed); allowed: none")


def segment_points(cont, theta_a: np.ndarray, psi_a: np.ndarray, psi_b: np.ndarray,
                   s: np.ndarray) -> PathPoints:
    """The terms of the segment psi_a -> psi_b at the grid s, theta by the planner's
    continuation from ``theta_a`` (:class:`reconfsim.planning.planner.Continuation`: its arm,
    its dock ``c`` and ``solve(theta, psi)``)."""
    arm, con, solve = cont.arm, cont.c, cont.solve
    model = arm.model
    data = model.createData()
    d = np.asarray(psi_b, float) - np.asarray(psi_a, float)
    n, na, k, nv = len(s), len(arm.active), len(d), model.nv
    out = PathPoints(s, np.outer(1.0 - s, psi_a) + np.outer(s, psi_b), np.zeros((n, na)),
                     np.zeros((n, model.nq)), np.zeros((n, nv)), np.zeros((n, nv)),
                     np.zeros((n, na, k)), np.zeros((n, k)), np.zeros((n, k)), np.zeros((n, k)),
                     np.zeros((n, nv)))
    theta = np.array(theta_a, float)
    W = np.zeros((nv, k))
    W[arm.passive] = np.eye(k)
    for i in range(n):
        theta = solve(theta, out.psi[i])
        q = arm.q_from(theta, out.psi[i])
        A = con.velocity_jacobian(q)
        A_theta = A[:, arm.active]
        Q = -np.linalg.solve(A_theta, A[:, arm.passive])
        W[arm.active] = Q
        dq = W @ d
        pin.computeAllTerms(model, data, q, dq)  # M, C(q, q') q' + G, and the bias of the dock
        gamma = con.motion_terms(data, dq)[1]
        ddq = np.zeros(nv)
        ddq[arm.active] = -np.linalg.solve(A_theta, gamma)
        G = pin.computeGeneralizedGravity(model, data, q)
        # nle = C(q, q') q' + G: b takes its velocity part, c its gravity
        out.a[i] = W.T @ (data.M @ dq)
        out.b[i] = W.T @ (data.M @ ddq + data.nle - G)
        out.c[i] = W.T @ G
        out.theta[i], out.q[i], out.dq[i], out.ddq[i], out.Q[i] = theta, q, dq, ddq, Q
        out.gravity[i] = G
    return out


def force_zonotope(Q: np.ndarray, effort: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F (..., 2 m, k), g (..., 2 m)): {f : F f <= g} = Q^T E [-1, 1]^n_a, the generalized forces
    on psi the motors can give (E = diag(effort)), exactly, for one Q (n_a, k) or a stack
    (..., n_a, k): a facet normal n for every k - 1 of the generators Q^T E (their generalized
    cross product: the signed (k - 1)-minors), its support sum_i |n . generator_i|. A subset of
    generators that spans fewer dimensions gives the row 0 <= 1 (the shape stays
    m = C(n_a, k - 1))."""
    G = np.swapaxes(Q, -1, -2) * effort  # (..., k, n_a): one generator per motor
    k, na = G.shape[-2:]
    normals = []
    for subset in itertools.combinations(range(na), k - 1):
        B = G[..., list(subset)]  # (..., k, k - 1)
        minors = [np.linalg.det(np.delete(B, r, axis=-2)) * (-1.0) ** r for r in range(k)]
        normals.append(np.stack(minors, axis=-1))
    F = np.stack(normals, axis=-2)  # (..., m, k)
    size = np.linalg.norm(F, axis=-1, keepdims=True)
    scale = np.abs(G).max(axis=(-2, -1))[..., None, None] ** (k - 1)
    flat = size <= 1e-10 * scale
    F = np.where(flat, 0.0, F / np.where(flat, 1.0, size))
    h = np.where(flat[..., 0], 1.0, np.abs(F @ G).sum(axis=-1))
    return np.concatenate((F, -F), axis=-2), np.concatenate((h, h), axis=-1)


def minimax_split(Q: np.ndarray, force: np.ndarray, effort: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(tau (..., n_a), max_i |tau_i| / e_i (...)): the motor torques giving the generalized
    force ``force`` (Q^T tau = force) whose largest fraction of its motor's limit is smallest,
    for one Q (n_a, k) or a stack (..., n_a, k). A linear program over the internal forces
    (tau = tau_0 + N mu, N a basis of null(Q^T), n_a - k of them: two for the canonical arm's
    four coordinates) and that fraction t, solved exactly by its vertices: every n_a - k + 1 of
    the 2 n_a rows +-(tau_0 + N mu)_i <= t e_i met as equalities, the feasible one with the
    smallest t."""
    Q, force = np.asarray(Q, float), np.asarray(force, float)
    one = Q.ndim == 2
    Q, force = np.atleast_3d(Q[None] if one else Q), np.atleast_2d(force)
    na, k = Q.shape[-2:]
    # the minimum-norm solution Q (Q^T Q)^-1 force
    QtQ = np.einsum("nak,nal->nkl", Q, Q)
    tau0 = np.einsum("nak,nk->na", Q, np.linalg.solve(QtQ, force[..., None])[..., 0])
    N = internal_forces(Q)  # (n, n_a, m)
    m = N.shape[-1]
    sign = np.concatenate((np.ones(na), -np.ones(na)))
    rows = np.concatenate((sign[None, :, None] * np.concatenate((N, N), axis=1),
                           -np.tile(effort, 2)[None, :, None] * np.ones((len(Q), 1, 1))),
                          axis=2)  # (n, 2 n_a, m + 1): s (N mu)_i - e_i t <= -s tau0_i
    rhs = -sign * np.concatenate((tau0, tau0), axis=1)  # (n, 2 n_a)
    triples = np.array(list(itertools.combinations(range(2 * na), m + 1)))
    Msys = rows[:, triples]  # (n, T, m + 1, m + 1)
    bsys = rhs[:, triples]
    det = np.linalg.det(Msys)
    ok = np.abs(det) > 1e-12 * np.abs(Msys).max(axis=(-2, -1)) ** (m + 1)
    z = np.linalg.solve(np.where(ok[..., None, None], Msys, np.eye(m + 1)),
                        np.where(ok[..., None], bsys, 0.0)[..., None])[..., 0]  # (n, T, m+1)
    slack = rhs[:, None, :] - np.einsum("nrj,ntj->ntr", rows, z)
    ok &= (slack >= -1e-9 * (1.0 + np.abs(rhs)).max(axis=1)[:, None, None]).all(axis=2)
    t = np.where(ok, z[..., -1], np.inf)
    best = t.argmin(axis=1)
    mu = z[np.arange(len(Q)), best, :m]
    tau = tau0 + np.einsum("nam,nm->na", N, mu)
    frac = np.abs(tau / effort).max(axis=1)
    return (tau[0], float(frac[0])) if one else (tau, frac)


def split_torque(Q: np.ndarray, force: np.ndarray, effort: np.ndarray,
                 fraction: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(tau (..., n_a), max_i |tau_i| / e_i (...)): the split of the generalized force ``force``
    (Q^T tau = force) among the motors: the least sum_i (tau_i / e_i)^2 within the limits
    |tau_i| <= c e_i, c = max(1, the smallest largest fraction the force allows,
    :func:`minimax_split`), for one Q (n_a, k) or a stack (..., n_a, k). ``fraction`` (...):
    that smallest largest fraction, ``minimax_split(Q, force, effort)[1]`` for this very force,
    when the caller has it (any other value changes the limits).

    A strictly convex program over the n_a - k internal forces mu (tau = tau_0 + N mu): its
    solution is unique and continuous along a path (the minimax split alone is not: where it
    is not unique its vertices jump between motors from one point to the next), the weighted
    minimum-norm split wherever that is within the limits, and the minimax one where the limits
    leave only it (at the zonotope's boundary: a time-optimal timing's). Solved exactly by its
    active sets: for every set of at most n_a - k rows held as equalities, the minimum on them
    (a KKT system); the feasible one with the least cost is the optimum.
    """
    Q, force = np.asarray(Q, float), np.asarray(force, float)
    one = Q.ndim == 2
    Q, force = (Q[None], force[None]) if one else (Q, force)
    if fraction is None:
        fraction = minimax_split(Q, force, effort)[1]
    cap = np.maximum(1.0, np.reshape(fraction, len(Q)) * (1.0 + 1e-9))
    QtQ = np.einsum("nak,nal->nkl", Q, Q)
    tau0 = np.einsum("nak,nk->na", Q, np.linalg.solve(QtQ, force[..., None])[..., 0])
    N = internal_forces(Q)  # (n, n_a, m)
    n, na, m = N.shape
    if m == 0:  # as many coordinates as motors: no internal force to choose
        tau = tau0
    else:
        w = 1.0 / effort ** 2
        H = np.einsum("nam,a,nal->nml", N, w, N)
        g = np.einsum("nam,a,na->nm", N, w, tau0)
        sign = np.concatenate((np.ones(na), -np.ones(na)))
        A = sign[None, :, None] * np.concatenate((N, N), axis=1)  # rows a_r . mu <= b_r
        b = (cap[:, None] * np.tile(effort, 2)[None]
             - sign * np.concatenate((tau0, tau0), axis=1))
        cands = []
        for size in range(m + 1):
            for rows in itertools.combinations(range(2 * na), size):
                # the minimum of the cost with these rows as equalities: [H A_S^T; A_S 0]
                K = np.zeros((n, m + size, m + size))
                K[:, :m, :m] = H
                rhs = np.concatenate((-g, b[:, list(rows)]), axis=1)
                if size:
                    AS = A[:, list(rows)]
                    K[:, :m, m:] = np.swapaxes(AS, 1, 2)
                    K[:, m:, :m] = AS
                ok = np.abs(np.linalg.det(K)) > 1e-12 * np.abs(K).max(axis=(1, 2)) ** (m + size)
                K[~ok] = np.eye(m + size)
                z = np.linalg.solve(K, rhs[..., None])[..., 0][:, :m]
                cands.append(np.where(ok[:, None], z, np.nan))
        mu = np.stack(cands, axis=1)  # (n, C, m)
        viol = np.einsum("nrm,ncm->ncr", A, mu) - b[:, None, :]
        feasible = (viol <= 1e-9 * (1.0 + np.abs(b)).max(axis=1)[:, None, None]).all(axis=2)
        cost = np.einsum("ncm,nml,ncl->nc", mu, H, mu) + 2.0 * np.einsum("ncm,nm->nc", mu, g)
        cost = np.where(feasible & np.isfinite(cost), cost, np.inf)
        pick = mu[np.arange(n), cost.argmin(axis=1)]
        tau = tau0 + np.einsum("nam,nm->na", N, pick)
    frac = np.abs(tau / effort).max(axis=1)
    return (tau[0], float(frac[0])) if one else (tau, frac)


def internal_forces(Q: np.ndarray) -> np.ndarray:
    """A basis (..., n_a, n_a - k) of the motor torques that move nothing: Q^T tau = 0, for one
    Q (n_a, k) or a stack."""
    vt = np.linalg.svd(np.swapaxes(Q, -1, -2))[2]
    return np.swapaxes(vt[..., Q.shape[-1]:, :], -1, -2)
