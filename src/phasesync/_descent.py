"""Solver-free local descent on the measured phases: a warm start for the sector LMIs.

For strictly accretive ``B = H + jS`` the phases are ``arctan`` of the eigenvalues of
the pencil ``(S, H)`` (Lemma 2's congruence), so the minimax phase problem of
:mod:`phasesync._sector` reads, in tangents,

    minimize  f(x) = max_k max( lambda_max(S_k(x), H_k(x)), -lambda_min(S_k(x), H_k(x)) ).

Each branch is differentiable where its eigenvalue is simple: with ``v`` the
eigenvector normalised by ``v* H v = 1``, ``d lambda / d x_p = v*(S_p - lambda H_p) v``
(first-order perturbation of a definite pencil). :func:`local_descent` runs sequential
linear programming on the branches near the maximum, in a trust region, and accepts a
step only when the *exactly recomputed* ``f`` decreases, so it never leaves the
accretive region and every iterate is a valid (certified-by-measurement) upper bound.
It does not certify optimality; the SDP iteration of
:func:`phasesync._sector.minimize_sector` does that from the point found here, with
fewer solves and an active set chosen at a near-optimal point.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

from ._operators import BlockOperator
from ._phase import accretive_pencil

__all__ = ["accretive_point", "branches", "local_descent"]


def branches(op: BlockOperator, x: NDArray,
             pencils: list | None = None) -> tuple[NDArray, NDArray] | None:
    """Tangent branches ``(values, gradients)`` of every block at ``x``.

    Returns ``values`` of shape ``(2 sum_k r_k,)``: every pencil eigenvalue
    ``lambda_j`` and its negative, so that the maximum is ``tan max |Phi(B_k)|``, and
    ``gradients`` of shape ``(2 sum_k r_k, d)``; or ``None`` when some block is not
    strictly accretive at ``x``. All eigenvalues are kept, not only the extreme ones,
    so that eigenvalues that coalesce at the optimum (blocks larger than 2 x 2) each
    bring their own linear piece to the LP. The gradient of ``lambda`` with eigenvector
    ``v`` (``v* Re B v = 1``) is ``Re tr(W B(e_p))`` with ``W = (-j - lambda) v v*``:
    one batched operator adjoint (:meth:`BlockOperator.adjoint_each`). ``pencils``, the
    :func:`phasesync._phase.accretive_pencil` of each of ``op.blocks(x)`` where the caller
    has them already.
    """
    vals, grads = [], []
    if pencils is None:
        pencils = [accretive_pencil(B) for B in op.blocks(x)]
    for g, (mu, V) in enumerate(pencils):  # V: pencil eigenvectors with v* H v = 1
        if np.isnan(mu).any():
            return None
        N, r = mu.shape
        v = np.swapaxes(V, 1, 2).reshape(N * r, -1)  # one eigenvector per row
        lam = mu.reshape(-1)
        W = (-1j - lam)[:, None, None] * (v[:, :, None] * v.conj()[:, None, :])
        G = op.adjoint_each(g, W, np.repeat(np.arange(N), r))
        vals += [lam, -lam]
        grads += [G, -G]
    return np.concatenate(vals), np.concatenate(grads)


def _side_constraints(equalities, nonneg):
    """``(E, nonneg indices)`` with empty ones as ``None``."""
    E = None if equalities is None or not len(equalities) else np.asarray(equalities, float)
    nn = None if nonneg is None or not np.any(nonneg) else np.flatnonzero(nonneg)
    return E, nn


def _trust_lp(val, grad, x, delta, plane, E, nn, cap=400):
    """One LP step: minimise ``t`` s.t. ``val_b + grad_b . dx <= t`` on the branches near
    the maximum, ``plane . dx = 0``, ``E dx = 0``, ``|dx| <= delta ||x||_inf``, ``x + dx
    >= 0`` on ``nn``. Returns ``(dx, model value)`` or ``None``."""
    d = x.size
    f = float(val.max())
    scale = float(np.abs(x).max())
    reach = 2 * float(np.abs(grad).sum(axis=1).max()) * delta * scale
    near = np.flatnonzero(val >= f - reach)
    if near.size > cap:
        near = near[np.argsort(-val[near])[:cap]]
    c = np.zeros(d + 1)
    c[-1] = 1.0
    A_ub = np.hstack([grad[near], -np.ones((near.size, 1))])
    eq = [np.append(plane, 0.0)]
    if E is not None:
        eq.extend(np.hstack([E, np.zeros((len(E), 1))]))
    bounds = [(-delta * scale, delta * scale)] * d + [(None, None)]
    if nn is not None:
        for p in nn:
            bounds[p] = (max(-delta * scale, -x[p]), delta * scale)
    lp = linprog(c, A_ub=A_ub, b_ub=-val[near], A_eq=np.array(eq), b_eq=np.zeros(len(eq)),
                 bounds=bounds, method="highs")
    if lp.status != 0:
        return None
    dx = lp.x[:d]
    if E is not None:
        # HiGHS meets E dx = 0 only to its feasibility tolerance (|E x| reached 6.5e-10
        # |x| over a descent, and A_i K then leaked off R(A_i)^perp: an upper end of
        # pi/2): the step is projected onto null(E) (least-norm correction), unless that
        # would break a sign bound
        fixed = dx - np.linalg.lstsq(E, E @ dx, rcond=None)[0]
        if nn is None or np.all(x[nn] + fixed[nn] >= 0):
            dx = fixed
    return dx, float(lp.x[-1])


def _defects(op, x, norms):
    """``(-lambda_j(Re B_k(x)) / n_k, gradients)`` for every eigenvalue; the maximum,
    ``max_k -lambda_min(Re B_k(x)) / n_k``, is convex in ``x``."""
    vals, grads = [], []
    for g, (B, nk) in enumerate(zip(op.blocks(x), norms, strict=True)):
        H = (B + np.swapaxes(B.conj(), -1, -2)) / 2
        w, U = np.linalg.eigh(H)
        N, r = w.shape
        u = np.swapaxes(U, 1, 2).reshape(N * r, -1)
        W = u[:, :, None] * u.conj()[:, None, :]  # d lambda = u* Re(dB) u = Re tr(u u* dB)
        G = op.adjoint_each(g, W, np.repeat(np.arange(N), r))
        scale = np.repeat(nk, r)
        vals.append(-w.reshape(-1) / scale)
        grads.append(-G / scale[:, None])
    return np.concatenate(vals), np.concatenate(grads)


def accretive_point(op: BlockOperator, x0: NDArray, equalities: NDArray | None = None,
                    nonneg: NDArray | None = None, max_iter: int = 40) -> NDArray | None:
    """A point where every block is strictly accretive, or ``None`` if none was found.

    Minimises the largest normalised defect ``-lambda_min(Re B_k(x)) / ||B_k(x0)||``
    (convex, homogeneous) on the plane ``x0 . x = ||x0||^2`` by trust-region sequential
    LP, stopping as soon as it is negative with a margin.
    """
    x = np.asarray(x0, dtype=float).copy()
    norms = [np.linalg.norm(B, axis=(1, 2)) + 1e-300 for B in op.blocks(x)]
    E, nn = _side_constraints(equalities, nonneg)
    val, grad = _defects(op, x, norms)
    delta = 0.25
    for _ in range(max_iter):
        f = float(val.max())
        if f < -1e-6 and branches(op, x) is not None:
            return x
        if delta < 1e-9:
            break
        step = _trust_lp(val, grad, x, delta, x0, E, nn)
        if step is None:
            delta /= 4
            continue
        dx, model = step
        tv, tg = _defects(op, x + dx, norms)
        actual, predicted = f - float(tv.max()), f - model
        if actual <= 0 or predicted <= 0:
            delta /= 4
            continue
        x, val, grad = x + dx, tv, tg
        delta = min(2 * delta, 1.0) if actual > 0.5 * predicted else delta / 2
    return x if branches(op, x) is not None else None


def local_descent(
    op: BlockOperator,
    x0: NDArray,
    equalities: NDArray | None = None,
    nonneg: NDArray | None = None,
    max_iter: int = 60,
    rtol: float = 1e-9,
) -> tuple[NDArray, float, int, bool]:
    """Trust-region sequential LP on the tangent branches, from an accretive ``x0``.

    Parameters
    ----------
    op : BlockOperator
        The blocks ``B_k(x)`` (:mod:`phasesync._operators`).
    x0 : (d,) ndarray
        Start; every block must be strictly accretive there.
    equalities : (q, d) ndarray, optional
        Steps keep ``E x = 0``.
    nonneg : (d,) bool ndarray, optional
        Coordinates kept ``>= 0``.
    max_iter : int
        Most LP steps.
    rtol : float
        Stop when the trust radius (relative to ``||x||``) falls below this.

    Returns
    -------
    x : (d,) ndarray
        Best point found (``x0`` when no step helps).
    f : float
        ``max_k max |Phi(B_k(x))|`` in radians (``inf`` if ``x0`` is not accretive).
    n_iter : int
        LP steps taken.
    converged : bool
        The linear model is stationary (or the trust region collapsed). ``False`` when
        the iteration stopped on slow, linear progress, which is what SLP does when
        fewer branches than variables are active at the optimum; the SDP iteration
        (superlinear there) then takes over.

    Notes
    -----
    The LP at ``x``: minimise ``t`` over ``(dx, t)`` s.t. ``f_b + g_b . dx <= t`` for the
    branches ``b`` within ``L Delta`` of the maximum (``L`` the largest branch slope;
    farther branches cannot reach the maximum inside the region), ``|dx|_inf <= Delta
    ||x||_inf``, ``x . dx = 0`` (the problem is invariant to scaling ``x``) and the
    equalities. Steps are accepted on the recomputed maximum only (ratio test on the
    predicted decrease), so the iteration is monotone.
    """
    x = np.asarray(x0, dtype=float).copy()
    br = branches(op, x)
    if br is None:
        return x, float("inf"), 0, False
    val, grad = br
    f = float(val.max())
    delta = 0.1
    E, nn = _side_constraints(equalities, nonneg)
    it = 0
    decreases: list[float] = []
    converged = False
    while it < max_iter:
        if delta <= rtol:
            converged = True
            break
        if len(decreases) >= 4 and all(b > 0.5 * a for a, b in
                                       zip(decreases[-4:-1], decreases[-3:], strict=True)):
            break  # slow linear progress: the optimum is not a vertex; leave it to the SDP
        it += 1
        step = _trust_lp(val, grad, x, delta, x, E, nn)
        if step is None:
            delta /= 4
            continue
        dx, model = step
        predicted = f - model
        if predicted <= rtol * max(f, 1.0):
            converged = True  # stationary for the linear model
            break
        trial = branches(op, x + dx)
        if trial is None or trial[0].max() >= f:
            delta /= 4
            continue
        actual = f - float(trial[0].max())
        decreases.append(actual)
        x = x + dx
        val, grad = trial
        f = float(val.max())
        if actual > 0.75 * predicted:
            delta = min(2 * delta, 1.0)
        elif actual < 0.25 * predicted:
            delta /= 2
    return x, float(np.arctan(f)), it, converged
