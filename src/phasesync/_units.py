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
           "OutputBalance", "output_balance"]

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


def _with_outputs(net: Network, d: np.ndarray, L, whole: bool) -> Network:
    """``net`` with every agent's outputs scaled per channel (``C -> diag(d) C``, residues
    ``diag(d) N``) and Laplacian ``L``; ``whole`` (one factor ``c`` for every channel):
    the nonlinear and stable parts' outputs too (``c Delta``), which keeps the loop."""
    c = float(d[0])
    agents = []
    for a in net.agents:
        p = a.persistent
        pn = replace(p, C=d[:, None] * p.C, residues=[d[:, None] * N for N in p.residues])
        nl, lin = a.nonlinear, a.stable
        if whole:
            nl = None if nl is None else ScaledNonlinearity(nl, c)
            lin = None if lin is None else lin.scaled(c)
        agents.append(Agent(a.name, pn, nl, a.x0, lin))
    return Network(agents, L, net.clusters, name=net.name, meta=net.meta, dt=net.dt)


#: Output channels whose residue rows spread by more than this factor are balanced
#: (:func:`output_balance`); below, the outputs are used as given. A tester found the
#: paper's network (rows 24 and 34) slowed from r = 0.99928 to 0.99998 with one channel
#: in units 22x smaller and unbalanced at 16: within a factor 2 that remains possible.
OUTPUT_SPREAD = 2.0


@dataclass(frozen=True)
class OutputBalance:
    """Outputs in balanced units ``y_b = D y``, ``D = diag(d)`` (one factor per output
    channel: the largest residue entry of every channel made that of the largest).

    Outputs measured in other units per channel (``y_k`` in mm, ``y_l`` in km) scale the
    rows of every residue, ``N -> S N``. The diversity does not change (a common left
    factor, :func:`phasesync._alignment._balance`), but the aligner that a design applies
    as its controller does: the mode matrices ``L (x) N_i K`` are those of the balanced
    outputs only for ``K = K_b D`` (``N K = D^{-1} (N_b K_b) D``, a similarity), while
    ``N K`` for the congruent aligner has its eigenvalues spread by ``D^2``: the radius
    went to 1 (0.99999999808 instead of 0.99928 with one output of the paper's network in
    units 1000x smaller; at 10^6 no aligner passed its recheck). The closed loop in state
    space is the same for ``(D C_i, K_b)`` and ``(C_i, K_b D)``, so every stage runs on
    the balanced outputs, the certificates included (the radius of that same loop; the
    small gain with the nonlinear parts' injections scaled back to the units as given,
    :func:`phasesync._loop.small_gain_system`), and the controllers and aligners are
    mapped back with :meth:`taps` (a test recomputes the radius from the mapped
    controllers on the network as given). Channels are balanced only when they spread
    by more than :data:`OUTPUT_SPREAD`: every such change of units gives the same
    balanced network, up to rounding.
    """

    factors: tuple

    @property
    def trivial(self) -> bool:
        """No channel is rescaled."""
        return all(f == 1.0 for f in self.factors)

    def normalize(self, net: Network) -> Network:
        """The network with balanced outputs: ``C_i -> D C_i``, residues ``D N``; the
        nonlinear and stable parts are kept as they are (their outputs stay in the units
        as given: the small gain scales their injections, see the class notes)."""
        if self.trivial:
            return net
        return _with_outputs(net, np.asarray(self.factors, dtype=float), net.L, whole=False)

    def taps(self, taps_balanced):
        """Controller taps (or aligners) for the outputs as given: ``K_b D``."""
        T = np.asarray(taps_balanced)
        return T if self.trivial else T * np.asarray(self.factors, dtype=float)


def output_balance(net: Network) -> OutputBalance:
    """:class:`OutputBalance` equilibrating the largest residue entry of every output
    channel over agents and modes; trivial when they spread by less than
    :data:`OUTPUT_SPREAD` (a channel whose residues all vanish is kept as it is).

    Raises
    ------
    PhaseSyncError
        The channels span more than :data:`MAX_SPREAD` (no double-precision design).

    Examples
    --------
    >>> import phasesync as ps
    >>> output_balance(ps.paper_network()).trivial
    True
    """
    rows = np.zeros(net.m)
    for a in net.agents:
        for N in a.persistent.residues:
            rows = np.maximum(rows, np.abs(N).max(axis=1))
    pos = rows[rows > 0]
    if pos.size >= 2:
        _spread(pos, "output channels' largest residue entries", net.name)
    if pos.size < 2 or pos.max() <= OUTPUT_SPREAD * pos.min():
        return OutputBalance(tuple(1.0 for _ in range(net.m)))
    d = np.where(rows > 0, pos.max() / np.where(rows > 0, rows, 1.0), 1.0)
    return OutputBalance(tuple(float(f) for f in d))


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
