"""Local minimisation of a spectral radius over an affine family (small closed loops).

``A(theta) = A_0 + sum_p theta_p A_p``; the objective is the largest modulus of the
eigenvalues of ``A(theta)`` other than a fixed set (the persistent modes, which no
parameter moves). It is nonsmooth where eigenvalues tie, which is where its minimisers
are (seven ties at the optimum of the paper's network), so quasi-Newton and simplex
methods stall there. :func:`minimize_radius` runs sequential linear programming on the
near-extreme eigenvalues, those with moduli in a band below the radius (the same
scheme as :func:`phasesync._descent.local_descent`):

* the modulus of a simple eigenvalue ``lambda`` with right and left eigenvectors ``x``,
  ``y`` has gradient ``d|lambda|/d theta_p = Re(conj(lambda) y* A_p x / (|lambda| y* x))``;
* the LP minimises ``t + l1 |dtheta|_1 / max|theta_0|`` subject to ``|lambda_k| + g_k .
  dtheta <= t`` for the eigenvalues within reach of the maximum and a trust region
  ``|dtheta|_inf <= delta`` (the small price of a step keeps the directions the model
  does not see at rest: :data:`L1_WEIGHT`);
* a step is accepted only when the recomputed radius decreases and ``feasible(theta)``
  (the theorem's phase condition, recomputed) holds, so every iterate is a valid design.
"""

from __future__ import annotations

import time

import highspy
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from ._linalg import eig_left_right, eigvals, match_poles

__all__ = ["minimize_radius", "AffineFamily"]

#: Fractions of an infeasible LP step tried before the trust region shrinks (the
#: linearised phase condition overshoots its boundary; on the paper's network 181 of
#: 564 steps were rejected so, and backing off took 321 steps to a lower radius).
BACKTRACK = (0.5, 0.25)
#: Price of a step in the LP, per unit of ``|dtheta|_1 / max|theta|``, in units of the
#: radius. Without it the LP's solution sits at a corner of the trust region whenever
#: fewer moduli tie than there are parameters, its free components arbitrary: on the
#: paper's network SLP then crawled 960 steps to r = 0.985756; priced at 1e-4 it
#: reaches 0.985184 in 286. Divided by 10 (to ``L1_FLOOR``) when no step pays.
L1_WEIGHT = 1e-4
L1_FLOOR = 1e-8
#: Stop when ``WINDOW`` accepted steps improved ``1 - radius`` by less than ``PROGRESS``.
PROGRESS = 1e-3
WINDOW = 50


def _radius_only(A: NDArray, poles: list[complex]) -> float:
    """The objective without eigenvectors."""
    lam = eigvals(A)
    keep, _ = match_poles(lam, poles)
    return float(np.abs(lam[keep]).max()) if keep.any() else 0.0


class _StepLP:
    """The SLP step's LP, ``min c.x`` s.t. ``A x <= b``, ``lower <= x <= upper``, on one
    HiGHS instance (highspy, presolve off): the same solver as ``scipy.optimize.linprog(
    method="highs")`` without its input checks, 0.36 ms per LP against 1.5 ms at the
    paper's 20 parameters (335 LPs per polish of its network)."""

    def __init__(self):
        self.h = highspy.Highs()
        self.h.setOptionValue("output_flag", False)
        self.h.setOptionValue("presolve", "off")

    def solve(self, c: NDArray, A: NDArray, b: NDArray, lower: NDArray,
              upper: NDArray) -> NDArray | None:
        """The optimal ``x``, or ``None`` when HiGHS reports anything but optimal."""
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = c.size, b.size
        lp.col_cost_, lp.col_lower_, lp.col_upper_ = c, lower, upper
        lp.row_lower_, lp.row_upper_ = np.full(b.size, -highspy.kHighsInf), b
        # the dense A column by column, zeros included (HiGHS drops entries below its
        # small_matrix_value as it would from a sparse matrix): scipy's csc conversion
        # cost as much as the LP
        rows, cols = A.shape
        mat = lp.a_matrix_
        mat.format_ = highspy.MatrixFormat.kColwise
        mat.num_col_, mat.num_row_ = cols, rows
        mat.start_ = np.arange(0, rows * cols + 1, rows, dtype=np.int32)
        mat.index_ = np.tile(np.arange(rows, dtype=np.int32), cols)
        mat.value_ = np.asarray(A, dtype=float).ravel(order="F")
        self.h.passModel(lp)
        self.h.run()
        if self.h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        return np.array(self.h.getSolution().col_value)


