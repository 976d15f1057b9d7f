"""Small dense solves for the numba kernels (matrices of size <= nv, about 10).

numba's ``np.linalg.solve`` copies, checks and pivots; for the symmetric positive definite Gram
matrices of the projection method a Cholesky factor (LAPACK ``potrf`` through numba) and two
triangular sweeps are a third of its cost.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def spd_solve(G, B):
    """X = G^-1 B for symmetric positive definite G (n x n) and B (n x k).

    Raises:
        np.linalg.LinAlgError: G is not positive definite (e.g. A lost row rank).
    """
    L = np.linalg.cholesky(G)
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
def spd_solve_vector(G, b):
    """x = G^-1 b for symmetric positive definite G (n x n) and b (n,)."""
    return np.ascontiguousarray(spd_solve(G, b.copy().reshape((b.shape[0], 1)))[:, 0])


@njit(cache=True)
def rank_revealing(A, rtol):
    """(A^+ (nv x m), N (nv x (nv - rank)), rank, singular values (min(m, nv),)) of A by SVD:
    singular values at or below ``rtol * sigma_max`` count as zero.

    N is an orthonormal basis of null(A), so P = N N^T = I - A^+ A (Eq. 7) for any rank.
    """
    nv = A.shape[1]
    if A.shape[0] == 0:
        return np.zeros((nv, 0)), np.eye(nv), 0, np.zeros(0)
    U, s, Vt = np.linalg.svd(A)
    rank = 0
    if s[0] > 0:
        for sigma in s:
            if sigma > rtol * s[0]:
                rank += 1
    pinv = (Vt[:rank].T / s[:rank]) @ np.ascontiguousarray(U[:, :rank].T)
    return pinv, np.ascontiguousarray(Vt[rank:].T), rank, s
