"""Unit independence: the design runs on a normalized network and maps the gains back.

Multiplying every weight of the graph by ``c`` (``L -> c L``) or every agent's output by
``c`` (residues ``N_li -> c N_li`` and nonlinear parts ``Delta_i -> c Delta_i``) changes
the units, not the network: with the gain ``eps / c`` or the controller ``K / c`` the closed
loop ``eps K(z) (L (x) I) P(z)`` of the synchronization dynamics (Sec. III) is the same.
The conditions of Theorems 1-3 are unit-free (phases and essential phases are invariant
under positive scaling). :func:`unit_scaling` picks ``s_L = max_i L_ii`` and
``s_P = max_{i,l} max |N_li|``; the design works on ``L / s_L`` and ``P / s_P`` and its
gains are mapped back with :meth:`UnitScaling.eps` and :meth:`UnitScaling.taps`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ._agents import Agent, mode_label
from ._graph import laplacian_edges
from ._network import Network
from .errors import PhaseSyncError

__all__ = ["UnitScaling", "ScaledNonlinearity", "unit_scaling", "MAX_SPREAD",
           "ChannelBalance", "channel_balance"]

logger = logging.getLogger("phasesync")

#: Largest ratio between the largest and the smallest nonzero weight (or residue norm)
#: that a double-precision design can represent.
MAX_SPREAD = 1e14


@dataclass(frozen=True)
class ScaledNonlinearity:
    """``c * Delta``: a nonlinear part with its output in other units (gain ``c gamma``)."""

    base: Any
    factor: Any  # a float, or one per agent (a column) when batched by the simulator

    @property
    def kind(self) -> str:  # noqa: D102
        return self.base.kind

    @property
    def n_states(self) -> int:  # noqa: D102
        return self.base.n_states

    def gain_bound(self) -> float:
        """``c`` times the bound of the base."""
        return self.factor * self.base.gain_bound()

    def output(self, x):  # noqa: D102
        return self.factor * self.base.output(x)

    def update(self, x, u):  # noqa: D102
        return self.base.update(x, u)

    def step(self, x, u):  # noqa: D102
        return self.update(x, u), self.output(x)

    def params(self) -> dict:  # noqa: D102
        return self.base.params()


@dataclass(frozen=True)
class UnitScaling:
    """The scales of a network: ``L = s_L L_n``, ``P = s_P P_n``.

    Attributes
    ----------
    laplacian : float
        ``s_L``, the largest in-degree ``max_i L_ii`` (1 without edges).
    plant : float
        ``s_P``, the largest residue entry in modulus over agents and modes.
    """

    laplacian: float
    plant: float

    def normalize(self, net: Network) -> Network:
        """The network in its own units (``L / s_L``, outputs ``/ s_P``)."""
        if self.laplacian == 1.0 and self.plant == 1.0:
            return net
        return _rescaled(net, np.full(net.m, 1.0 / self.plant), net.L / self.laplacian,
                             whole=True)

    def eps(self, eps_normalized: float) -> float:
        """The gain for the network as given: ``eps_n / s_L``."""
        return eps_normalized / self.laplacian

    def taps(self, taps_normalized):
        """Controller taps for the plant as given: ``K_n / s_P``."""
        return np.asarray(taps_normalized) / self.plant


def _rescaled(net: Network, d: np.ndarray, L, whole: bool,
              inputs: np.ndarray | None = None) -> Network:
    """``net`` with every agent's outputs scaled per channel (``C -> diag(d) C``, residues
    ``diag(d) N``; with ``inputs`` ``e`` its inputs too, ``B -> B diag(e)``, residues ``N
    diag(e)``) and Laplacian ``L``; ``whole`` (one factor ``c`` for every output
    channel): the nonlinear and stable parts' outputs too (``c Delta``), which keeps the
    loop."""
    c = float(d[0])
    e = np.ones(net.m) if inputs is None else inputs
    agents = []
    for a in net.agents:
        p = a.persistent
        pn = replace(p, C=d[:, None] * p.C, B=p.B * e[None, :],
                     residues=[d[:, None] * N * e[None, :] for N in p.residues])
        nl, lin = a.nonlinear, a.stable
        if whole:
            nl = None if nl is None else ScaledNonlinearity(nl, c)
            lin = None if lin is None else lin.scaled(c)
        agents.append(Agent(a.name, pn, nl, a.x0, lin))
    return Network(agents, L, net.clusters, name=net.name, meta=net.meta, dt=net.dt)


#: Newton steps of :func:`_sinkhorn` and its tolerance (row and column sums of squares
#: equal to this, relative). Plain Sinkhorn sweeps took more than 2000 on ``[[1, 1], [3e-3,
#: 1]]`` (a tester's network, then left with its inputs unbalanced); Newton on the convex
#: dual converges quadratically wherever the scaling exists (total support). A pattern
#: without it (one triangular pattern in every agent) takes the log least-squares scaling
#: (:func:`_log_balance`).
SINKHORN_STEPS = 200
SINKHORN_TOL = 1e-13


@dataclass(frozen=True)
class ChannelBalance:
    """Channels in balanced units: outputs ``y_b = D y``, inputs ``u = E u_b`` (``D =
    diag(outputs)``, ``E = diag(inputs)``), so that the residues are ``D N E``.

    Outputs or inputs measured in other units per channel (``y_k`` in mm, ``y_l`` in km)
    scale the rows or the columns of every residue, ``N -> S N T``. The diversity does not
    change (common diagonal factors, :func:`phasesync._alignment._balance`), but the
    aligner that a design applies as its controller does: the mode matrices ``L (x) N_i
    K`` are those of the balanced channels only for ``K = E K_b D`` (``N K = D^{-1} (N_b
    K_b) D``, a similarity), while ``N K`` for the congruent aligner has its eigenvalues
    spread by ``D^2``: the radius went to 1 (0.99999999808 instead of 0.99928 with one
    output of the paper's network in units 1000x smaller; at 10^6 no aligner passed its
    recheck). With one input in units 10^6 larger, r = 0.995277 against 0.994898 on a
    tester's 12-agent network. The closed loop in state space is the same for ``(D C_i,
    B E, K_b)`` and ``(C_i, B, E K_b D)``, so every stage runs on the balanced channels,
    the certificates included (the radius of that same loop; the small gain of ``E T_b
    D``, the nonlinear parts' injections and inputs in the units as given,
    :func:`phasesync._loop.small_gain_system`), and the controllers and aligners are
    mapped back with :meth:`taps` (a test recomputes the radius from the mapped
    controllers on the network as given). The factors are those of the Sinkhorn scaling
    (unique for a pattern of total support; a pattern without it, ``method = "log least
    squares"``, takes the least-squares scaling of the logarithms of its entries, unique
    too), so every change of units gives the same balanced network, up to rounding, and
    the same design.

    The channels are always balanced: an earlier rule left channels within 2x of each
    other as given, so that a change of units that crossed the 2x line changed the design
    (the paper's network: r = 0.986176 as given, 0.987088 with output 1 doubled, 0.987077
    beyond). Balanced, the paper's design gives one radius in any units; on six
    generated networks of 8 and 12 agents the balanced radius was better on four, worse
    on two (by 3.7e-4 at most).
    """

    outputs: tuple
    inputs: tuple
    method: str = "sinkhorn"

    @property
    def trivial(self) -> bool:
        """No channel is rescaled."""
        return all(f == 1.0 for f in self.outputs + self.inputs)

    def normalize(self, net: Network) -> Network:
        """The network with balanced channels: ``C_i -> D C_i``, ``B_i -> B_i E``,
        residues ``D N E``; the nonlinear and stable parts are kept as they are (their
        inputs and outputs stay in the units as given: the small gain scales the loop
        they see, see the class notes)."""
        if self.trivial:
            return net
        return _rescaled(net, np.asarray(self.outputs, dtype=float), net.L,
                             whole=False, inputs=np.asarray(self.inputs, dtype=float))

    def taps(self, taps_balanced):
        """Controller taps (or aligners) for the channels as given: ``E K_b D``."""
        T = np.asarray(taps_balanced)
        if self.trivial:
            return T
        return np.asarray(self.inputs, dtype=float)[:, None] * T * np.asarray(
            self.outputs, dtype=float)

    @property
    def scales(self) -> tuple[np.ndarray, np.ndarray]:
        """``(D, E)`` diagonals, for the small-gain loop ``E T_b D``."""
        return np.asarray(self.outputs, dtype=float), np.asarray(self.inputs, dtype=float)


def _sinkhorn(S: np.ndarray):
    """``(d, e)`` with ``diag(d) S diag(e)`` of equal row and column sums of squares (row
    sums 1, column sums ``rows / columns``), or ``None`` where no such scaling exists.

    The Sinkhorn scaling of ``A = S * S`` minimises the convex ``f(u, v) = sum_ij A_ij
    e^(u_i + v_j) - sum_i u_i - (rows / columns) sum_j v_j`` (``d^2 = e^u``, ``e^2 =
    e^v``); Newton's method with a backtracking line search (the minimum-norm step: the
    Hessian is singular along ``u + c, v - c`` and, for a block pattern, per block). A
    pattern without total support has no minimiser (:func:`channel_balance` does not
    call it there); ``None`` if the steps do not converge.
    """
    A = S * S
    nr, nc = A.shape
    target = np.concatenate([np.ones(nr), np.full(nc, nr / nc)])
    x = np.zeros(nr + nc)

    def parts(x):
        P = A * np.exp(x[:nr, None] + x[None, nr:])
        return P, float(P.sum() - target @ x)

    P, f = parts(x)
    for _ in range(SINKHORN_STEPS):
        sums = np.concatenate([P.sum(axis=1), P.sum(axis=0)])
        g = sums - target
        if np.abs(g).max() <= SINKHORN_TOL * target.max():
            return np.exp(x[:nr] / 2), np.exp(x[nr:] / 2)
        H = np.block([[np.diag(sums[:nr]), P], [P.T, np.diag(sums[nr:])]])
        step = np.linalg.lstsq(H, -g, rcond=None)[0]
        t = 1.0
        while t > 1e-12:
            P_new, f_new = parts(x + t * step)
            if np.isfinite(f_new) and f_new <= f + 1e-4 * t * float(g @ step):
                break
            t /= 2
        else:
            return None
        x, P, f = x + t * step, P_new, f_new
        if not np.all(np.isfinite(x)) or np.abs(x).max() > 700:
            return None
    return None


def _total_support(Z: np.ndarray) -> bool:
    """Every nonzero of the square boolean pattern ``Z`` lies on a positive diagonal (a
    perfect matching through it): where the Sinkhorn scaling exists (Sinkhorn and Knopp,
    1967). One bipartite matching per nonzero (``m <= 40`` channels: a few ms)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    n = Z.shape[0]
    if Z.shape[1] != n:
        return False
    for i, j in zip(*np.nonzero(Z), strict=True):
        rest = np.delete(np.delete(Z, i, axis=0), j, axis=1)
        if n > 1 and (maximum_bipartite_matching(csr_matrix(rest.astype(np.int8)),
                                                 perm_type="column") < 0).any():
            return False
    return True