def _joined(parts: list, dtype) -> NDArray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


class AffineFamily:
    """``A(theta) = A_0 + sum_p theta_p A_p`` with the ``A_p`` held by their nonzero
    entries (a closed loop's parameter touches about 1 % of it: at 350 states and 20
    parameters the dense ``tensordot`` took 10 ms per matrix)."""

    def __init__(self, A0: NDArray, basis: list):
        self.A0 = np.asarray(A0)
        self.n = self.A0.shape[0]
        # each A_p by its nonzero entries (dense or scipy.sparse: a stack of dense A_p was
        # 400 x 200 x 200 for a 20-agent tree, 600 MB peak)
        ps_, is_, js_, vs_ = [], [], [], []
        for k, Ap in enumerate(basis):
            C = sp.coo_matrix(Ap)
            keep = C.data != 0
            is_.append(C.row[keep])
            js_.append(C.col[keep])
            vs_.append(C.data[keep])
            ps_.append(np.full(int(keep.sum()), k))
        self.p, self.i, self.j = (_joined(ps_, np.intp), _joined(is_, np.intp),
                                  _joined(js_, np.intp))
        self.vals = _joined(vs_, float)
        self.d = len(basis)
        self.flat = sp.csr_matrix((self.vals, (self.i * self.n + self.j, self.p)),
                                  shape=(self.n * self.n, self.d))
        self.stack = sp.csr_matrix((self.vals, (self.p * self.n + self.i, self.j)),
                                   shape=(self.d * self.n, self.n))  # [A_1; ...; A_d]
        # the diagonal blocks that no parameter couples (a network's components): the
        # spectrum is the union of theirs, at a fraction of the cost (the paper's
        # network, 70 states in blocks of 42, 14 and 14: 4.3x fewer flops per step)
        pattern = sp.coo_matrix(self.A0 != 0) + sp.coo_matrix(
            (np.ones(self.i.size), (self.i, self.j)), shape=(self.n, self.n))
        _, label = connected_components(pattern, directed=True, connection="weak")
        self.blocks = [np.flatnonzero(label == b) for b in range(int(label.max()) + 1)]

    def matrix(self, theta: NDArray) -> NDArray:
        """``A(theta)``, dense."""
        A = self.A0.astype(np.result_type(self.A0, self.vals, theta), copy=True)
        A += (self.flat @ theta).reshape(self.n, self.n)
        return A

    def spectrum(self, theta: NDArray, poles: list[complex]):
        """Eigenvalues, right and left eigenvectors of ``A(theta)``, block by block, with
        the persistent ones (``poles``, matched among all) removed."""
        A = self.matrix(theta)
        if len(self.blocks) == 1:
            lam, vl, vr = eig_left_right(A)
        else:
            lam = np.zeros(self.n, complex)
            vl, vr = np.zeros((self.n, self.n), complex), np.zeros((self.n, self.n), complex)
            for idx in self.blocks:
                lam[idx], vl[np.ix_(idx, idx)], vr[np.ix_(idx, idx)] = eig_left_right(
                    A[np.ix_(idx, idx)])
        keep, _ = match_poles(lam, poles)
        return lam[keep], vl[:, keep], vr[:, keep]

    def sandwich(self, Y: NDArray, X: NDArray) -> NDArray:
        """``(d, k)`` array of ``Y[:, k]^* A_p X[:, k]``."""
        AX = (self.stack @ X).reshape(self.d, self.n, X.shape[1])
        return np.einsum("ik,pik->pk", Y.conj(), AX)


