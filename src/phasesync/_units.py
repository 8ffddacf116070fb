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

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ._agents import Agent, mode_label
from ._graph import laplacian_edges
from ._network import Network
from .errors import PhaseSyncError

__all__ = ["UnitScaling", "ScaledNonlinearity", "unit_scaling", "MAX_SPREAD",
           "ChannelBalance", "channel_balance"]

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
        return _with_outputs(net, np.full(net.m, 1.0 / self.plant), net.L / self.laplacian,
                             whole=True)

    def eps(self, eps_normalized: float) -> float:
        """The gain for the network as given: ``eps_n / s_L``."""
        return eps_normalized / self.laplacian

    def taps(self, taps_normalized):
        """Controller taps for the plant as given: ``K_n / s_P``."""
        return np.asarray(taps_normalized) / self.plant


def _with_outputs(net: Network, d: np.ndarray, L, whole: bool,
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


#: Sinkhorn sweeps of :func:`channel_balance` and their tolerance (row and column sums
#: equal to this, relative); a pattern without total support (a triangular one) does not
#: converge, and its outputs are balanced alone by their largest entries.
SINKHORN_SWEEPS = 2000
SINKHORN_TOL = 1e-14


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
    (unique for a pattern of total support), so every change of units gives the same
    balanced network, up to rounding, and the same design.

    The channels are always balanced: an earlier rule left channels within 2x of each
    other as given, so that a change of units that crossed the 2x line changed the design
    (the paper's network: r = 0.986176 as given, 0.987088 with output 1 doubled, 0.987077
    beyond). Balanced, the paper's design gives r = 0.985756 in any units; on six
    generated networks of 8 and 12 agents the balanced radius was better on four, worse
    on two (by 3.7e-4 at most).
    """

    outputs: tuple
    inputs: tuple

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
        return _with_outputs(net, np.asarray(self.outputs, dtype=float), net.L,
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
    """``(d, e)`` with ``diag(d) S diag(e)`` of equal row and column sums of squares
    (Sinkhorn-Knopp on ``S * S``; row sums 1 and column sums ``rows / columns`` for a
    rectangular ``S``), or ``None`` when the sweeps do not converge (no total
    support)."""
    A = S * S
    r = np.ones(A.shape[0])
    c = np.ones(A.shape[1])
    target = A.shape[0] / A.shape[1]
    for _ in range(SINKHORN_SWEEPS):
        c = target / (A.T @ r)
        r = 1.0 / (A @ c)
        rows = (r[:, None] * A * c[None, :]).sum(axis=1)
        cols = (r[:, None] * A * c[None, :]).sum(axis=0)
        if np.ptp(rows) <= SINKHORN_TOL * rows.mean() and \
                np.ptp(cols) <= SINKHORN_TOL * cols.mean():
            return np.sqrt(r), np.sqrt(c)
    return None


def channel_balance(net: Network) -> ChannelBalance:
    """:class:`ChannelBalance` of ``net``: the Sinkhorn factors of the channels' largest
    residue entries (``S_kl = max |N_kl|`` over agents and modes), normalized so that the
    smallest output factor is 1 and the largest residue entry is kept. A pattern without total
    support (every agent's residues triangular alike) balances its outputs alone by their
    largest entries; a channel whose residues all vanish is kept as it is.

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
    found = _sinkhorn(S[np.ix_(live_r, live_c)])
    d, e = np.ones(m), np.ones(m)
    if found is None:  # no total support: the outputs by their largest entries
        d[live_r] = rows[live_r].max() / rows[live_r]
    else:
        d[live_r], e[live_c] = found
        d /= d[live_r].min()
        e *= S.max() / (d[:, None] * S * e[None, :]).max()
    return ChannelBalance(tuple(float(f) for f in d), tuple(float(f) for f in e))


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
