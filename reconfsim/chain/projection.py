"""The projection method's algebra, once: the projector (7), the closed-chain acceleration (9)-(10),
the Gauss-Newton correction (18) and the velocity projection (19), as numba kernels.

Each kernel takes ``rtol``: below 0, A has full row rank and A^+ = A^T (A A^T)^-1 by a Cholesky
factor (the arm's closures, kept regular by the singularity monitor); above 0, A^+ and the
null-space basis come from a rank-revealing SVD, singular values at or below rtol sigma_max
counting as zero (redundant closures, a mechanism at a singular position). Joint order is
Pinocchio's; A's rows are [m] and [rad], its columns per [m] or [rad].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.dense import (cholesky, cholesky_solve, gram, lu_solve, matmul, matvec, rank_revealing,
                          spd_solve_vector, tmatvec)


@njit(cache=True)
def projector_parts(A):
    """(X, P) with X = (A A^T)^-1 A, so that A^+ = X^T, and P = I - A^+ A, Eq. (7), for A of
    full row rank (else LinAlgError from the Cholesky)."""
    m, n = A.shape
    X = cholesky_solve(cholesky(gram(A)), A)
    P = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += A[k, i] * X[k, j]
            P[i, j] = -s
        P[i, i] += 1.0
    return X, P


def projector(A: np.ndarray) -> np.ndarray:
    """P = I - A^+ A, Eq. (7), with A^+ = A^T (A A^T)^-1 (A of full row rank)."""
    return projector_parts(np.ascontiguousarray(A, dtype=float))[1]


@njit(cache=True)
def closed_chain_acceleration(M, V, A, gamma, tau, rtol):
    """(q'' (nv,), lambda (m,), rank) of Eqs. (9)-(10).

    M_C q'' = P (tau - V) + C_C q',  M_C = M + P M - (P M)^T,  C_C q' = -M A^+ (A' q'),
    with P = I - A^+ A (7). lambda solves M q'' + V = tau + A^T lambda: the generalized
    constraint force along the closure rows [N, N m] (for the arm's dock, the wrench it exerts
    on the EE in the EE frame); with a rank-deficient A the minimum-norm one.

    Args:
        M: joint-space inertia (nv x nv) [kg, kg m, kg m^2].
        V: nonlinear effects C(q, v) v + G(q) (nv,) [N, N m].
        A: stacked closure Jacobian (m x nv); gamma: A' q' (m,) [m/s^2, rad/s^2].
        tau: generalized forces (nv,) [N, N m].
        rtol: < 0: A of full row rank (Cholesky); > 0: the rank threshold (SVD).
    """
    if rtol < 0:
        m, n = A.shape
        X = cholesky_solve(cholesky(gram(A)), A)  # A^+ = X^T
        # P M = M - A^T (X M), so with M symmetric M_C = M - A^T Y + Y^T A, Y = X M: the same
        # matrix as M + P M - (P M)^T without forming P
        Y = matmul(X, M)
        Z = np.zeros((n, n))  # A^T Y
        for k in range(m):
            for i in range(n):
                a = A[k, i]
                for j in range(n):
                    Z[i, j] += a * Y[k, j]
        M_C = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                M_C[i, j] = M[i, j] - Z[i, j] + Z[j, i]
        f = tau - V
        rhs = f - tmatvec(A, matvec(X, f)) - matvec(M, tmatvec(X, gamma))  # P f - M A^+ gamma
        qdd = lu_solve(M_C, rhs)
        return qdd, matvec(X, matvec(M, qdd) - f), m
    pinv, N, rank, _ = rank_revealing(A, rtol)
    P = N @ N.T
    PM = P @ M
    M_C = M + PM - PM.T
    qdd = np.linalg.solve(M_C, P @ (tau - V) - M @ (pinv @ gamma))
    return qdd, pinv.T @ (M @ qdd + V - tau), rank


@njit(cache=True)
def correction(G, g, rtol, damping):
    """The Gauss-Newton step dq with q <- q - dq, Eqs. (15)-(18): the minimum-norm solution of
    G dq = g (rtol < 0: G^T (G G^T)^-1 g; rtol > 0: the rank-revealing G^+ g), or with
    damping >= 0 the damped least squares G^T (G G^T + lambda I)^-1 g, lambda = |g|^2 + damping
    (Sugihara's error-dependent damping)."""
    if damping >= 0:
        H = G @ G.T
        lam = g @ g + damping
        for i in range(H.shape[0]):
            H[i, i] += lam
        return G.T @ np.linalg.solve(H, g)
    if rtol > 0:
        return rank_revealing(G, rtol)[0] @ g
    return G.T @ spd_solve_vector(G @ G.T, g)


@njit(cache=True)
def velocity_projection(A, v, rtol):
    """(P v, rank of A), Eq. (19): v moved onto null(A), the tangent space (rtol as in
    :func:`closed_chain_acceleration`; full-rank mode reports m)."""
    if rtol < 0:
        return v - A.T @ spd_solve_vector(A @ A.T, A @ v), A.shape[0]
    _, N, rank, _ = rank_revealing(A, rtol)
    return N @ (N.T @ v), rank
