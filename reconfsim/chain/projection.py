"""The projection method's algebra, once: the projector (7), the closed-chain acceleration (9)-(10),
the Gauss-Newton correction (18) and the velocity projection (19), as numba kernels.

Two modes. Closures of full row rank (the arm's, kept regular by the singularity monitor):
A^+ = A^T (A A^T)^-1 by a Cholesky factor, Euclidean projections as the paper's. Closures whose
rank drops (redundant closures, a mechanism at a singular position): the numerical rank from an
SVD, a soft band, M-orthogonal projections (the last section). Joint order is Pinocchio's; A's
rows are [m] and [rad], its columns per [m] or [rad].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..core.dense import (cholesky, cholesky_solve, cholesky_solve_vector, gram, lower_solve,
                          lu_solve, matmul, matvec, numerical_rank, rank_revealing, robust_svd,
                          symmetric, tmatvec, upper_solve_matrix)
from .rows import stack_jacobian, stack_residual, stack_residual_jacobian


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
def closed_chain_acceleration(M, V, A, gamma, tau):
    """(q'' (nv,), lambda (m,)) of Eqs. (9)-(10) for closures of full row rank.

    M_C q'' = P (tau - V) + C_C q',  M_C = M + P M - (P M)^T,  C_C q' = -M A^+ (A' q'),
    with P = I - A^+ A (7) and A^+ = A^T (A A^T)^-1. lambda solves M q'' + V = tau + A^T lambda:
    the generalized constraint force along the closure rows [N, N m] (for the arm's dock, the
    wrench it exerts on the EE in the EE frame).

    Args:
        M: joint-space inertia (nv x nv) [kg, kg m, kg m^2].
        V: nonlinear effects C(q, v) v + G(q) (nv,) [N, N m].
        A: stacked closure Jacobian (m x nv); gamma: A' q' (m,) [m/s^2, rad/s^2].
        tau: generalized forces (nv,) [N, N m].
    """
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
    return qdd, matvec(X, matvec(M, qdd) - f)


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
    return tmatvec(G, cholesky_solve_vector(cholesky(gram(G)), g))


@njit(cache=True)
def velocity_projection(A, v):
    """P v, Eq. (19): v moved onto null(A), the tangent space (A of full row rank):
    v - A^T (A A^T)^-1 A v."""
    w = cholesky_solve_vector(cholesky(gram(A)), matvec(A, v))
    return v - tmatvec(A, w)


# --- closures whose rank drops at isolated configurations (a mechanism's singular positions) ---
# The mechanism's mode: the numerical rank from an SVD, a soft band of directions A fixes only
# to round-off near a singular position, and M-orthogonal projections (tests/
# test_singular_passage.py measures each part on the N-four-bar, reconfsim/chain/mechanism.py
# says why each is needed).


@njit(cache=True)
def closure_basis(A, rtol, soft):
    """The SVD of A cut at its numerical rank, with the soft band's weights.

    Returns:
        (V_r (nv x rank), U_r^T (rank x m), sigma_r (rank,), w (rank,), N (nv x (nv - rank)),
        rank, all singular values (min(m, nv),)). N is an orthonormal basis of null(A), so
        P = N N^T = I - A^+ A (Eq. 7) for any rank, with A^+ = V_r sigma_r^-1 U_r^T. w_i is 1
        for sigma_i >= 2 soft sigma_max, 0 for sigma_i <= soft sigma_max and the C2 quintic
        step between.
    """
    nv = A.shape[1]
    if A.shape[0] == 0:
        return (np.zeros((nv, 0)), np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.eye(nv), 0,
                np.zeros(0))
    U, s, Vt = robust_svd(A)
    rank = numerical_rank(s, rtol)
    w = np.ones(rank)
    for i in range(rank):
        r = s[i] / (soft * s[0]) - 1.0
        if r <= 0.0:
            w[i] = 0.0
        elif r < 1.0:
            w[i] = r * r * r * (10.0 + r * (-15.0 + 6.0 * r))
    return (np.ascontiguousarray(Vt[:rank].T), np.ascontiguousarray(U[:, :rank].T),
            s[:rank].copy(), w, np.ascontiguousarray(Vt[rank:].T), rank, s)


@njit(cache=True)
def gram_factor(B, soft):
    """(C, ok): C the lower Cholesky factor of B B^T, and ok = True when B certainly has full row
    rank with no singular value inside the soft band (sigma_min >= 2 soft sigma_max).

    The test is cheap and rigorous: sigma_min^2 >= 1 / trace((B B^T)^-1) = 1 / |C^-1|_F^2 and
    sigma_max^2 <= trace(B B^T), so no SVD is needed away from singular positions (the bounds
    are loose by up to a factor m in sigma: the SVD path takes over a little early).
    """
    m = B.shape[0]
    if m == 0:
        return np.zeros((0, 0)), True
    G = gram(B)
    try:
        C = cholesky(G)
    except Exception:  # not positive definite: singular, the SVD path
        return np.zeros((m, m)), False
    Cinv = lower_solve(C, np.eye(m))
    return C, 1.0 / np.sum(Cinv * Cinv) >= (2.0 * soft) ** 2 * np.trace(G)


@njit(cache=True)
def soft_dynamics(M, V, tau, A, gamma, rtol, soft):
    """(q'', lambda, rank) of Eqs. (9)-(10) with a rank-revealing A^+ and the soft band.

    Away from singular positions (:func:`gram_factor`) A^+ = A^T (A A^T)^-1 by Cholesky, which is
    Eq. (9) exactly. Otherwise A's SVD decides the rank and the soft band: the normal acceleration
    (I - P) q'' = -A^+ A' q' is taken with the band's weights: along a direction inside the band
    q'' is not pushed, so the velocity keeps its component there.

    Args:
        M: inertia (nv x nv, its upper triangle is read); V: C(q, q') q' + G(q) (nv,);
        tau: generalized forces (nv,); A: stacked closure Jacobian (m x nv); gamma: A' q' (m,).
        rtol: the rank threshold relative to sigma_max; soft: the soft band relative to it.
    """
    M = symmetric(M)
    f = tau - V
    C, ok = gram_factor(A, soft)
    if ok:
        AtT = np.ascontiguousarray(A.T)
        P = np.eye(A.shape[1]) - AtT @ cholesky_solve(C, A)
        normal = AtT @ cholesky_solve_vector(C, gamma)  # A^+ A' q'
        rank = A.shape[0]
        Vr, UrT, s = np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0)
    else:
        Vr, UrT, s, w, N, rank, _ = closure_basis(A, rtol, soft)
        P = N @ N.T
        normal = Vr @ ((w / s) * (UrT @ gamma))
    PM = P @ M
    M_C = M + PM - PM.T
    qdd = np.linalg.solve(M_C, P @ f - M @ normal)
    r = M @ qdd - f  # = A^T lambda
    if ok:
        lam = cholesky_solve_vector(C, A @ r)
    else:
        lam = UrT.T @ ((Vr.T @ r) / s)  # the minimum-norm lambda
    return qdd, lam, rank


@njit(cache=True)
def mass_qr(M, A):
    """(L, Q, R): M = L L^T (Cholesky) and the reduced QR of (A L^-T)^T = Q R, for the
    M-orthogonal projections away from singular positions (no squared condition number)."""
    L = cholesky(M)
    Q, R = np.linalg.qr(lower_solve(L, np.ascontiguousarray(A.T)))
    return L, np.ascontiguousarray(Q), np.ascontiguousarray(R)


@njit(cache=True)
def tangent_projector(M, A, rtol, soft):
    """(Pi (nv x nv), rank): the M-orthogonal projector on null(A), the soft band's directions
    kept.

    Pi v = argmin |u - v|_M subject to V_r^T u = (1 - w) V_r^T v (A = U S V^T, w the band's
    weights; 1 away from singular positions, where Pi = I - M^-1 A^T (A M^-1 A^T)^-1 A). What
    a projection removes costs its kinetic energy, so an M-orthogonal one changes K only at
    second order in the removed part (the mass-orthogonal projections of Bayo and Ledesma,
    Nonlinear Dynamics 9, 1996); the Euclidean q' <- P q' of Eq. (19) changes it at first
    order, through M's coupling of normal and tangent: 2.5e-8 J at each collinear passage of a
    four-bar, which the crank's slow passage over the top turned into 1e-6 rad of phase per
    turn.
    """
    if A.shape[0] == 0:  # no closure: the tangent space is everything
        return np.eye(A.shape[1]), 0
    M = symmetric(M)
    C, ok = gram_factor(A, soft)
    if ok:
        L, Q, _ = mass_qr(M, A)
        LT = np.ascontiguousarray(L.T)
        return upper_solve_matrix(L, LT - Q @ (Q.T @ LT)), A.shape[0]
    Vr, _, _, w, N, rank, _ = closure_basis(A, rtol, soft)
    nv = A.shape[1]
    kept = (Vr * (1.0 - w)) @ np.ascontiguousarray(Vr.T)
    MN = M @ N
    Z = np.linalg.solve(N.T @ MN, np.ascontiguousarray(MN.T) @ (np.eye(nv) - kept))
    return kept + N @ Z, rank


@njit(cache=True)
def mass_correction(M, G, g, rtol, soft, mass):
    """The Gauss-Newton step dq with G dq = g, Eqs. (15)-(18), by the truncated pseudo-inverse
    (no soft band: q goes to the manifold): the least-M-norm solution if ``mass`` (as the
    velocity's projection, so that the part of an integration error the two projections remove
    is one and the same), else the least-squares one. By QR or Cholesky away from singular
    positions, by SVD near them."""
    if G.shape[0] == 0:  # no closure: nothing to correct
        return np.zeros(G.shape[1])
    C, ok = gram_factor(G, soft)
    if not mass:
        if ok:
            return np.ascontiguousarray(G.T) @ cholesky_solve_vector(C, g)
        Vr, UrT, s, _, _, _, _ = closure_basis(G, rtol, soft)
        return Vr @ ((UrT @ g) / s)
    M = symmetric(M)
    if ok:
        L, Q, R = mass_qr(M, G)
        y = lower_solve(np.ascontiguousarray(R.T), np.ascontiguousarray(g).reshape((-1, 1)))
        return upper_solve_matrix(L, np.ascontiguousarray(Q @ y))[:, 0]
    Vr, UrT, s, _, N, _, _ = closure_basis(G, rtol, soft)
    c = Vr @ ((UrT @ g) / s)  # the least-squares step; then its M-orthogonal shift along N
    MN = M @ N
    return c - N @ np.linalg.solve(N.T @ MN, np.ascontiguousarray(MN.T) @ c)


@njit(cache=True)
def gauss_newton_iteration(J, R, p, logs, jlogs, layout, ref_p, cols, rtol, damping, v, tol,
                           project):
    """One iteration of drift compensation, Eqs. (15)-(19), from the closures' gathered slots
    at q, in one dispatch: (|g|, dq, v'). dq is :func:`correction`'s step on the columns
    ``cols``; v' = P v (Eq. 19) when ``project`` and |g| < tol (the iteration has converged and
    q stays), else v: a plain solve never factors A, which may be singular where it converges.
    """
    kind, a, t, start, axes = layout
    g = stack_residual(p, logs, kind, a, t, ref_p, start, axes)
    norm = 0.0
    for i in range(g.shape[0]):
        norm += g[i] * g[i]
    norm = np.sqrt(norm)
    if norm < tol:
        if not project:
            return norm, np.zeros(cols.shape[0]), v
        A = stack_jacobian(J, R, p, kind, a, t, start, axes)
        return norm, np.zeros(cols.shape[0]), velocity_projection(A, v)
    G = stack_residual_jacobian(J, R, p, jlogs, kind, a, t, start, axes)
    Gc = np.empty((G.shape[0], cols.shape[0]))
    for i in range(G.shape[0]):
        for j in range(cols.shape[0]):
            Gc[i, j] = G[i, cols[j]]
    return norm, correction(Gc, g, rtol, damping), v
