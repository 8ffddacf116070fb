"""How tight is the sufficient condition? A direct search for synchronizing controllers.

Theorems 1-3 are sufficient: when ``div(N_l, group) + phi_ess >= pi/2`` for some mode and
group, a synchronizing low-gain controller of the theorem's structure may still exist.
:func:`search_controllers` looks for one directly, on the quantity that decides: the
spectral radius of the disagreement dynamics (:mod:`phasesync._loop`).

* The closed loop is block lower triangular in the Frobenius order (eq. (9)), so its
  spectrum is the union of the component blocks' spectra, and with one controller per
  component (``structure="component"``, Theorem 1's architecture) or per agent
  (``structure="agent"``) each block has its own parameters: the blocks are searched one
  at a time and the best radius is the largest of the blocks' best.
* The controllers are real FIRs of the design's length (``#real modes + 2 #complex
  modes`` taps, :func:`phasesync._design.interpolate_fir`), realized as shift registers
  (:meth:`phasesync.FIRController.state_space`): the taps enter only the controllers'
  output matrices, so each block is affine in the taps,
  ``A(theta) = A_a + sum_p theta_p A_p``, built by :func:`phasesync._loop.component_loops`.
* Starts: the theorem's construction with the best aligner available (the diversity
  aligner of the component, or the least-squares one; ``N_i^{-1}`` per agent, which
  gives every agent-specific group diversity 0), tuned by the design's gain search
  (:func:`phasesync._search.best_gain`), and seeded random taps of the same norm.
* Local search from each start: sequential linear programming on the near-extreme
  eigenvalues with exact gradients (:func:`phasesync._polish.minimize_radius`, no phase
  constraint) or Nelder-Mead (``scipy.optimize.minimize``). Both stop on iteration counts,
  never on wall time, so the same seed gives the same result.
* The best controllers found are re-checked on the whole network
  (:func:`phasesync._design.controller_radius`): ``synchronizes`` needs ``r < 1`` and the
  persistent modes where they must be.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._controllers import FIRController
from ._design import controller_radius, interpolate_fir
from ._loop import AgentSide, agent_side, component_loops, persistent_poles
from ._network import Network
from ._polish import AffineFamily, _radius_only, minimize_radius
from ._search import best_gain, mode_spectrum_max
from ._threads import blas_single_thread
from ._tolerances import is_real_mode
from .errors import PhaseSyncError

__all__ = ["TightnessResult", "search_controllers", "STRUCTURES", "MAX_BASIS_ENTRIES"]

STRUCTURES = ("component", "agent")
#: A block is searched only when its affine basis (parameters x states^2) has at most
#: this many entries (80 MB of float64); larger blocks are reported as not searched.
MAX_BASIS_ENTRIES = 10_000_000


@dataclass(frozen=True)
class TightnessResult:
    """Best controllers found by :func:`search_controllers`.

    Attributes
    ----------
    structure : {"component", "agent"}
    radius : float
        Spectral radius of the disagreement dynamics with the best controllers found
        (re-checked on the whole network; ``nan`` when a block was too large to search).
    start_radius : float
        The same for the theorem-style start alone (before any local search).
    per_component : tuple of float
        Best radius of each component block.
    synchronizes : bool
        ``radius < 1`` and the persistent modes are kept (residual ``< 1e-6``).
    taps : tuple of (K+1, m, m) ndarrays
        Best FIR taps per controller (component order; agent order for ``"agent"``).
    evaluations : int
        Local-search iterations (SLP) or function evaluations (Nelder-Mead), all starts.
    method : str
    reason : str
        Why a block was not searched, or ``""``.
    """

    structure: str
    radius: float
    start_radius: float
    per_component: tuple
    synchronizes: bool
    taps: tuple
    evaluations: int
    method: str
    reason: str = ""


_real = is_real_mode


def _n_taps(omegas) -> int:
    return sum(1 if _real(w) else 2 for w in omegas)


def _block_family(side: AgentSide, J: NDArray, n_ctrl: int, n_taps: int):
    """``(A_a, [A_p])`` of the block of component ``J``, dense, ``n_ctrl`` controllers."""
    m = side.m
    sub = dataclasses.replace(side, components=[J])
    index = np.zeros(side.n, dtype=int)
    if n_ctrl > 1:
        index[J] = np.arange(len(J))
    zero = np.zeros((n_taps, m, m))
    base = component_loops(sub, [FIRController(zero)] * n_ctrl, index)[0]
    A_a = base.A_a.toarray()
    basis = []
    for g in range(n_ctrl):
        for p in range(n_taps * m * m):
            unit = np.zeros(n_taps * m * m)
            unit[p] = 1.0
            ctrls = [FIRController(zero)] * n_ctrl
            ctrls[g] = FIRController(unit.reshape(n_taps, m, m))
            basis.append(component_loops(sub, ctrls, index)[0].A_b.toarray())
    return A_a, basis


def _ls_aligner(N: NDArray, real: bool) -> NDArray:
    """Least-squares aligner ``argmin sum ||N_i K - I||`` (as in ``balanced_aligner``)."""
    G = np.einsum("kji,kjl->il", N.conj(), N)
    K = np.linalg.solve(G, np.einsum("kji->ij", N.conj()))
    return K.real.astype(complex) if real else K


def _theorem_taps(network: Network, side: AgentSide, J: NDArray, structure: str,
                  aligners: dict | None) -> NDArray:
    """Unit-gain taps of the theorem's construction (stacked over the block's controllers).

    Per mode: the aligner (given, least squares, or ``N_i^{-1}`` per agent), scaled by
    ``1 / max |mu|`` of the block's mode matrix (as :func:`phasesync._design.tune` does).
    """
    m = side.m
    Ljj = side.L[J][:, J]
    per_mode = {}
    for w in network.omegas:
        N = np.stack([network.agents[i].persistent.residue(w) for i in J])
        if structure == "agent":
            K = np.linalg.inv(N)
            K = K.real.astype(complex) if _real(w) else K
        else:
            K0 = None if aligners is None else aligners.get(float(w))
            K = np.asarray(K0, dtype=complex) if K0 is not None else _ls_aligner(N, _real(w))
            K = np.broadcast_to(K, N.shape)
        NK = N @ K
        mu = mode_spectrum_max(NK, np.eye(m), Ljj, m)
        per_mode[float(w)] = K / (mu if mu > 0 else 1.0)
    n_ctrl = len(J) if structure == "agent" else 1
    out = []
    for g in range(n_ctrl):
        fir = interpolate_fir(network.omegas, {w: per_mode[float(w)][g] for w in network.omegas})
        out.append(fir.taps)
    return np.stack(out)  # (n_ctrl, n_taps, m, m)


def _local(A_a, fam, basis, theta0, poles, method, iterations):
    """One local search; returns ``(theta, radius, evaluations)`` (``fam``: the
    :class:`phasesync._polish.AffineFamily` of ``A_a`` and ``basis``)."""
    if method == "slp":
        theta, r, it = minimize_radius(A_a, basis, theta0, poles, lambda t: True,
                                       max_iter=iterations, budget_s=float("inf"))
        return theta, float(r), int(it)
    from scipy.optimize import minimize

    def f(th):
        return _radius_only(fam.matrix(th), poles)

    res = minimize(f, theta0, method="Nelder-Mead",
                   options={"maxfev": iterations, "xatol": 1e-10, "fatol": 1e-12,
                            "adaptive": True})
    return res.x, float(res.fun), int(res.nfev)


def search_controllers(network: Network, structure: str = "component", starts: int = 4,
                       iterations: int = 60, method: str = "slp", seed: int = 0,
                       aligners: dict | None = None, side: AgentSide | None = None,
                       components=None, warm: TightnessResult | None = None
                       ) -> TightnessResult:
    """Search synchronizing FIR controllers beyond the theorem (see the module notes).

    Parameters
    ----------
    network : Network
    structure : {"component", "agent"}
        One controller per strongly connected component (Theorem 1's architecture) or
        one per agent.
    starts : int
        Starts per block: the theorem-style one and ``starts - 1`` seeded random ones.
    iterations : int
        Iterations of each local search (SLP steps, or Nelder-Mead evaluations).
    method : {"slp", "nelder-mead"}
    seed : int
        Seed of the random starts.
    aligners : dict, optional
        ``{(component, omega): K}`` starting aligners of the component structure (e.g.
        the diversity aligners of the component-wise condition); least squares otherwise.
    side : AgentSide, optional
        The agents' side of the loop (built when not given).
    components : sequence of index arrays, optional
        Components, root first (the Frobenius form's by default).
    warm : TightnessResult, optional
        A component-structure result: with ``structure="agent"`` its controllers, one copy
        per agent, are one more start (so the agent search never ends worse).

    Returns
    -------
    TightnessResult

    Notes
    -----
    The condition ``div + phi_ess < pi/2`` of Theorems 1-3 is sufficient, not necessary;
    a result with ``synchronizes`` for a network whose condition fails is a witness that
    the condition is conservative there. With ``structure="agent"`` every group is a
    single agent (diversity 0), so the theorem itself already applies whenever every
    ``phi_ess < pi/2``: the search measures how much faster free taps are.

    Examples
    --------
    >>> import phasesync as ps
    >>> net = ps.random_network(4, components=1, diversity=0.2, seed=0, nonlinear=None)
    >>> res = search_controllers(net, starts=1, iterations=5)
    >>> bool(res.synchronizes)
    True
    """
    if structure not in STRUCTURES:
        raise PhaseSyncError(f"structure must be one of {STRUCTURES}; got {structure!r}")
    if method not in ("slp", "nelder-mead"):
        raise PhaseSyncError(f"method must be 'slp' or 'nelder-mead'; got {method!r}")
    if starts < 1 or iterations < 0:
        raise PhaseSyncError(f"need starts >= 1 and iterations >= 0; got {starts}, {iterations}")
    with blas_single_thread():
        side = side or agent_side(network, components)
        if warm is not None and (warm.structure != "component" or structure != "agent"
                                 or len(warm.taps) != len(side.components)):
            raise PhaseSyncError("warm must be a component-structure result for the same "
                                 "network, used with structure='agent'")
        return _search(network, side, structure, starts, iterations, method, seed,
                       aligners or {}, warm)


def _search(network, side, structure, starts, iterations, method, seed, aligners, warm):
    m, nt = side.m, _n_taps(network.omegas)
    poles_all = persistent_poles(side.omegas, m)
    rng = np.random.default_rng(seed)
    taps_all, best_r, start_r, evals, reason = [], [], [], 0, ""
    for j, J in enumerate(side.components):
        n_ctrl = len(J) if structure == "agent" else 1
        d = n_ctrl * nt * m * m
        states = len(J) * (side.p + (nt - 1) * m)
        if d * states * states > MAX_BASIS_ENTRIES:
            reason = (f"component {j} not searched: {d} parameters x {states}^2 states "
                      f"exceed {MAX_BASIS_ENTRIES:.0e} basis entries")
            taps_all.append(np.zeros((n_ctrl, nt, m, m)))
            best_r.append(float("nan"))
            start_r.append(float("nan"))
            continue
        poles = poles_all if j == 0 else []
        A_a, basis = _block_family(side, J, n_ctrl, nt)
        fam = AffineFamily(A_a, basis)

        def radius(th, fam=fam, poles=poles):
            return _radius_only(fam.matrix(th), poles)

        al = {w: K for (jj, w), K in aligners.items() if jj == j}
        unit = _theorem_taps(network, side, J, structure, al).ravel()
        eps, r0, _ = best_gain(lambda e, u=unit, rad=radius: rad(e * u), 0.01, 2.0,
                               coarse=7, refine=8)
        theta0 = eps * unit
        cands = [theta0]
        norm = float(np.linalg.norm(theta0)) or 1.0
        for _ in range(starts - 1):
            g = rng.standard_normal(d)
            cands.append(g * norm / np.linalg.norm(g))
        if warm is not None:
            cands.append(np.tile(warm.taps[j].ravel(), n_ctrl))
        best = (float(r0), theta0)
        for th0 in cands:
            if iterations == 0 or not np.any(th0):
                r = radius(th0)
                th = th0
            else:
                th, r, k = _local(A_a, fam, basis, th0, poles, method, iterations)
                evals += k
            if r < best[0]:
                best = (float(r), th)
        best_r.append(best[0])
        start_r.append(float(r0))
        taps_all.append(best[1].reshape(n_ctrl, nt, m, m))
    taps = tuple(t for blk in taps_all for t in blk)
    if np.isnan(best_r).any():
        return TightnessResult(structure, float("nan"), float("nan"), tuple(best_r), False,
                               taps, evals, method, reason)
    index = np.zeros(side.n, dtype=int)
    if structure == "agent":
        order = np.concatenate(side.components)
        index[order] = np.arange(side.n)
    else:
        for j, J in enumerate(side.components):
            index[J] = j
    ctrls = [FIRController(t) for t in taps]
    check = controller_radius(side, ctrls, index, 1.0)
    sync = bool(check.radius < 1 and check.mode_residual < 1e-6 and check.converged)
    return TightnessResult(structure, float(check.radius), float(max(start_r)),
                           tuple(best_r), sync, taps, evals, method, reason)