def _log_balance(S: np.ndarray):
    """``(d, e)`` minimising ``sum (log(d_i S_ij e_j))^2`` over the nonzero entries (a
    linear least-squares problem: it always has a solution, and the balanced entries
    ``d_i S_ij e_j`` are the same for every solution and every diagonal change of units
    ``S -> T S W``): the scaling of a pattern without total support."""
    nr, nc = S.shape
    ii, jj = np.nonzero(S)
    M = np.zeros((ii.size, nr + nc))
    M[np.arange(ii.size), ii] = 1.0
    M[np.arange(ii.size), nr + jj] = 1.0
    x = np.linalg.lstsq(M, -np.log(S[ii, jj]), rcond=None)[0]
    return np.exp(x[:nr]), np.exp(x[nr:])


def channel_balance(net: Network) -> ChannelBalance:
    """:class:`ChannelBalance` of ``net``: the Sinkhorn factors of the channels' largest
    residue entries (``S_kl = max |N_kl|`` over agents and modes), normalized so that the
    smallest output factor is 1 and the largest residue entry is kept. A pattern without total
    support (every agent's residues triangular alike) takes the least-squares scaling of
    the logarithms of its nonzero entries instead (:func:`_log_balance`); a channel whose
    residues all vanish is kept as it is.

    Raises
    ------
    PhaseSyncError
        The output or input channels span more than :data:`MAX_SPREAD` (no
        double-precision design).

    Examples
    --------
    >>> import phasesync as ps
    >>> b = channel_balance(ps.paper_network())
    >>> [round(f, 4) for f in b.outputs], [round(f, 4) for f in b.inputs]
    ([1.4288, 1.0], [0.9842, 1.9895])
    """
    m = net.m
    S = np.zeros((m, m))
    for a in net.agents:
        for N in a.persistent.residues:
            S = np.maximum(S, np.abs(N))
    ones = tuple(1.0 for _ in range(m))
    rows, cols = S.max(axis=1), S.max(axis=0)
    for what, v in (("output", rows), ("input", cols)):
        if np.count_nonzero(v) >= 2:
            _spread(v, f"{what} channels' largest residue entries", net.name)
    live_r, live_c = rows > 0, cols > 0
    if m < 2 or not live_r.any():
        return ChannelBalance(ones, ones)
    live = S[np.ix_(live_r, live_c)]
    # the log least-squares scaling first: the Sinkhorn scaling of a pattern of total
    # support from there (Newton's steps were lost in rounding on diag(1, 1e-18))
    d0, e0 = _log_balance(live)
    found, method = None, "log least squares"
    if _total_support(live > 0):
        found = _sinkhorn(d0[:, None] * live * e0[None, :])
    if found is not None:
        d0, e0, method = d0 * found[0], e0 * found[1], "sinkhorn"
    else:
        logger.info("channel balance: the residues' pattern has no total support, or its "
                    "Sinkhorn scaling did not converge: the log least-squares scaling")
    d, e = np.ones(m), np.ones(m)
    d[live_r], e[live_c] = d0, e0
    d /= d[live_r].min()
    e *= S.max() / (d[:, None] * S * e[None, :]).max()
    return ChannelBalance(tuple(float(f) for f in d), tuple(float(f) for f in e), method)


