"""Simulation of the heterogeneous nonlinear network (Sec. III), vectorized.

Loop of one step ``t`` (all agents at once, no Python loop over agents)::

    y_i(t) = C_i x_i(t) + Delta_i-output(t)          persistent part + nonlinear part
    e(t)   = -(L kron I_m) y(t)                       e_i = sum_j a_ij (y_j - y_i)
    v_i(t) = eps * C_g(i)(z) e_i                      controller of agent i's group
    u_i(t) = v_i(t) + w_i(t)                          w_i: bias (default 0)
    x_i(t+1) = A0 x_i(t) + B0 u_i(t),  Delta_i state update with u_i(t)

Every persistent part is similar to one canonical modal realization ``(A0, B0, C_i)``
fixed by the common modes (``A0`` and ``B0`` are the same for all agents, ``C_i`` carries
the residues), so the agents are stepped as ``(n, .)`` arrays; user initial states are
mapped to these coordinates by the similarity ``T = O_can^+ O_user`` (observability
matrices). Controllers are realized in state space and stepped per group (one BLAS call
per group) or, for many groups, as stacked batched products.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ._agents import _realization_from_residues
from ._controllers import as_controller
from ._linalg import sparse_block_diag
from ._network import Network
from ._tolerances import is_real_mode
from ._validate import as_bounded, as_count
from .errors import ControllerError, PhaseSyncError

__all__ = ["SimulationResult", "simulate", "canonical_states", "SYNC_TOL"]

MAX_STEPS = 10_000_000  # longest simulation
MAX_STORE_BYTES = 4 * 2**30  # largest stored trajectory
SYNC_TOL = 1e-3  # relative disagreement that counts as synchronized


@dataclass(frozen=True)
class SimulationResult:
    """Trajectories of one simulation.

    Attributes
    ----------
    steps : (T,) int ndarray
        Stored time indices.
    y : (T, n, m) ndarray
        Outputs ``y_i(t)``.
    disagreement : (T,) ndarray
        ``||y(t) - 1 kron ybar(t)||_2`` with ``ybar`` the mean output.
    synchronized_trajectory : (T, m) ndarray
        ``ybar(t)``, the trajectory the agents agree on (the paper's ``y_0``, set by the
        root component).
    synchronized : bool
        The relative disagreement ``d(t) / max d`` is ``<= sync_tol`` from ``sync_step``
        to the end.
    sync_step : int or None
    overflow : int or None
        The first stored step whose outputs left the floating-point range (then
        ``synchronized`` is ``False``), ``None`` when every one is finite.
    """

    steps: NDArray
    y: NDArray
    disagreement: NDArray
    synchronized_trajectory: NDArray
    synchronized: bool
    sync_step: int | None
    sync_tol: float = SYNC_TOL
    overflow: int | None = None

    def __repr__(self) -> str:
        """One line: the sizes and the outcome (the trajectories are arrays of ``T n m``
        numbers, which the dataclass's repr printed whole)."""
        T, n, m = self.y.shape
        sync = (f"synchronized from step {self.sync_step}" if self.synchronized
                else "not synchronized")
        return (f"SimulationResult({T} steps stored, {n} agents, m = {m}, {sync} "
                f"(relative disagreement <= {self.sync_tol:g}))")

    def plot_outputs(self, **kw):
        """Outputs per component (see :func:`phasesync._plots.plot_outputs`)."""
        from ._plots import plot_outputs

        return plot_outputs(self, **kw)

    def plot_disagreement(self, **kw):
        """Disagreement on a log scale (see :func:`phasesync._plots.plot_disagreement`)."""
        from ._plots import plot_disagreement

        return plot_disagreement(self, **kw)


def canonical_states(network: Network, seed: int = 0, scale: float = 1.0):
    """Canonical realization and initial states of every agent.

    Returns
    -------
    A0 : (p, p), B0 : (p, m), C : (n, m, p), x0 : (n, p)
        ``x0`` from each agent's ``x0`` (mapped by similarity) or, where absent, drawn
        from ``default_rng(seed)`` (standard normal times ``scale``).
    """
    om = network.omegas
    m = network.m
    n = network.n
    rng = np.random.default_rng(seed)
    res = [np.stack([a.persistent.residue(w) for a in network.agents]) for w in om]
    A0, B0, _ = _realization_from_residues(om, [r[0] for r in res], m)
    # C_i of the canonical realization, stacked over agents (same layout as in agents.py)
    blocks = []
    for w, R in zip(om, res, strict=True):
        real_pole = is_real_mode(w)
        blocks += [R.real] if real_pole else [2 * R.real, -2 * R.imag]
    C = np.concatenate(blocks, axis=2)
    p = A0.shape[0]
    X0 = scale * rng.standard_normal((n, p))
    Oc_pows = [np.linalg.matrix_power(A0, k) for k in range(p)]
    for i, a in enumerate(network.agents):
        if a.x0 is not None:
            P = a.persistent
            Ou = np.vstack([P.C @ np.linalg.matrix_power(P.A, k) for k in range(p)])
            Oc = np.vstack([C[i] @ Ak for Ak in Oc_pows])
            X0[i] = np.linalg.lstsq(Oc, Ou @ np.asarray(a.x0, float), rcond=None)[0]
    return A0, B0, C, X0


def _controller_groups(network: Network, controllers, groups):
    """Unique controllers and the index of each agent's controller."""
    n, m = network.n, network.m
    if callable(controllers) and not _is_one_controller(controllers):
        name = getattr(controllers, "__name__", type(controllers).__name__)
        raise ControllerError(f"controllers: got the callable {name!r}, not controllers "
                              f"(call it: {name}())")
    if isinstance(controllers, dict):
        if groups is None:
            raise ControllerError("a dict of controllers needs `groups` (a label per agent)")
        groups = list(groups)
        if len(groups) != n:
            raise ControllerError(f"groups has {len(groups)} labels for {n} agents")
        keys = list(controllers)
        missing = sorted({g for g in groups if g not in controllers}, key=str)
        if missing:
            raise ControllerError(f"no controller for group(s) {missing}")
        ctrls = [as_controller(controllers[k], m, f"controller {k!r}") for k in keys]
        index = np.array([keys.index(g) for g in groups])
    else:
        listed = isinstance(controllers, (list, tuple)) and bool(controllers) and all(
            _is_one_controller(c) for c in controllers)
        if listed and len(controllers) != n:
            # a list of per-group controllers read as one stacked array: the taps' shape
            # error said nothing of lists and dicts
            per = ("; with `groups`, give a dict {label: controller}" if groups is not None
                   else "")
            raise ControllerError(f"controllers: a list gives one controller per agent ({n}); "
                                  f"got {len(controllers)}{per}")
        if groups is not None:  # it was ignored: one controller, or one per agent
            raise ControllerError("`groups` is for a dict of controllers {label: controller}; "
                                  "one controller, or a list of one per agent, needs none")
        if listed:
            ctrls = [as_controller(c, m, f"controller of agent {i}") for i, c in
                     enumerate(controllers)]
            index = np.arange(n)
        else:
            ctrls = [as_controller(controllers, m, "controller")]
            index = np.zeros(n, dtype=int)
    return ctrls, index


def _is_one_controller(obj) -> bool:
    """A controller object, a python-control system, or a 3-D array of FIR taps."""
    if hasattr(obj, "state_space") or hasattr(obj, "ninputs"):
        return True
    try:
        return np.asarray(obj, dtype=float).ndim == 3
    except (TypeError, ValueError):
        return False


def _stack_controllers(ctrls, m, eps):
    """State-space data per controller, zero-padded to a common state size P."""
    ss = [c.state_space() for c in ctrls]
    P = max(s[0].shape[0] for s in ss)
    mats = []
    for A, B, C, D in ss:
        p = A.shape[0]
        Ap = np.zeros((P, P))
        Ap[:p, :p] = A
        Bp = np.zeros((P, m))
        Bp[:p] = B
        Cp = np.zeros((m, P))
        Cp[:, :p] = eps * C
        mats.append((Ap, Bp, Cp, eps * D))
    return mats, P


def _batched_nonlinear(network: Network):
    """Group agents by nonlinearity class; build one broadcasting instance per group.

    A :class:`~phasesync._units.ScaledNonlinearity` (an output in other units) is batched
    with its base class and keeps its factor per agent.
    """
    from ._units import ScaledNonlinearity

    groups: dict[type, list[int]] = {}
    for i, a in enumerate(network.agents):
        if a.nonlinear is not None:
            groups.setdefault(type(_base(a.nonlinear)), []).append(i)
    out = []
    for cls, idx in groups.items():
        ops = [network.agents[i].nonlinear for i in idx]
        bases = [_base(o) for o in ops]
        batch: Any = object.__new__(cls)
        for k in bases[0].params():
            object.__setattr__(batch, k, np.array([[float(getattr(o, k))] for o in bases]))
        factors = np.array([[o.factor if isinstance(o, ScaledNonlinearity) else 1.0]
                            for o in ops])
        if np.any(factors != 1.0):
            batch = ScaledNonlinearity(batch, factors)
        out.append((np.array(idx), batch, ops, bases[0].n_states))
    return out


def _batched_linear(network: Network):
    """Stable linear parts (``phasesync._stable``), zero-padded to one order: indices,
    ``A (a, k, k)``, ``B (a, k, m)``, ``C (a, m, k)`` and the initial states ``(a, k)``.
    They act on the input like the nonlinear parts and are always simulated (they are
    part of the linear network)."""
    idx = [i for i, a in enumerate(network.agents) if a.stable is not None]
    m = network.m
    k = max((network.agents[i].stable.order for i in idx), default=0)
    A = np.zeros((len(idx), k, k))
    B = np.zeros((len(idx), k, m))
    C = np.zeros((len(idx), m, k))
    X = np.zeros((len(idx), k))
    for r, i in enumerate(idx):
        s = network.agents[i].stable
        o = s.order
        A[r, :o, :o], B[r, :o], C[r, :, :o] = s.A, s.B, s.C
        if s.x0.size:
            X[r, :o] = s.x0
    return np.array(idx, dtype=int), A, B, C, X


def _base(op):
    from ._units import ScaledNonlinearity

    return op.base if isinstance(op, ScaledNonlinearity) else op


@np.errstate(over="ignore", invalid="ignore")  # an overflow is reported (``overflow``)
def simulate(
    network: Network,
    controllers,
    steps: int,
    *,
    groups=None,
    eps: float = 1.0,
    nonlinear: bool = True,
    seed: int = 0,
    x0_scale: float = 1.0,
    x0: NDArray | None = None,
    bias: NDArray | None = None,
    store_every: int = 1,
    sync_tol: float = SYNC_TOL,
) -> SimulationResult:
    """Simulate the closed-loop network for ``steps`` steps.

    Parameters
    ----------
    network : Network
    controllers : controller, list of controllers (one per agent) or dict
        A controller is an :class:`~phasesync._controllers.FIRController`, a ``(K+1, m, m)``
        array of taps, or a python-control discrete-time system. A dict maps group labels
        to controllers; ``groups`` then gives each agent's label.
    steps : int
        Number of time steps ``T`` (outputs at ``t = 0 .. T-1``).
    eps : float
        Gain multiplying every controller (``C_i = eps K_i``).
    nonlinear : bool
        Include the nonlinear parts ``Delta_i`` (``False``: the linear network).
    seed, x0_scale : int, float
        Initial states of agents without ``x0`` are ``x0_scale * N(0, 1)`` from
        ``default_rng(seed)``.
    x0 : (n, p) ndarray, optional
        Initial states in canonical coordinates (overrides agents and seed).
    bias : array broadcastable to (steps, n, m), optional
        The bias ``w_i(t)`` added to the control input.
    store_every : int
        Keep every k-th step (memory grows with ``n * steps / k``).

    Returns
    -------
    SimulationResult

    Raises
    ------
    ControllerError
        Bad controller shapes, unstable or continuous-time controllers.
    """
    steps = as_count(steps, "steps", low=1, high=MAX_STEPS)
    store_every = as_count(store_every, "store_every", low=1)
    if not (isinstance(eps, (int, float, np.integer, np.floating))
            and math.isfinite(float(eps)) and float(eps) > 0):
        raise ControllerError(f"simulate: eps must be a positive number (the gain); got "
                              f"{eps!r}")
    seed = as_count(seed, "simulate: seed", low=0)
    x0_scale = as_bounded(x0_scale, "simulate: x0_scale")
    sync_tol = as_bounded(sync_tol, "simulate: sync_tol", strict=True)
    n, m = network.n, network.m
    need = ((steps - 1) // store_every + 1) * n * m * 8 * 2
    if need > MAX_STORE_BYTES:
        raise PhaseSyncError(f"storing {steps} steps of {n} agents x {m} outputs needs "
                             f"{need / 2**30:.1f} GiB (limit {MAX_STORE_BYTES / 2**30:.0f} GiB): "
                             "raise store_every or shorten the simulation")
    A0, B0, Cag, X = canonical_states(network, seed=seed, scale=x0_scale)
    if x0 is not None:
        X = np.array(x0, dtype=float)
        if X.shape != (n, A0.shape[0]):
            raise PhaseSyncError(f"x0 must have shape {(n, A0.shape[0])}; got {X.shape}")
        _all_finite(X, "x0")
    ctrls, index = _controller_groups(network, controllers, groups)
    mats, P = _stack_controllers(ctrls, m, float(eps))
    members = [np.flatnonzero(index == g) for g in range(len(ctrls))]
    many = len(ctrls) > 64
    if many:  # stacked per-agent matrices, batched products
        Ac = np.stack([mats[g][0] for g in index])
        Bc = np.stack([mats[g][1] for g in index])
        Cc = np.stack([mats[g][2] for g in index])
        Dc = np.stack([mats[g][3] for g in index])
    Xi = np.zeros((n, P))
    L = sp.csr_matrix(network.L)
    nl = _batched_nonlinear(network) if nonlinear else []
    lin_idx, lin_A, lin_B, lin_C, Xs = _batched_linear(network)
    Xd = [np.zeros((idx.size, m, ns)) for idx, _, _, ns in nl]
    W = None if bias is None else _bias(bias, steps, n, m)
    A0T, B0T = A0.T.copy(), B0.T.copy()
    Cbig = sparse_block_diag(Cag)  # y = blockdiag(C_i) x: one sparse matvec
    n_store = (steps - 1) // store_every + 1
    Ys = np.empty((n_store, n, m))
    V = np.empty((n, m))
    k = 0
    for t in range(steps):
        Y = (Cbig @ X.ravel()).reshape(n, m)
        for (idx, batch, _, _), xd in zip(nl, Xd, strict=True):
            Y[idx] += batch.output(xd)
        if lin_idx.size:
            Y[lin_idx] += np.einsum("aik,ak->ai", lin_C, Xs)
        if t % store_every == 0:
            Ys[k] = Y
            k += 1
        E = -(L @ Y)
        if many:
            V = np.einsum("nip,np->ni", Cc, Xi) + np.einsum("nij,nj->ni", Dc, E)
            if P:
                Xi = np.einsum("npq,nq->np", Ac, Xi) + np.einsum("npj,nj->np", Bc, E)
        else:
            for g, idx in enumerate(members):
                Ag, Bg, Cg, Dg = mats[g]
                if len(members) == 1:
                    V = E @ Dg.T
                    if P:
                        V += Xi @ Cg.T
                        Xi = Xi @ Ag.T + E @ Bg.T
                else:
                    Eg = E[idx]
                    V[idx] = Eg @ Dg.T + (Xi[idx] @ Cg.T if P else 0.0)
                    if P:
                        Xi[idx] = Xi[idx] @ Ag.T + Eg @ Bg.T
        U = V if W is None else V + W[t]
        X = X @ A0T + U @ B0T
        for j, (idx, batch, _, _) in enumerate(nl):
            Xd[j] = batch.update(Xd[j], U[idx])
        if lin_idx.size:
            Xs = (np.einsum("akl,al->ak", lin_A, Xs)
                  + np.einsum("akj,aj->ak", lin_B, U[lin_idx]))
    stored = np.arange(0, steps, store_every)
    finite = np.isfinite(Ys).all(axis=(1, 2))
    overflow = None if finite.all() else int(stored[np.argmin(finite)])
    ybar = Ys.mean(axis=1)
    d = _scaled_norms(Ys - ybar[:, None, :])
    d[~finite] = np.inf
    ref = d[finite].max() if finite.any() and d[finite].max() > 0 else 1.0
    ok = (d / ref <= sync_tol) & finite
    sync_step = None
    if ok[-1]:
        bad = np.flatnonzero(~ok)
        first = 0 if bad.size == 0 else bad[-1] + 1
        sync_step = int(stored[first])
    return SimulationResult(stored, Ys, d, ybar, bool(ok[-1]), sync_step, sync_tol,
                            overflow)


def _all_finite(X: NDArray, name: str) -> None:
    """Refuse NaN or infinite entries of ``X``, naming the first."""
    bad = ~np.isfinite(X)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise PhaseSyncError(f"simulate: {name} has a non-finite entry {float(X[where])} "
                             f"at index {where}")


def _bias(bias, steps: int, n: int, m: int) -> NDArray:
    """``bias`` broadcast to ``(steps, n, m)``, finite, or an error naming it."""
    try:
        B = np.asarray(bias, dtype=float)
    except (TypeError, ValueError):
        raise PhaseSyncError(f"simulate: bias must be numbers broadcastable to (steps, n, m) "
                             f"= {(steps, n, m)}; got {type(bias).__name__}") from None
    try:
        W = np.broadcast_to(B, (steps, n, m))
    except ValueError:
        raise PhaseSyncError(f"simulate: bias of shape {B.shape} does not broadcast to "
                             f"(steps, n, m) = {(steps, n, m)}") from None
    _all_finite(B, "bias")
    return W


def _scaled_norms(dev: NDArray) -> NDArray:
    """``||dev[t]||_F`` for every ``t`` without overflow of the squares (scaled by each
    step's largest entry: outputs of 1e160, which the spec allows, have squares beyond
    the floating-point range)."""
    big = np.abs(dev).max(axis=(1, 2)) if dev.size else np.zeros(len(dev))
    scale = np.where(np.isfinite(big) & (big > 0), big, 1.0)
    return scale * np.linalg.norm(dev / scale[:, None, None], axis=(1, 2))
