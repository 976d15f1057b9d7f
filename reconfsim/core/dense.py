"""Small dense linear algebra for the numba kernels (matrices of size <= nv, about 10).

numba's ``np.linalg`` and ``@`` call LAPACK and BLAS, which for 6 x 10 or 10 x 10 operands cost
more in copies, checks and calls (about 1 us each) than in arithmetic; these loops do the same
algebra in place. Cholesky for the symmetric positive definite Gram matrices of the projection
method, Gaussian elimination with partial pivoting for the closed chain's M_C.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LinAlgError = np.linalg.LinAlgError  # raised from the kernels as numpy would


@njit(cache=True)
def matmul(A, B):
    """A B for A (n x k), B (k x m)."""
    n, k = A.shape
    m = B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for p in range(k):
            a = A[i, p]
            if a != 0.0:
                for j in range(m):
                    C[i, j] += a * B[p, j]
    return C


@njit(cache=True)
def matvec(A, x):
    """A x for A (n x k), x (k,)."""
    n, k = A.shape
    y = np.zeros(n)
    for i in range(n):
        s = 0.0
        for p in range(k):
            s += A[i, p] * x[p]
        y[i] = s
    return y


@njit(cache=True)
def tmatvec(A, x):
    """A^T x for A (n x k), x (n,)."""
    n, k = A.shape
    y = np.zeros(k)
    for i in range(n):
        xi = x[i]
        for p in range(k):
            y[p] += A[i, p] * xi
    return y


@njit(cache=True)
def gram(A):
    """A A^T (n x n) for A (n x k)."""
    n, k = A.shape
    G = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for p in range(k):
                s += A[i, p] * A[j, p]
            G[i, j] = s
            G[j, i] = s
    return G


@njit(cache=True)
def cholesky(G):
    """The lower Cholesky factor L of a symmetric positive definite G (L L^T = G).

    Raises:
        np.linalg.LinAlgError: G is not positive definite (e.g. A lost row rank).
    """
    n = G.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also NaN
            raise LinAlgError("Matrix is not positive definite.")
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = G[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L


@njit(cache=True)
def cholesky_solve(L, B):
    """X = (L L^T)^-1 B for B (n x k), in a copy of B."""
    n, k = B.shape
    X = B.copy()
    for c in range(k):
        for i in range(n):  # L y = b
            s = X[i, c]
            for j in range(i):
                s -= L[i, j] * X[j, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # L^T x = y
            s = X[i, c]
            for j in range(i + 1, n):
                s -= L[j, i] * X[j, c]
            X[i, c] = s / L[i, i]
    return X


@njit(cache=True)
def cholesky_solve_vector(L, b):
    """x = (L L^T)^-1 b for b (n,)."""
    n = b.shape[0]
    x = b.copy()
    for i in range(n):
        s = x[i]
        for j in range(i):
            s -= L[i, j] * x[j]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= L[j, i] * x[j]
        x[i] = s / L[i, i]
    return x


@njit(cache=True)
def spd_solve_vector(G, b):
    """x = G^-1 b for symmetric positive definite G (n x n) and b (n,)."""
    return cholesky_solve_vector(cholesky(G), b)


@njit(cache=True)
def lu_solve_matrix(A, B):
    """X = A^-1 B for B (n x k) by Gaussian elimination with partial pivoting (one
    elimination for every column; A and B are not modified).

    Raises:
        np.linalg.LinAlgError: A is singular (a zero pivot) or not finite.
    """
    n, k = B.shape
    U = A.copy()
    X = B.copy()
    for c in range(n):
        p, big = c, abs(U[c, c])
        for i in range(c + 1, n):
            if abs(U[i, c]) > big:
                p, big = i, abs(U[i, c])
        if not big > 0.0:
            raise LinAlgError("Matrix is singular.")
        if p != c:
            for j in range(c, n):
                U[c, j], U[p, j] = U[p, j], U[c, j]
            for j in range(k):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        d = U[c, c]
        for i in range(c + 1, n):
            f = U[i, c] / d
            if f != 0.0:
                for j in range(c + 1, n):
                    U[i, j] -= f * U[c, j]
                for j in range(k):
                    X[i, j] -= f * X[c, j]
    for i in range(n - 1, -1, -1):
        for j in range(k):
            s = X[i, j]
            for m in range(i + 1, n):
                s -= U[i, m] * X[m, j]
            X[i, j] = s / U[i, i]
    return X


@njit(cache=True)
def lu_solve(A, b):
    """x = A^-1 b for b (n,) (:func:`lu_solve_matrix` with one column).

    Raises:
        np.linalg.LinAlgError: A is singular (a zero pivot) or not finite.
    """
    return lu_solve_matrix(A, np.ascontiguousarray(b).reshape((b.shape[0], 1)))[:, 0]


@njit(cache=True)
def lower_solve(L, B):
    """X with L X = B, L lower triangular (n x n), B (n x k): forward substitution (scalar
    loops: at n ~ 80 they beat a BLAS call per row)."""
    n, k = B.shape
    X = B.copy()
    for i in range(n):
        for j in range(i):
            lij = L[i, j]
            if lij != 0.0:
                for c in range(k):
                    X[i, c] -= lij * X[j, c]
        d = L[i, i]
        for c in range(k):
            X[i, c] /= d
    return X


@njit(cache=True)
def upper_solve_matrix(L, B):
    """X with L^T X = B (L lower triangular), B (n x k): back substitution by rows."""
    n, k = B.shape
    X = B.copy()
    for i in range(n - 1, -1, -1):
        d = L[i, i]
        for c in range(k):
            X[i, c] /= d
        for j in range(i):
            lij = L[i, j]
            if lij != 0.0:
                for c in range(k):
                    X[j, c] -= lij * X[i, c]
    return X


@njit(cache=True)
def symmetric(M):
    """M from its upper triangle (what Pinocchio's CRBA fills)."""
    n = M.shape[0]
    S = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            S[i, j] = M[i, j]
            S[j, i] = M[i, j]
    return S


@njit(cache=True)
def robust_svd(A):
    """(U, s, V^T) of A: LAPACK's divide-and-conquer SVD (numba's) does not always converge
    (it failed once on a02 under Radau's finite-difference Jacobian, whose columns perturb a
    state near a passage, where 40 singular values are small together); the SVD of A^T takes
    another path.

    Raises:
        np.linalg.LinAlgError: neither converged.
    """
    try:
        U, s, Vt = np.linalg.svd(A)
        return np.ascontiguousarray(U), s, np.ascontiguousarray(Vt)
    except Exception:  # numba: a ValueError, "Internal algorithm failed to converge"
        pass
    try:
        U2, s, Vt2 = np.linalg.svd(np.ascontiguousarray(A.T))
        return np.ascontiguousarray(Vt2.T), s, np.ascontiguousarray(U2.T)
    except Exception:
        pass
    raise LinAlgError("the SVD of the closures' Jacobian did not converge")


@njit(cache=True)
def numerical_rank(s, rtol):
    """How many singular values s (descending) are above ``rtol * s[0]``."""
    rank = 0
    if s.shape[0] and s[0] > 0:
        for sigma in s:
            if sigma > rtol * s[0]:
                rank += 1
    return rank


@njit(cache=True)
def rank_revealing(A, rtol):
    """(A^+ (nv x m), N (nv x (nv - rank)), rank, singular values (min(m, nv),)) of A by SVD:
    singular values at or below ``rtol * sigma_max`` count as zero.

    N is an orthonormal basis of null(A), so P = N N^T = I - A^+ A (Eq. 7) for any rank.
    """
    nv = A.shape[1]
    if A.shape[0] == 0:
        return np.zeros((nv, 0)), np.eye(nv), 0, np.zeros(0)
    U, s, Vt = robust_svd(A)
    rank = numerical_rank(s, rtol)
    pinv = (Vt[:rank].T / s[:rank]) @ np.ascontiguousarray(U[:, :rank].T)
    return pinv, np.ascontiguousarray(Vt[rank:].T), rank, s