def _spread(values: np.ndarray, what: str, name: str, label=None) -> float:
    """The largest of ``values > 0``; refused when they span more than
    :data:`MAX_SPREAD` (``label(k)`` names entry ``k`` in the message)."""
    idx = np.flatnonzero(values > 0)
    if idx.size == 0:
        return 1.0
    k_hi, k_lo = idx[np.argmax(values[idx])], idx[np.argmin(values[idx])]
    hi, lo = float(values[k_hi]), float(values[k_lo])
    if hi / lo > MAX_SPREAD:
        at = ((lambda k: "") if label is None else (lambda k: f" at {label(k)}"))
        raise PhaseSyncError(f"network {name!r}: the {what} span {hi / lo:.1e} (from {lo:.3g}"
                             f"{at(k_lo)} to {hi:.3g}{at(k_hi)}); beyond {MAX_SPREAD:.0e} no "
                             "double-precision design can represent them: rescale or drop "
                             "the smallest")
    return hi


def unit_scaling(net: Network) -> UnitScaling:
    """Scales of ``net`` (see the module notes).

    Raises
    ------
    PhaseSyncError
        The nonzero weights, or the residue sizes of the agents, span more than
        :data:`MAX_SPREAD`.

    Examples
    --------
    >>> import phasesync as ps
    >>> s = unit_scaling(ps.paper_network())
    >>> s.laplacian, round(s.plant, 4)
    (10.0, 33.5595)
    """
    L: Any = net.L
    rows, cols, weights = laplacian_edges(L)
    names = [a.name for a in net.agents]
    _spread(weights, "edge weights", net.name,
            lambda k: f"the edge {names[cols[k]]!r} -> {names[rows[k]]!r}")
    diag = np.asarray(L.diagonal()).astype(float)
    s_L = float(diag.max()) if diag.size and diag.max() > 0 else 1.0
    modes = [(a.name, mode_label(w)) for a in net.agents for w in a.persistent.omegas]
    sizes = np.array([float(np.max(np.abs(N))) for a in net.agents for N in a.persistent.residues])
    s_P = _spread(sizes, "residue sizes", net.name,
                  lambda k: f"agent {modes[k][0]!r}, mode {modes[k][1]}")
    return UnitScaling(s_L, s_P)