def minimize_radius(A0: NDArray, basis: list, theta0: NDArray, poles: list[complex],
                    feasible, max_iter: int = 200, budget_s: float = 3.0, cap: int = 40,
                    constraints=None, progress: float = PROGRESS, window: int = WINDOW,
                    l1: float = L1_WEIGHT):
    """SLP on the spectral radius of ``A0 + sum theta_p basis[p]`` (module notes).

    Parameters
    ----------
    A0 : (N, N) ndarray
    basis : list of (N, N) ndarrays or scipy.sparse matrices
    theta0 : (d,) ndarray
        A feasible start.
    poles : list of complex
        Eigenvalues to leave out (each removed once, nearest first).
    feasible : callable
        ``theta -> bool``; only feasible steps are accepted.
    constraints : callable, optional
        ``theta -> (values, gradients, bounds)``: linearised constraints
        ``values + gradients @ dtheta <= bounds`` added to each LP (the phase condition,
        so that steps along the boundary of the feasible set are proposed).
    budget_s : float
        Wall-clock budget.
    progress, window : float, int
        Stop when ``window`` accepted steps moved ``1 - radius`` (the settling rate)
        by less than the fraction ``progress``: SLP crawls along a valley where fewer
        eigenvalues tie than there are parameters (a 10-agent network spent 10 s on its
        last 0.9 % of ``1 - radius``).
    l1 : float
        Price of a step, ``l1 |dtheta|_1 / max|theta_0|`` added to the LP's objective
        (:data:`L1_WEIGHT`; 0 for plain SLP).

    Returns
    -------
    theta : (d,) ndarray
    radius : float
    iterations : int
    """
    t_start = time.perf_counter()
    fam = AffineFamily(A0, basis)
    theta = np.asarray(theta0, dtype=float).copy()
    scale = max(float(np.abs(theta).max()), 1e-300)

    def evaluate(th):
        return fam.spectrum(th, poles)

    lam, vl, vr = evaluate(theta)
    r = float(np.abs(lam).max()) if lam.size else 0.0
    gaps = [1.0 - r]  # after each accepted step
    lp = _StepLP()
    delta = 0.05
    it = 0
    while it < max_iter and time.perf_counter() - t_start < budget_s and delta > 1e-10:
        it += 1
        mod = np.abs(lam)
        # the moduli within reach of the maximum; |lambda| has no gradient at 0 (a radius
        # of 0 is the least there is: a single agent has no disagreement dynamics)
        near = np.flatnonzero((mod >= r - 0.2 * max(1 - r, 1e-6) - 1e-12) & (mod > 0))
        if near.size == 0:
            break
        near = near[np.argsort(-mod[near])][:cap]
        den = np.einsum("ik,ik->k", vl[:, near].conj(), vr[:, near])
        yAx = fam.sandwich(vl[:, near], vr[:, near])  # y* A_p x: (d, k)
        g = (np.conj(lam[near])[None, :] * yAx / (den[None, :] * mod[near][None, :])).real.T
        d = theta.size
        # the step dtheta = u - v (u, v >= 0) costs l1 |dtheta|_1 / scale: the LP's
        # free directions (fewer moduli tie than there are parameters) then get no step
        c = np.concatenate([np.full(2 * d, l1 / scale), [1.0]])
        rows = [np.hstack([g, -g, -np.ones((near.size, 1))])]
        b_ub = -mod[near]
        if constraints is not None:
            cv, cg, cb = constraints(theta)
            if cv.size:
                rows.append(np.hstack([cg, -cg, np.zeros((cv.size, 1))]))
                b_ub = np.concatenate([b_ub, cb - cv])
        upper = np.append(np.full(2 * d, delta * scale), highspy.kHighsInf)
        lower = np.append(np.zeros(2 * d), -highspy.kHighsInf)
        x = lp.solve(c, np.vstack(rows), b_ub, lower, upper)
        if x is None:
            delta /= 4
            continue
        step = x[:d] - x[d:2 * d]
        predicted = r - float(x[-1])
        trial = theta + step
        if predicted <= 1e-14:
            if l1 > L1_FLOOR:  # the price of a step exceeds its decrease: lower it first
                l1 /= 10
            else:
                delta /= 4
            continue
        if not feasible(trial):
            # the linearised phase condition overshoots: back along the step (the LP's
            # direction still points downhill), the trust region following the length
            for f in BACKTRACK:
                if feasible(theta + f * step):
                    break
            else:
                delta /= 4
                continue
            trial, predicted, delta = theta + f * step, f * predicted, f * delta
        # one decomposition per trial: most trials are kept (eigenvalues alone first,
        # then the vectors of a kept one, cost 1.7x as much)
        lt, vlt, vrt = evaluate(trial)
        rt = float(np.abs(lt).max()) if lt.size else 0.0
        if rt >= r:
            delta /= 4
            continue
        actual = r - rt
        theta, lam, vl, vr, r = trial, lt, vlt, vrt, rt
        delta = min(2 * delta, 0.5) if actual > 0.5 * predicted else delta / 2
        gaps.append(1.0 - r)
        if len(gaps) > window and gaps[-1] < (1.0 + progress) * gaps[-1 - window]:
            break  # crawling: the distance to the unit circle moved < progress in window
    return theta, r, it
