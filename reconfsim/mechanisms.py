"""A closed-chain mechanism: any 1-DOF-joint model + loop closures + force elements, as a system
for :func:`reconfsim.simulate.simulate` (the ``ClosedLoop`` duck interface).

State x = [q (nv), q' (nv)] in Pinocchio's joint order, plus the time t [s] as a last component
when a force element depends on time (``simulate`` calls ``rhs(x)`` without t; the clock state
has t' = 1 and is left alone by the projection).

The dynamics are the projection method, Eqs. (7), (9), (10), with the closures stacked:
M_C q'' = P (tau - V) - M A^+ (A' q'), M_C = M + P M - (P M)^T, P = I - A^+ A, where A^+ and P
come from a rank-revealing SVD of A (m x nv): singular values at or below
``RANK_RTOL * sigma_max`` count as zero. So redundant closures (a parallelogram closed twice,
Bricard's linkage, a four-bar at its singular position) are handled, not refused; the numerical
rank is reported per sample. The multipliers are the minimum-norm ones,
lambda = (A^+)^T (M q'' + V - tau): M q'' + V = tau + A^T lambda, lambda the generalized
constraint force along the closure rows [N, N m] (unique when A has full row rank).
Drift compensation (Eqs. 15-19): Gauss-Newton with the same truncated pseudo-inverse of the exact
residual Jacobian, converged in q (not only in g), then the velocity's projection on null(A); both
M-orthogonal (least kinetic-energy change), where the paper's Eq. (19) is Euclidean.

Through singular positions (a rank that drops at isolated configurations, e.g. the collinear
passages of a four-bar), the motion continues on the branch its velocity is tangent to (another
branch would need an impulse), without stalling. Four things make it so, each measured on the
N-four-bar (tests/test_singular_passage.py):

- Gauss-Newton stops on its step |dq|, not on |g| alone: near a singular position
  |g| ~ sigma_min d for a distance d off the branch, so |g| < 1e-12 left d ~ 1e-6 there, and the
  dynamics, which keep g's level set, followed that level set onto the other branch.
- The soft band (:data:`SOFT_RTOL`): along a direction of A whose singular value is in it, the
  velocity projection and the normal acceleration -A^+ A' q' do not act (they are ill-determined
  by q at round-off there); the velocity keeps its component along it.
- The projections are M-orthogonal (:func:`tangent_projector`): a Euclidean one changes the
  kinetic energy at first order in what it removes, 2.5e-8 J per passage of a four-bar.
- The error-controlled stepper measures its error on the tangent space (:meth:`tangent_part`):
  normal to it the equations are ill-conditioned near a singular position (the level set's
  sensitivity grows as 1/sigma_min), and the projections remove that part anyway; measuring it
  made the steps shrink geometrically into every passage.

Outside the band the dynamics are Eq. (9) exactly, by Cholesky factors (no SVD) where a cheap
rigorous bound shows the band is far (:func:`gram_factor`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin
from numba import njit

from .closures import Closure, ClosureSet
from .constraint import PROJECTION_MAX_ITER, PROJECTION_TOL
from .errors import ReconfsimError, SingularConfigurationError
from .forces import ForceSet, JointTorque, Spring

# Rank-revealing threshold, relative to the largest singular value of A. A redundant closure's
# extra singular values sit at round-off (measured <= 1e-15 sigma_max on the double
# parallelogram of tests/test_mechanisms.py); the same 1e-8 as the controller's pinv rcond keeps
# A^+ within 1e8 of sigma_max^-1 where a closure is merely close to singular.
RANK_RTOL = 1e-8
# The soft band, relative to sigma_max: a direction of A whose singular value is below
# 2 SOFT_RTOL sigma_max is not trusted to carry the velocity projection or the normal
# acceleration, and below SOFT_RTOL sigma_max it carries neither (a C2 blend between). Near an
# isolated singular position sigma_min ~ k |distance to it|, and the singular vector of sigma_min
# depends on q with a gain ~ 1/sigma_min^2: q known to round-off (~eps / sigma_min after
# Gauss-Newton) fixes that direction to ~eps / sigma_min^2, 5e-7 of a velocity at 2e-5 sigma_max.
# Closer in, projecting the velocity on it tilts the motion, and -A^+ A' q' along it is a noisy
# numerator over sigma_min. 1e-5 keeps clear of closure sets that are merely badly scaled
# everywhere (Talos' four closures of tests/test_closures.py: sigma_min ~ 8e-5 sigma_max at
# regular configurations; Andrews' stays above 0.19).
SOFT_RTOL = 1e-5
# A Gauss-Newton step that shrinks by less than this factor has reached the round-off floor
# (its steps then hover at ~eps |x| / sigma_min; Newton contracts quadratically, and by 1/2 per
# step where g is quadratic at a singular position).
ROUNDOFF_CONTRACTION = 0.9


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
    raise np.linalg.LinAlgError("the SVD of the closures' Jacobian did not converge")


@njit(cache=True)
def closure_basis(A, rtol, soft):
    """The SVD of A cut at its numerical rank, with the soft band's weights.

    Returns:
        (V_r (nv x rank), U_r^T (rank x m), sigma_r (rank,), w (rank,), N (nv x (nv - rank)),
        rank, all singular values (min(m, nv),)). N is an orthonormal basis of null(A), so
        P = N N^T = I - A^+ A (Eq. 7) for any rank, with A^+ = V_r sigma_r^-1 U_r^T. w_i is 1
        for sigma_i >= 2 soft sigma_max, 0 for sigma_i <= soft sigma_max and the C2 quintic
        step between (see :data:`SOFT_RTOL`).
    """
    nv = A.shape[1]
    if A.shape[0] == 0:
        return (np.zeros((nv, 0)), np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.eye(nv), 0,
                np.zeros(0))
    U, s, Vt = robust_svd(A)
    rank = 0
    if s[0] > 0:
        for sigma in s:
            if sigma > rtol * s[0]:
                rank += 1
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
def lower_solve(L, B):
    """X with L X = B, L lower triangular (n x n), B (n x k): forward substitution (scalar loops:
    at n ~ 80 they beat a BLAS call per row)."""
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
def lower_solve_vector(L, b):
    """x with L x = b (L lower triangular), b (n,): forward substitution."""
    n = b.shape[0]
    x = b.copy()
    for i in range(n):
        acc = x[i]
        for j in range(i):
            acc -= L[i, j] * x[j]
        x[i] = acc / L[i, i]
    return x


@njit(cache=True)
def upper_solve(L, b):
    """x with L^T x = b (L lower triangular), b (n,): back substitution, L read by rows."""
    n = b.shape[0]
    x = b.copy()
    for i in range(n - 1, -1, -1):
        x[i] /= L[i, i]
        xi = x[i]
        for j in range(i):
            x[j] -= L[i, j] * xi
    return x


@njit(cache=True)
def gram_factor(B, soft):
    """(C, ok): C the lower Cholesky factor of B B^T, and ok = True when B certainly has full row
    rank with no singular value inside the soft band (sigma_min >= 2 soft sigma_max).

    The test is cheap and rigorous: sigma_min^2 >= 1 / trace((B B^T)^-1) = 1 / |C^-1|_F^2 and
    sigma_max^2 <= trace(B B^T), so no SVD is needed away from singular positions (the bounds
    are loose by up to a factor m in sigma: the SVD path takes over a little early).
    """
    m = B.shape[0]
    C = np.zeros((m, m))
    if m == 0:
        return C, True
    G = B @ B.T
    for j in range(m):
        d = G[j, j]
        for k in range(j):
            d -= C[j, k] * C[j, k]
        if not d > 0.0:
            return C, False
        cjj = math.sqrt(d)
        C[j, j] = cjj
        for i in range(j + 1, m):
            acc = G[i, j]
            for k in range(j):
                acc -= C[i, k] * C[j, k]
            C[i, j] = acc / cjj
    Cinv = lower_solve(C, np.eye(m))
    return C, 1.0 / np.sum(Cinv * Cinv) >= (2.0 * soft) ** 2 * np.trace(G)


@njit(cache=True)
def gram_solve(C, b):
    """x with C C^T x = b, b (m,)."""
    return upper_solve(C, lower_solve_vector(C, b))


@njit(cache=True)
def cholesky_solve(C, B):
    """X with C C^T X = B, B (m x k)."""
    Y = lower_solve(C, B)
    n, k = Y.shape
    X = np.empty((n, k))
    for c in range(k):
        X[:, c] = upper_solve(C, np.ascontiguousarray(Y[:, c]))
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
def projected_dynamics(M, V, tau, A, gamma, rtol, soft):
    """(q'', lambda, rank) of Eqs. (9)-(10) with a rank-revealing A^+ (see the module docstring).

    Away from singular positions (:func:`gram_factor`) A^+ = A^T (A A^T)^-1 by Cholesky, which is
    Eq. (9) exactly. Otherwise A's SVD decides the rank and the soft band: the normal acceleration
    (I - P) q'' = -A^+ A' q' is taken with the band's weights (:data:`SOFT_RTOL`): along a
    direction inside the band q'' is not pushed, so the velocity keeps its component there.

    Args:
        M: inertia (nv x nv, its upper triangle is read); V: C(q, q') q' + G(q) (nv,);
        tau: generalized forces (nv,); A: stacked closure Jacobian (m x nv); gamma: A' q' (m,).
        rtol: the rank threshold relative to sigma_max (:data:`RANK_RTOL`).
        soft: the soft band relative to sigma_max (:data:`SOFT_RTOL`).
    """
    M = symmetric(M)
    f = tau - V
    C, ok = gram_factor(A, soft)
    if ok:
        AtT = np.ascontiguousarray(A.T)
        P = np.eye(A.shape[1]) - AtT @ cholesky_solve(C, A)
        normal = AtT @ gram_solve(C, gamma)  # A^+ A' q'
        rank = A.shape[0]
    else:
        Vr, UrT, s, w, N, rank, _ = closure_basis(A, rtol, soft)
        P = N @ N.T
        normal = Vr @ ((w / s) * (UrT @ gamma))
    PM = P @ M
    M_C = M + PM - PM.T
    qdd = np.linalg.solve(M_C, P @ f - M @ normal)
    r = M @ qdd - f  # = A^T lambda
    if ok:
        lam = gram_solve(C, A @ r)
    else:
        lam = UrT.T @ ((Vr.T @ r) / s)  # the minimum-norm lambda
    return qdd, lam, rank


@njit(cache=True)
def mass_qr(M, A):
    """(L, Q, R): M = L L^T (Cholesky) and the reduced QR of (A L^-T)^T = Q R, for the
    M-orthogonal projections away from singular positions (no squared condition number)."""
    L = np.linalg.cholesky(M)
    Q, R = np.linalg.qr(lower_solve(L, np.ascontiguousarray(A.T)))
    return L, np.ascontiguousarray(Q), np.ascontiguousarray(R)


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
def tangent_projector(M, A, rtol, soft):
    """(Pi (nv x nv), rank): the M-orthogonal projector on null(A), the soft band's directions
    kept.

    Pi v = argmin |u - v|_M subject to V_r^T u = (1 - w) V_r^T v (A = U S V^T, w the band's
    weights; 1 away from singular positions, where Pi = I - M^-1 A^T (A M^-1 A^T)^-1 A). What
    a projection removes costs its kinetic energy, so an M-orthogonal one changes K only at
    second order in the removed part (the mass-orthogonal projections of Bayo and Ledesma,
    Nonlinear Dynamics 9, 1996, which the benchmark's authors use); the Euclidean q' <- P q' of
    Eq. (19) changes it at first order, through M's coupling of normal and tangent: 2.5e-8 J at
    each collinear passage of a four-bar, which the crank's slow passage over the top turned
    into 1e-6 rad of phase per turn.
    """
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
def gauss_newton_step(M, G, g, rtol, soft, mass):
    """dq with G dq = g, the truncated pseudo-inverse's solution (no soft band: q goes to the
    manifold): the least-M-norm one if ``mass`` (as the velocity's projection, so that the part
    of an integration error the two projections remove is one and the same), else the
    least-squares one. By QR or Cholesky away from singular positions, by SVD near them."""
    C, ok = gram_factor(G, soft)
    if not mass:
        if ok:
            return np.ascontiguousarray(G.T) @ gram_solve(C, g)
        Vr, UrT, s, _, _, _, _ = closure_basis(G, rtol, soft)
        return Vr @ ((UrT @ g) / s)
    M = symmetric(M)
    if ok:
        L, Q, R = mass_qr(M, G)
        return upper_solve(L, Q @ lower_solve_vector(np.ascontiguousarray(R.T), g))
    Vr, UrT, s, _, N, _, _ = closure_basis(G, rtol, soft)
    c = Vr @ ((UrT @ g) / s)  # the least-squares step; then its M-orthogonal shift along N
    MN = M @ N
    return c - N @ np.linalg.solve(N.T @ MN, np.ascontiguousarray(MN.T) @ c)


@dataclass(frozen=True)
class Mechanism:
    """What a mechanism is made of (names, not ids).

    Attributes:
        model: its Pinocchio model (gravity set); every joint 1-DOF (nq = nv).
        closures, springs, torques: the declared elements.
        source: named in error messages.
    """

    model: pin.Model
    closures: tuple[Closure, ...] = ()
    springs: tuple[Spring, ...] = ()
    torques: tuple[JointTorque, ...] = ()
    source: str = "mechanism"


class MechanismSystem:
    """x' = f(x) of a mechanism; ``rhs``, ``project``, ``warm_up``, ``sigma_min``,
    ``evaluations`` and ``nx`` as :class:`reconfsim.simulate.ClosedLoop`.

    Args:
        mechanism: the model and its elements. Its model is copied (closures may add frames).
    """

    def __init__(self, mechanism: Mechanism):
        model = pin.Model(mechanism.model)
        if model.nq != model.nv:
            raise ReconfsimError.at(mechanism.source, "model", "every joint must be 1-DOF "
                                    "(revolute or prismatic, not continuous or floating)")
        self.mechanism = mechanism
        self.closures = ClosureSet(model, mechanism.closures, mechanism.source)
        self.forces = ForceSet(model, mechanism.springs, mechanism.torques, mechanism.source)
        self.model = model
        self.data = model.createData()
        self.nq = self.nv = model.nv
        self.m = self.closures.m
        self.clock = self.forces.time_dependent
        self.nx = 2 * self.nv + (1 if self.clock else 0)
        self.A = np.zeros((self.m, self.nv))  # the stacked A of the last evaluate
        self._gamma = np.zeros(self.m)
        self._tau = np.zeros(self.nv)
        self.evaluations = 0

    # --- dynamics -----------------------------------------------------------------------------
    def time(self, x: np.ndarray) -> float:
        """t [s] carried in x (0 without a time-dependent force)."""
        return float(x[-1]) if self.clock else 0.0

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray):
        """(q'' (nv,), lambda (m,), rank, tau (nv,)) at (t, q, q'): one Pinocchio pass, then
        :func:`projected_dynamics`. Leaves ``data`` at (q, q') with M and the frame poses."""
        model, data, cs = self.model, self.data, self.closures
        pin.computeAllTerms(model, data, q, v)
        cs.update_placements(data)
        cs.velocity_terms(data, v, self.A, self._gamma)
        tau = self.forces.generalized(data, t, v, self._tau)
        qdd, lam, rank = projected_dynamics(data.M, data.nle, tau, self.A, self._gamma,
                                            RANK_RTOL, SOFT_RTOL)
        return qdd, lam, rank, tau

    def rhs(self, x: np.ndarray) -> np.ndarray:
        """x' = [q', q'' (Eq. 9), (1)]."""
        self.evaluations += 1
        nv = self.nv
        v = x[nv:2 * nv]
        qdd = self.evaluate(self.time(x), x[:nv], v)[0]
        out = np.empty(self.nx)
        out[:nv] = v
        out[nv:2 * nv] = qdd
        if self.clock:
            out[-1] = 1.0
        return out

    # --- the manifold -------------------------------------------------------------------------
    def residual(self, q: np.ndarray) -> np.ndarray:
        """g(q) (m,) [m, rad]."""
        pin.forwardKinematics(self.model, self.data, q)
        self.closures.update_placements(self.data)
        return self.closures.residual_at(self.data)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m x nv) (= dg/dq on the manifold)."""
        pin.computeJointJacobians(self.model, self.data, q)
        self.closures.update_placements(self.data)
        A = np.zeros((self.m, self.nv))
        self.closures.velocity_terms(self.data, np.zeros(self.nv), A, np.zeros(self.m))
        return A

    def project_qv(self, q: np.ndarray, v: np.ndarray,
                   tol: float = PROJECTION_TOL) -> tuple[np.ndarray, np.ndarray, int]:
        """Drift compensation, Eqs. (15)-(19), rank-revealing: Gauss-Newton dq = -A^+ g on the
        exact residual Jacobian, then v <- P v (the soft band's directions kept,
        :func:`tangent_projector`). Returns (q, v, rank).

        Converged means |g| < tol [m, rad] and a Gauss-Newton step |dq| < tol [m, rad] (or one
        that no longer contracts: q is then at its round-off floor, ~eps / sigma_min). |g| alone
        does not bound the distance to the manifold near a singular position: there
        |g| ~ sigma_min d for a distance d along the soft direction (|g| < 1e-12 left d ~ 1e-6 at
        sigma_min ~ 1e-6), and the dynamics, which keep g's level set, followed it onto the
        other branch.
        """
        model, data, cs = self.model, self.data, self.closures
        q = q.copy()
        G = np.zeros((self.m, self.nv))
        previous, previous_norm, mass = math.inf, math.inf, True
        for it in range(PROJECTION_MAX_ITER + 1):
            pin.crba(model, data, q)  # first: it may overwrite the joint Jacobians
            pin.computeJointJacobians(model, data, q)
            cs.update_placements(data)
            g = cs.residual_at(data)
            cs.residual_jacobian_at(data, G)
            norm = math.sqrt(g @ g)
            if mass and tol <= norm and previous_norm <= norm:
                # far from the manifold an M-orthogonal Newton path can wander (light links
                # swing): from the last point, least-squares steps as Eqs. (15)-(18)
                mass = False
                q += dq
                continue
            dq = gauss_newton_step(data.M, G, g, RANK_RTOL, SOFT_RTOL, mass)
            step = math.sqrt(dq @ dq)
            if norm < tol and (step < tol or step > ROUNDOFF_CONTRACTION * previous
                               or it == PROJECTION_MAX_ITER):
                break
            if it == PROJECTION_MAX_ITER:
                raise SingularConfigurationError(
                    f"drift compensation did not converge: |g| = {norm:.3e}")
            q -= dq  # 1-DOF joints: q + dq is pin.integrate
            previous, previous_norm = step, norm
        else:  # the last iteration went back to least squares
            raise SingularConfigurationError(
                f"drift compensation did not converge: |g| = {norm:.3e}")
        # on the manifold G = A (Eq. 8); data.M is M(q)
        Pi, rank = tangent_projector(data.M, G, RANK_RTOL, SOFT_RTOL)
        return q, Pi @ v, rank

    def tangent_part(self, x: np.ndarray, K: np.ndarray) -> np.ndarray:
        """K (k x nx), rows of state derivatives at x, with their q' and q'' parts projected on
        the tangent space at x M-orthogonally (:func:`tangent_projector`; the clock untouched).

        The error-controlled stepper measures its error on this (:mod:`reconfsim.simulate`):
        what is normal to the manifold, the projections after the step remove, and near a
        singular position that part is ill-conditioned (the dynamics keep g's level set, whose
        normal sensitivity grows as 1/sigma_min): measuring it made the steps shrink
        geometrically into each collinear passage of a four-bar.
        """
        nv = self.nv
        q = x[:nv]
        pin.crba(self.model, self.data, q)
        Pi = tangent_projector(self.data.M, self.jacobian(q), RANK_RTOL, SOFT_RTOL)[0]
        out = K.copy()
        out[:, :nv] = K[:, :nv] @ Pi.T
        out[:, nv:2 * nv] = K[:, nv:2 * nv] @ Pi.T
        return out

    def project(self, x: np.ndarray) -> np.ndarray:
        """x with (q, q') moved onto the constraint manifold; the clock untouched."""
        if not math.isfinite(x @ x):
            raise SingularConfigurationError("the state became non-finite (NaN or inf)")
        nv = self.nv
        q, v, _ = self.project_qv(x[:nv], x[nv:2 * nv])
        out = x.copy()
        out[:nv], out[nv:2 * nv] = q, v
        return out

    def warm_up(self, x: np.ndarray) -> None:
        """Evaluate, project and measure once (numba loads or compiles its kernels here, not in
        the timed loop); resets ``evaluations``."""
        self.rhs(x)
        self.project(x)
        self.tangent_part(x, np.zeros((1, self.nx)))
        self.evaluations = 0

    def velocity_jacobian(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m x nv), possibly rank-deficient: its null space is the tangent space."""
        return self.jacobian(q)

    # The integration loop's other hooks (reconfsim.simulate): the mechanism carries its own
    # clock in x, so the stepper passes no t; no contact monitor.
    timed = False
    monitor = None

    def end_stops(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices into x, lower, upper): every joint's URDF range [m, rad]; a run that leaves
        one stops there (no end-stop impact is modelled), as the arm's passive joints do."""
        index = np.arange(self.nq, dtype=np.intp)
        return (index, self.model.lowerPositionLimit.copy(),
                self.model.upperPositionLimit.copy())

    def end_stop(self, x: np.ndarray, t: float):
        """The :class:`reconfsim.simulate.EndStopError` naming the joint of x past its range."""
        from .simulate import EndStopError

        index, lower, upper = self.end_stops()
        k = int(np.flatnonzero((x[index] < lower) | (x[index] > upper))[0])
        name, value = self.model.names[k + 1], float(x[k])
        limit = float(upper[k] if value > upper[k] else lower[k])
        return EndStopError(f"end stop: joint {name} = {value:.6g} passed its limit {limit:g} "
                            f"at t = {t:g} s; end-stop impacts are not modelled, so the run "
                            "stops here", {"joint": name, "value": value, "limit": limit,
                                           "t_s": t})

    def sigma_min(self, x: np.ndarray) -> tuple[float, float]:
        """(inf, inf): a mechanism has no active/passive split, and its rank drops are handled
        by the rank-revealing projector (reported per sample), so the loop's singularity check
        (:func:`reconfsim.simulate.check_regular`) never stops it."""
        return math.inf, math.inf

    # --- energy ---------------------------------------------------------------------------
    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """K = 1/2 q'^T M q' [J], Eq. (20)."""
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravity's and the springs' potential energy [J] at q."""
        U = float(pin.computePotentialEnergy(self.model, self.data, q))
        pin.forwardKinematics(self.model, self.data, q)
        return U + self.forces.spring_energy(self.data)


def initial_state(system: MechanismSystem, q0: Sequence[float], v0: Sequence[float],
                  source: str = "initial") -> np.ndarray:
    """x0 on the manifold: q0 projected by Gauss-Newton, v0 by P; t = 0 when clocked.

    Raises:
        ReconfsimError: q0 is too far from the manifold for Gauss-Newton.
    """
    try:
        q, v, _ = system.project_qv(np.asarray(q0, float), np.asarray(v0, float))
    except SingularConfigurationError as exc:
        raise ReconfsimError.at(source, "initial.q", f"cannot close the loops from here ({exc})"
                                ) from None
    x0 = np.concatenate((q, v, [0.0] if system.clock else []))
    return x0
