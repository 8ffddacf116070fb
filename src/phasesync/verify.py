"""Certificates for a designed (or any) set of controllers.

Linear network (``Delta = 0``). With the canonical agent realization and controllers in
state space, the closed loop is ``z+ = (A_a + eps A_b) z`` with
``z = [x_1..x_n, xi_1..xi_n]``. The synchronized trajectory keeps ``m`` copies of every
persistent mode on the unit circle for every ``eps`` (``L 1 = 0``); synchronization holds
iff every *other* eigenvalue is strictly inside the unit disk. Its largest modulus ``r``
is the spectral radius of the disagreement dynamics, and the disagreement decays like
``r^t``: ``settling_steps = ln(1e-3) / ln(r)``.

Nonlinear network. The parts ``Delta_i`` act on ``u_i`` and add to ``y_i``; the linear
loop seen by them is ``T(z) = -(I + eps K (L x I) Pbar)^{-1} eps K (L x I)`` from the
output injection to ``u``. By the small-gain theorem (Lemma 1 of the paper) the network
is stable if ``max_i gamma_i * ||T||_inf < 1``. ``||T||_inf`` is evaluated on a fine
unit-circle grid refined around its peaks (a frequency-sweep estimate; reported as such).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from .network import Network
from .simulate import _controller_groups, _stack_controllers, canonical_states

__all__ = [
    "AgentLoop",
    "agent_loop",
    "ClosedLoop",
    "closed_loop",
    "disagreement_radius",
    "settling_steps",
    "EpsilonReport",
    "epsilon_analysis",
    "small_gain_norm",
    "fastest_gain",
]

SETTLE_LEVEL = 1e-3


@dataclass(frozen=True)
class AgentLoop:
    """The agents' side of every closed loop, independent of the controllers.

    All agents share the canonical realization ``(A0, B0)`` (``C_i`` carries the
    residues), so ``x+ = Ax x + Bx u`` with ``Ax = I_n (x) A0``, ``Bx = I_n (x) B0``, and
    the controllers see ``e = E x`` with ``E = -(L (x) I_m) blockdiag(C_i)``.
    """

    A0: NDArray
    B0: NDArray
    C: NDArray  # (n, m, p)
    Ax: NDArray
    Bx: NDArray
    E: NDArray
    Lk: NDArray  # L (x) I_m

    def persistent_at(self, z: complex) -> NDArray:
        """``Pbar_i(z) = C_i (zI - A0)^{-1} B0`` for every agent, shape ``(n, m, m)``."""
        R = np.linalg.solve(z * np.eye(self.A0.shape[0]) - self.A0, self.B0)
        return self.C @ R


def agent_loop(network: Network) -> AgentLoop:
    """Assemble :class:`AgentLoop` (once per network; reuse it for many controllers)."""
    n, m = network.n, network.m
    A0, B0, Cag, _ = canonical_states(network)
    Lk = np.kron(network.laplacian(), np.eye(m))
    E = -Lk @ sp.block_diag(list(Cag)).toarray()
    return AgentLoop(A0, B0, Cag, np.kron(np.eye(n), A0), np.kron(np.eye(n), B0), E, Lk)


@dataclass(frozen=True)
class ClosedLoop:
    """``z+ = (A_a + eps A_b) z`` and the data to evaluate ``T(z)``."""

    A_a: NDArray
    A_b: NDArray
    omegas: NDArray
    m: int
    n: int
    network: Network
    ctrls: list
    index: NDArray
    agents: AgentLoop

    def matrix(self, eps: float) -> NDArray:
        """Closed-loop state matrix at gain ``eps``."""
        return self.A_a + eps * self.A_b


def closed_loop(network: Network, controllers, groups=None,
                agents: AgentLoop | None = None) -> ClosedLoop:
    """Assemble the linear closed loop of ``network`` with unscaled controllers ``K``.

    ``agents`` (from :func:`agent_loop`) skips rebuilding the agents' side when many
    controllers are tried on one network.
    """
    n, m = network.n, network.m
    ag = agent_loop(network) if agents is None else agents
    ctrls, index = _controller_groups(network, controllers, groups)
    mats, P = _stack_controllers(ctrls, m, 1.0)
    p = ag.A0.shape[0]
    Ac = sp.block_diag([mats[g][0] for g in index]).toarray() if P else np.zeros((0, 0))
    Bc = sp.block_diag([mats[g][1] for g in index]).toarray() if P else np.zeros((0, n * m))
    Cc = sp.block_diag([mats[g][2] for g in index]).toarray() if P else np.zeros((n * m, 0))
    Dc = sp.block_diag([mats[g][3] for g in index]).toarray()
    N = n * p + n * P
    A_a = np.zeros((N, N))
    A_b = np.zeros((N, N))
    A_a[: n * p, : n * p] = ag.Ax
    A_b[: n * p, : n * p] = ag.Bx @ Dc @ ag.E
    if P:
        A_b[: n * p, n * p:] = ag.Bx @ Cc
        A_a[n * p:, : n * p] = Bc @ ag.E
        A_a[n * p:, n * p:] = Ac
    return ClosedLoop(A_a, A_b, network.omegas, m, n, network, ctrls, index, ag)


def _persistent_poles(omegas, m) -> list[complex]:
    poles = []
    for w in omegas:
        p = np.exp(1j * w)
        poles += [p] * m
        if 1e-6 < w < np.pi - 1e-6:
            poles += [np.conj(p)] * m
    return poles


def disagreement_radius(cl: ClosedLoop, eps: float) -> tuple[float, float]:
    """``(r, residual)``: largest modulus of the closed-loop eigenvalues other than the
    ``m`` copies of each persistent mode, and how far the removed ones were from the
    modes (should be ~1e-10)."""
    lam = np.linalg.eigvals(cl.matrix(eps))
    keep = np.ones(lam.size, bool)
    worst = 0.0
    for p in _persistent_poles(cl.omegas, cl.m):
        d = np.abs(lam - p)
        d[~keep] = np.inf
        k = int(np.argmin(d))
        worst = max(worst, float(d[k]))
        keep[k] = False
    rest = lam[keep]
    return (float(np.abs(rest).max()) if rest.size else 0.0), worst


def settling_steps(r: float, level: float = SETTLE_LEVEL) -> float:
    """``ln(level) / ln(r)`` (``inf`` when ``r >= 1``)."""
    if r >= 1:
        return float("inf")
    if r <= 0:
        return 0.0
    return float(np.log(level) / np.log(r))


def small_gain_norm(cl: ClosedLoop, eps: float, n_grid: int = 1500) -> float:
    """``||T||_inf`` of the loop seen by the nonlinear parts (frequency sweep + refine)."""
    n, m = cl.n, cl.m
    nm = n * m
    Lk = cl.agents.Lk.reshape(n, m, nm)
    I = np.eye(nm)  # noqa: E741

    def sigma(theta: float) -> float:
        z = np.exp(1j * theta)
        Pz = cl.agents.persistent_at(z)  # (n, m, m): every agent at once
        Kz = eps * np.stack([c.evaluate(z) for c in cl.ctrls])[cl.index]
        KL = np.einsum("iab,ibc->iac", Kz, Lk).reshape(nm, nm)  # blockdiag(K) (L x I)
        KLP = np.einsum("xjb,jbc->xjc", KL.reshape(nm, n, m), Pz).reshape(nm, nm)
        T = -np.linalg.solve(I + KLP, KL)
        return float(np.linalg.svd(T, compute_uv=False)[0])

    # avoid the exact mode frequencies (Pbar has poles there; T is finite in the limit)
    th = np.linspace(0, np.pi, n_grid) + 0.37 * np.pi / n_grid
    th = th[th < np.pi]
    vals = np.array([sigma(t) for t in th])
    best = float(vals.max())
    for k in np.argsort(vals)[-3:]:
        lo, hi = th[max(k - 1, 0)], th[min(k + 1, th.size - 1)]
        r = minimize_scalar(lambda t: -sigma(t), bounds=(lo, hi), method="bounded",
                            options={"xatol": 1e-9})
        best = max(best, -float(r.fun))
    return best


def fastest_gain(cl: ClosedLoop, lo: float, hi: float, points: int = 50,
                 refine: bool = True) -> tuple[float, float]:
    """``(eps, r)`` minimising the disagreement radius ``r(eps)`` on ``[lo, hi]``.

    A log grid of ``points`` gains, then (``refine``) a bounded scalar search between
    the neighbours of the best grid point.
    """
    grid = np.geomspace(lo, hi, points)
    rs = np.array([disagreement_radius(cl, e)[0] for e in grid])
    k = int(np.argmin(rs))
    best = (float(grid[k]), float(rs[k]))
    if refine and points > 2:
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, points - 1)]
        res = minimize_scalar(lambda le: disagreement_radius(cl, np.exp(le))[0],
                              bounds=(np.log(a), np.log(b)), method="bounded",
                              options={"xatol": 1e-8})
        if res.fun < best[1]:
            best = (float(np.exp(res.x)), float(res.fun))
    return best


@dataclass(frozen=True)
class EpsilonReport:
    """The gain ``eps`` three ways (see :func:`epsilon_analysis`)."""

    linear_max: float
    fastest: float
    fastest_radius: float
    small_gain_max: float | None
    gamma: float | None
    chosen: float
    chosen_radius: float
    chosen_reason: str
    mode_residual: float
    grid: tuple
    small_gain_at_chosen: float | None = None  # gamma ||T_chosen||_inf (< 1 certifies)


def _first_unstable(cl, eps_grid):
    good = None
    for e in eps_grid:
        r, _ = disagreement_radius(cl, e)
        if r < 1:
            good = e
        elif good is not None:
            return good, e
    return good, None


def epsilon_analysis(cl: ClosedLoop, gamma: float | None = None, eps_hint: float = 1.0,
                     progress=None) -> EpsilonReport:
    """The exact linear interval ``(0, linear_max)``, the small-gain bound, the fastest gain.

    Parameters
    ----------
    cl : ClosedLoop
    gamma : float, optional
        ``max_i`` gain bound of the nonlinear parts (``None``: no nonlinear parts).
    eps_hint : float
        Scale where to start looking (e.g. ``1 / max ||K||``).

    Notes
    -----
    (i) ``linear_max``: the first crossing of ``r(eps) = 1`` above 0, bracketed on a
    log grid and bisected to 1e-10 relative. (ii) ``small_gain_max``: the largest ``eps``
    in ``(0, linear_max)`` with ``gamma ||T_eps||_inf < 1``, by the same bracketing.
    (iii) ``fastest``: ``argmin r(eps)`` on ``(0, linear_max)`` (grid + bounded search).
    ``chosen`` is the fastest gain allowed by the certificate that applies.
    """
    say = progress or (lambda s: None)
    grid = np.geomspace(eps_hint * 1e-6, eps_hint * 1e3, 91)
    good, bad = _first_unstable(cl, grid)
    if good is None:
        return EpsilonReport(0.0, 0.0, 1.0, None, gamma, 0.0, 1.0,
                             "no eps on the grid synchronizes the linear network", np.nan,
                             (grid[0], grid[-1]))
    if bad is None:
        lin_max = float("inf")
    else:
        lo, hi = good, bad
        while hi - lo > 1e-10 * hi:
            mid = np.sqrt(lo * hi)
            if disagreement_radius(cl, mid)[0] < 1:
                lo = mid
            else:
                hi = mid
        lin_max = lo
    say(f"linear network synchronizes for eps in (0, {lin_max:.6g})")
    top = lin_max if np.isfinite(lin_max) else grid[-1]
    fastest, r_fast = fastest_gain(cl, top * 1e-4, top * 0.999, 120)
    say(f"fastest linear convergence at eps = {fastest:.6g} (r = {r_fast:.6f})")
    sg = None
    if gamma is not None and gamma > 0:
        say("small-gain certificate: frequency sweeps of ||T_eps||_inf")
        ok = [e for e in np.geomspace(top * 1e-5, top * 0.999, 25)
              if gamma * small_gain_norm(cl, e, 600) < 1]
        if ok:
            lo = ok[-1]
            hi = min(top * 0.999, lo * (10 ** 0.2)) if lo < top * 0.999 else lo
            if hi > lo:
                for _ in range(20):
                    mid = np.sqrt(lo * hi)
                    if gamma * small_gain_norm(cl, mid, 600) < 1:
                        lo = mid
                    else:
                        hi = mid
            # confirm on the fine grid
            while lo > 0 and gamma * small_gain_norm(cl, lo, 3000) >= 1:
                lo *= 0.9
            sg = float(lo)
        else:
            sg = 0.0
        say(f"small-gain certificate holds for eps <= {sg:.6g} (gamma = {gamma:.4g})")
    if sg is None:
        chosen, reason = fastest, "fastest linear convergence (no nonlinear parts)"
    elif fastest <= sg:
        chosen, reason = fastest, "fastest linear convergence, within the small-gain bound"
    elif sg > 0:
        cand = np.geomspace(sg * 1e-3, sg, 60)
        rr = [disagreement_radius(cl, e)[0] for e in cand]
        chosen = float(cand[int(np.argmin(rr))])
        reason = "fastest convergence among gains certified by the small-gain bound"
    else:
        chosen, reason = fastest, ("fastest linear convergence; NOT certified for the "
                                   "nonlinear parts (small-gain bound fails)")
    r_ch, resid = disagreement_radius(cl, chosen)
    sg_chosen = gamma * small_gain_norm(cl, chosen, 2000) if sg is not None else None
    return EpsilonReport(lin_max, fastest, r_fast, sg, gamma, chosen, r_ch, reason, resid,
                         (grid[0], grid[-1]), sg_chosen)
