"""Synthesis (Sec. V) as a pipeline of stages, each a function from one record to the next.

    analyze_graph -> check_conditions -> select_aligners -> tune (controllers and gain)
                  -> certify -> simulate                      => Design

* :func:`check_conditions` evaluates Theorems 1-3 term by term (certified diversity
  brackets) and picks the architecture (``auto``: the first of uniform, component-wise,
  4C whose condition is certified: the fewest controllers);
* :func:`select_aligners` picks, per mode and controller group, an aligner ``K_l`` whose
  recomputed phases lie in ``[-beta + margin, beta - margin]``, ``beta = pi/2 - phi_ess``
  (the proof of Theorem 1, eq. (10));
* :func:`tune` interpolates real FIR controllers ``K_g(e^{j w_l}) = e^{j w_l} K_{l,g}``
  (Sec. V), scales the modes by their mode matrices and searches the gain on the exact
  spectral radius of the disagreement dynamics, block by block (:mod:`phasesync._search`,
  :mod:`phasesync._loop`): its cost grows with the number of controllers and a dozen
  evaluations, not with a dense closed loop per candidate;
* :func:`certify` proves the result: the spectral radius of the disagreement dynamics
  (with the residual of the removed persistent modes and of the Ritz pairs) and, with
  nonlinear parts, the small-gain bound ``max_i gamma_i ||T||_inf < 1`` with a proven
  upper bound of ``||T||_inf`` (:mod:`phasesync._hinf`), reducing the gain until it holds;
* :func:`design` runs the stages and returns a frozen :class:`Design` with an
  :class:`~phasesync._outcome.Outcome` (``throw=False``: a failed design is returned, not
  raised).
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ._agents import mode_label
from ._analysis import GraphAnalysis, analyze_graph
from ._arcs import ARC_CENTRES, ARC_METHOD, PEAK_WIDTH, loop_transfer, probe, sweep
from ._clustering import ClusterCheck, Clustering
from ._conditions import ARCHITECTURES, Conditions, evaluate_conditions
from ._controllers import FIRController
from ._hinf import HinfBracket, hinf_below, hinf_norm
from ._loop import (
    DENSE_STATES,
    AgentSide,
    RadiusResult,
    agent_side,
    component_loops,
    component_small_gain_systems,
    disagreement_radius,
)
from ._machine import physical_memory
from ._network import Network, require_network
from ._outcome import Outcome
from ._progress import bar as progress_bar
from ._progress import report_progress
from ._search import GainSearch, balanced_aligner, max_phase, mode_spectrum_max
from ._simulate import SimulationResult, simulate
from ._threads import blas_single_thread, single_threaded, threads_now
from ._tolerances import is_real_mode
from ._units import ChannelBalance, UnitScaling, channel_balance, unit_scaling
from ._validate import as_count
from .errors import DesignError, PhaseSyncError, SolverError

__all__ = ["interpolate_fir", "ConditionReport", "AlignerChoice", "GainChoice",
           "ComponentGain", "SmallGain", "Certificate", "Design", "design", "check_conditions",
           "select_aligners", "tune", "polish", "certify", "settling_steps",
           "controller_radius"]

logger = logging.getLogger("phasesync")

SETTLE_LEVEL = 1e-3
#: Phase margin kept inside the allowed sector by the chosen aligners (radians).
PHASE_MARGIN = 0.05
#: Closed loops up to this many states get the wider search and the linear interval.
SMALL_LOOP = 400
#: Halvings of the gain, at most, in the search for a certified one (:func:`certify`).
HALVINGS = 12
#: Bisection steps for the largest certified gain once a halving certifies.
BISECT_STEPS = 6
#: Iterations of the polish of a small design (it stops earlier when its trust region
#: closes; the result does not depend on the machine's speed or load).
POLISH_ITERATIONS = 1000
#: A safety limit on the polish's wall-clock time (seconds), far above its usual few.
POLISH_SAFETY_S = 120.0
#: The small-gain certificate is computed for loops up to this many states per
#: component by default (``small_gain_states`` lifts it): up to
#: :data:`BISECTION_STATES` by a dense Hamiltonian bracket, above by frequency arcs.
HINF_STATES = 8000
#: Seconds per cubed state of one Hamiltonian bracket, the estimate a refusal states
#: (this 2-core machine: 0.8 s at 444 states, 6.4-8.2 s at 994, 29 s at 1494).
HINF_SECONDS = 1.3e-8
#: Loops up to this many states are bracketed to 1e-6 (Hamiltonian bisection, 1.3 s at
#: 334 states); larger ones are tested at the one level ``LEVEL_FRACTION / gamma_j`` by
#: frequency arcs (:func:`phasesync._arcs.hinf_arcs`), whose cost grows with the cube of
#: the component's injection channels ``n_j m`` (five times fewer than its states for
#: the paper's agents with 3-tap controllers) instead of the states: at 1000 states 13 s
#: by the bisection, about 1 s by the arcs; at 3330, 122 s by the one-level Hamiltonian
#: test, 4.7-5.8 s by the arcs (this 2-core machine, one BLAS thread).
BISECTION_STATES = 400
#: ``gamma_j`` times the level of that test: the bound it proves, ``< 1``.
LEVEL_FRACTION = 0.999
#: Seconds per cubed channel of an arc sweep (this 2-core machine: 43-60 arcs, 4.7-5.8 s
#: at 666-668 channels).
ARC_SECONDS = 1.7e-8
#: Bytes per squared state the dense Hamiltonian bracket holds at its peak (real
#: ``2n x 2n`` Hamiltonians and their eigenvalue workspace, the complex Schur form), and
#: per squared channel an arc sweep holds (a dozen complex ``n_j m`` squares): a loop
#: whose estimate exceeds half the physical memory is refused whatever the limit.
HINF_BYTES = 192
ARC_BYTES = 200
#: Blocks up to this many states use dense eigenvalues in the search (ARPACK above);
#: the certificate uses dense ones up to ``phasesync._loop.DENSE_STATES``.
SEARCH_DENSE = 300
#: The same for the full search of small networks (longer FIRs, 14 states per agent):
#: their loops cluster many eigenvalues near the radius, where ARPACK restarted for ~1400
#: products, and dense solves made designs of 25 and 35 agents 20-30 % faster. On the
#: 3-tap loops of larger networks ARPACK stays faster (blocks of 333-500 states: 100
#: and 150 agents took 0.6 and 1.3 s longer with dense solves up to 500).
SMALL_SEARCH_DENSE = 500
#: ARPACK's relative tolerance in the gain search (the certificate's radius uses 1e-12):
#: the search compares radii that differ by 1e-6 and more; at N = 1000 its 30 radii took
#: 111,000 Arnoldi steps at 1e-12 (clustered moduli near the radius).
SEARCH_TOL = 1e-9
#: Candidates of the gain search whose coarse grid is refined (golden section), the best
#: by their coarse radius: 36 candidates of a 35-agent network took 540 dense
#: evaluations, 252 of them the coarse grids.
REFINED_CANDIDATES = 6
#: A radius evaluation of the gain search that takes this long (seconds) is logged, with
#: its count and the expected total: a 2000-agent 4C design sat silent in its search for
#: over 290 s.
SLOW_EVALUATION = 2.0


def settling_steps(r: float, level: float = SETTLE_LEVEL) -> float:
    """``ln(level) / ln(r)``: steps for the disagreement to decay by ``level`` (``inf`` when
    ``r >= 1``)."""
    if not np.isfinite(r) or r >= 1:
        return float("inf")
    if r <= 0:
        return 0.0
    return float(np.log(level) / np.log(r))


_real_mode = is_real_mode


def interpolate_fir(omegas, aligners: dict, n_taps: int | None = None) -> FIRController:
    """Real FIR ``K(z)`` with the interpolation conditions of Sec. V.

    Parameters
    ----------
    omegas : sequence of float
        Mode angles in ``[0, pi]``.
    aligners : dict ``omega -> (m, m) array``
        ``K_0`` and ``K_pi`` real, ``K_l`` complex.
    n_taps : int, optional
        Default ``N = #real modes + 2 #complex modes`` (the Lagrange interpolant). A
        longer FIR takes the minimum-norm taps meeting the same conditions (real, since
        the node set is conjugate-closed): smaller gain away from the modes.

    Returns
    -------
    FIRController
        ``K(z)`` is FIR, hence in RH-infinity.

    Examples
    --------
    >>> import numpy as np
    >>> K = interpolate_fir([0.0], {0.0: np.eye(2)})
    >>> np.allclose(K.evaluate(1.0), np.eye(2))
    True
    """
    nodes, targets = [], []
    for w in omegas:
        K = np.asarray(aligners[w], dtype=complex)
        p = np.exp(1j * w)
        if is_real_mode(w):
            nodes.append(p.real)
            targets.append(p.real * K.real)
        else:
            nodes += [p, np.conj(p)]
            targets += [p * K, np.conj(p * K)]
    z = np.asarray(nodes)
    N = z.size
    nt = N if n_taps is None else int(n_taps)
    if nt < N:
        raise DesignError(f"an FIR interpolant needs at least {N} taps; got {nt}")
    V = z[:, None] ** (-np.arange(nt))[None, :]
    T = np.stack(targets)  # (N, m, m)
    C = np.linalg.lstsq(V, T.reshape(N, -1), rcond=None)[0].reshape((nt,) + T.shape[1:])
    if np.abs(C.imag).max() > 1e-8 * max(1.0, np.abs(C).max()):
        raise DesignError("interpolation produced complex taps (nodes not conjugate-closed)")
    fir = FIRController(C.real)
    # the solve's error is relative to the largest target: aligners of very different
    # sizes across the modes (a residue of condition 1e9 asks for an aligner 1e9 times
    # another's) meet the small ones to 1e-8 of the largest, not of their own size; and
    # to the taps' own size, which modes close together make large (1e-4 rad apart: taps
    # 1e4 times the targets, met to 3e-8); the closed loop is certified on the taps as
    # they are
    scale = max(1.0, float(np.abs(T).max()), float(np.abs(C).sum(axis=0).max()))
    for zi, Ti in zip(z, T, strict=True):
        err = float(np.abs(fir.evaluate(zi) - Ti).max())
        if err > 1e-8 * scale:
            raise SolverError(
                f"FIR interpolation of the aligners: the controller misses its target at "
                f"the mode {mode_label(abs(float(np.angle(zi))))} by {err:.3g} (targets up to "
                f"{scale:.3g}; {nt} taps)")
    return fir


# -- records ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ConditionReport:
    """Stage 1: the solvability conditions.

    Attributes
    ----------
    tried : tuple of Conditions
        Architectures evaluated in the order of the choice.
    chosen : Conditions or None
        The architecture designed for (``None``: none holds).
    reason : str
        Why it was chosen (or why none was).
    others : tuple of Conditions
        Architectures evaluated only for comparison.
    clustering : Clustering or None
        The automatic clusters of 4C (when no labels were given and 4C was needed).
    cluster_check : ClusterCheck or None
        Why user-given clusters fail (with the automatic clustering offered).
    """

    tried: tuple
    chosen: Conditions | None
    reason: str
    others: tuple = ()
    clustering: Clustering | None = None
    cluster_check: ClusterCheck | None = None

    @property
    def all(self) -> tuple:
        """Every evaluated architecture."""
        return self.tried + self.others


@dataclass(frozen=True)
class AlignerChoice:
    """Stage 2: an aligner per ``(omega, group)``, with its recomputed phase.

    ``aligners[(w, g)]`` is the unit-scale aligner (before the mode scales of
    :class:`GainChoice`); ``max_phase[(w, g)] < allowed[(w, g)] = pi/2 - phi_ess``.
    """

    aligners: dict
    kind: str
    max_phase: dict
    allowed: dict


@dataclass(frozen=True)
class GainChoice:
    """Stage 3: controllers ``C_g = eps K_g`` and how the gain was chosen.

    Attributes
    ----------
    eps : float
        Common gain (group scales are inside ``controllers``).
    controllers : tuple of FIRController
        ``K_g(z)`` per group, unscaled by ``eps``.
    radius : float
        Spectral radius of the disagreement dynamics at ``eps`` (the search's value).
    kind : str
        Aligner kind and FIR length of the chosen candidate.
    mode_scales : dict
        ``(omega, group) -> scale`` applied to the aligner before interpolation.
    linear_max : float or None
        ``sup {e : r(e') < 1 for all e' in (0, e]}`` of the common gain (small loops).
    search : tuple
        Every candidate: ``(label, eps, radius)``.
    reason : str
    """

    eps: float
    controllers: tuple
    radius: float
    kind: str
    mode_scales: dict
    linear_max: float | None
    search: tuple
    reason: str


@dataclass(frozen=True)
class ComponentGain:
    """The small-gain term of one strongly connected component ``j``: ``gamma_j`` (the
    largest gain bound of its agents) and the bracket of ``||T_jj||_inf`` (its own loop,
    :func:`phasesync._loop.component_small_gain_systems`); ``hinf`` is ``None`` for a
    component without nonlinear parts (``gamma_j = 0``: nothing to bound)."""

    component: int
    agents: int
    states: int
    gamma: float
    hinf: HinfBracket | None

    @property
    def bound(self) -> float:
        """``gamma_j ||T_jj||_inf`` upper bound."""
        return 0.0 if self.hinf is None else self.gamma * self.hinf.upper


@dataclass(frozen=True)
class SmallGain:
    """The small-gain certificate for the nonlinear parts (Lemma 1), per component.

    The map ``T`` from the nonlinear parts' outputs to their inputs is block lower
    triangular in the Frobenius order, a cascade of the components' own loops ``T_jj``
    coupled by stable blocks (the linear certificate). The loop with the block-diagonal
    ``Delta`` is finite-gain stable when ``gamma_j ||T_jj||_inf < 1`` for every ``j``:
    close the root's loop (small gain), then each follower's, driven by the stable
    coupling of finite-gain signals. Lemma 1's whole-loop test ``max_i gamma_i
    ||T||_inf < 1`` implies it (``T_jj`` is a compression of ``T`` and ``gamma_j <=
    max_i gamma_i``), so it is never harder, and it costs a dense test per component
    instead of one of the whole loop.

    ``holds`` is ``True`` when every ``gamma_j * hinf_j.upper < 1`` (proven upper
    bounds), ``False`` when some ``gamma_j * hinf_j.lower >= 1``, ``None`` when not
    computed or undecided (``reason``). ``gamma`` and ``hinf`` are those of the binding
    component (the largest ``gamma_j ||T_jj||_inf``), ``per_component`` all of them.
    """

    gamma: float
    hinf: HinfBracket | None
    holds: bool | None
    eps: float
    reason: str = ""
    method: str = ("per strongly connected component (cascade): Hamiltonian bisection up "
                   f"to {BISECTION_STATES} loop states (the root's persistent modes "
                   "removed), frequency arcs at the level above")
    tolerance: float = 1e-6
    per_component: tuple[ComponentGain, ...] = ()

    @property
    def bound(self) -> float | None:
        """``max_j gamma_j ||T_jj||_inf`` upper bound (``< 1`` certifies; 0 when every
        gain bound is 0, ``None`` when not computed)."""
        if self.hinf is None:
            return 0.0 if self.holds else None
        return self.gamma * self.hinf.upper


@dataclass(frozen=True)
class Certificate:
    """Stage 4: what is proven about the designed controllers."""

    radius: RadiusResult
    small_gain: SmallGain | None
    eps: float
    lowered_from: float | None = None  # the search's eps, when the small gain needed less
    bound_at_fastest: float | None = None  # gamma ||T||_inf upper bound there
    halvings: int = 0  # gains tried below eps without a certificate (eps kept)
    screened: bool = False  # the lower gains screened (_screened_gain) before a full test

    @property
    def reason(self) -> str:
        """Why ``eps`` differs from the gain search's (empty when it does not), or that
        no lower gain certified it."""
        if self.halvings:
            return (f"kept at the fastest eps: {self.halvings} halvings of it reached no "
                    "small-gain certificate either")
        if self.lowered_from is None:
            return ""
        b = ("" if self.bound_at_fastest is None
             else f" (max_j gamma_j ||T_jj||_inf <= {self.bound_at_fastest:.4g})")
        if self.small_gain is None or not self.small_gain.holds:
            return (f"lowered from eps = {self.lowered_from:.6g}{b} by halvings without reaching "
                    "a small-gain certificate")
        how = (" (each lower gain screened first: one Hamiltonian test at the level of "
               "each component the bracket bounds, and the peaks where frequency-arc tests "
               "had failed; the full test at the gain kept)" if self.screened else "")
        return (f"lowered from the fastest eps = {self.lowered_from:.6g}, where the small-gain "
                f"bound does not certify{b}, to the fastest certified gain found by halving "
                f"and {BISECT_STEPS} bisection steps{how}")

    @property
    def synchronizes(self) -> bool:
        """The linear network synchronizes: ``r < 1``, the persistent modes are where they
        must be (residual ``< 1e-6``), and the radius stays below 1 with its rounding
        allowance (:attr:`radius_upper`): the persistent eigenvalues are exact on the unit
        circle, so how far they moved witnesses the rounding (a residue of condition 1e9:
        r = 1 - 4.5e-10 beside a residual of 9e-10), and the condition numbers of the
        other eigenvalues amplify it (a residue 1e12: 1 - r = 3.3e-16 from rounding
        alone, the exact gap 2e-26, beside a residual of 1.6e-16)."""
        rad = self.radius
        return bool(rad.radius < 1 and rad.mode_residual < 1e-6 and rad.converged
                    and self.radius_upper < 1)

    @property
    def radius_upper(self) -> float:
        """The radius plus its rounding allowance: the larger of the eigenvalue condition
        bound (:attr:`phasesync._loop.RadiusResult.upper`) and ``r`` plus the persistent
        modes' residual."""
        rad = self.radius
        return max(rad.upper if rad.upper is not None else rad.radius,
                   rad.radius + rad.mode_residual)

    @property
    def settling(self) -> float:
        """``ln(1e-3) / ln(r)``."""
        return settling_steps(self.radius.radius)

    @property
    def outcome(self) -> Outcome:
        """``CERTIFIED`` (linear and, with nonlinear parts, small gain), ``NOT_CERTIFIED``
        (linear only), ``FAILED`` (the linear network does not synchronize)."""
        if not self.synchronizes:
            return Outcome.FAILED
        if self.small_gain is None or self.small_gain.holds:
            return Outcome.CERTIFIED
        return Outcome.NOT_CERTIFIED


@dataclass(frozen=True)
class Design:
    """The result of :func:`design`: every stage's record (frozen).

    ``outcome`` / ``message`` say how far it got; with ``throw=False`` a design whose
    conditions fail is returned with ``outcome = INFEASIBLE`` and only the first stages.
    ``scaling``: the network's units (:class:`phasesync._units.UnitScaling`); ``balance``:
    the per-channel balance of outputs and inputs the linear stages ran on, ``None`` when
    the channels were used as given (:class:`phasesync._units.ChannelBalance`).
    """

    network: Network
    analysis: GraphAnalysis
    conditions: ConditionReport
    aligners: AlignerChoice | None
    gain: GainChoice | None
    certificate: Certificate | None
    simulation: SimulationResult | None
    simulation_linear: SimulationResult | None
    outcome: Outcome
    message: str
    timings: dict = field(default_factory=dict)
    reference: dict | None = None
    seed: int = 0
    scaling: UnitScaling | None = None
    search: bool = True
    balance: ChannelBalance | None = None

    # -- conveniences (read-only views of the records) --------------------------------
    @property
    def warning(self) -> str | None:
        """Why a design that is certified is still of little use (it converges very
        slowly, is not proven to converge, or its simulation overflowed or did not
        synchronize), or ``None``; :func:`design` also logs it as a warning. (It was in
        the CLI's output and the report only: through the API a certified design with
        r = 1 - 2e-12, 3.4e12 steps to settle, came back without a word.)"""
        return usefulness_warning(self)

    @property
    def architecture(self) -> str | None:
        """The chosen architecture."""
        c = self.conditions.chosen
        return None if c is None else c.architecture

    @property
    def groups(self) -> tuple:
        """Controller groups of the chosen architecture."""
        c = self.conditions.chosen
        return () if c is None else c.groups

    @property
    def controllers(self) -> tuple:
        """``K_g(z)`` per group (unscaled)."""
        return () if self.gain is None else self.gain.controllers

    @property
    def eps(self) -> float | None:
        """The certified common gain."""
        return None if self.certificate is None else self.certificate.eps

    @property
    def radius(self) -> float:
        """Certified spectral radius of the disagreement dynamics."""
        return float("nan") if self.certificate is None else self.certificate.radius.radius

    @property
    def settling(self) -> float:
        """Settling steps of the certified radius."""
        return float("inf") if self.certificate is None else self.certificate.settling

    @property
    def verified_linear(self) -> bool:
        """The linear network synchronizes (certified)."""
        return bool(self.certificate is not None and self.certificate.synchronizes)

    @property
    def certified_nonlinear(self) -> bool | None:
        """Small-gain certificate: ``True``/``False``, ``None`` without nonlinear parts or
        when it was not computed."""
        if self.certificate is None or self.certificate.small_gain is None:
            return None
        return self.certificate.small_gain.holds

    def taps_as_applied(self, g: int) -> NDArray:
        """Taps of group ``g`` with ``eps`` included (``u_i = sum_k C_k z^-k e_i``).

        Raises
        ------
        DesignError
            The design has no controllers (its conditions failed), or ``g`` is not one
            of its groups.
        """
        ctrls = self.controllers
        if self.eps is None or not ctrls:
            raise DesignError(f"the design has no controllers: {self.message.splitlines()[0]}")
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or not \
                0 <= g < len(ctrls):
            raise DesignError(f"group {g!r}: the design has groups 0 to {len(ctrls) - 1}")
        return self.eps * ctrls[g].taps

    def controllers_as_applied(self) -> dict:
        """``{group: FIRController}`` with ``eps`` included."""
        return {g: FIRController(self.taps_as_applied(g)) for g in range(len(self.groups))}

    def records(self) -> tuple[AlignerChoice, GainChoice, Certificate, SimulationResult,
                               SimulationResult]:
        """``(aligners, gain, certificate, simulation, simulation_linear)`` of a design
        that got past its conditions (raises :class:`DesignError` for one that did not)."""
        if (self.aligners is None or self.gain is None or self.certificate is None
                or self.simulation is None or self.simulation_linear is None):
            raise DesignError(f"the design has no controllers: {self.message.splitlines()[0]}")
        return (self.aligners, self.gain, self.certificate, self.simulation,
                self.simulation_linear)

    def controllers_to_control(self, dt=None, form: str = "tf") -> dict:
        """``{group: system}``: the controllers as applied, as python-control systems
        (see :func:`phasesync._interop.controllers_to_control`)."""
        from ._interop import controllers_to_control

        return controllers_to_control(self, dt, form)

    def closed_loop(self, dt=None):
        """The linear closed-loop network as a python-control ``StateSpace``.

        Its dense eigenvalues include the persistent (synchronized) modes, and where the
        radius is attained by a cluster of ill-conditioned eigenvalues (condition 1e10
        on a tester's polished 4C design) they can read up to ``1e-7`` above
        :attr:`Certificate.radius_upper`: the certificate works on each component's
        loop with the synchronized subspace removed (cross-checked there to 1e-15 in 60
        digits)."""
        from ._interop import closed_loop

        return closed_loop(self, dt)

    def group_index(self) -> NDArray:
        """Controller group of every agent."""
        idx = np.zeros(self.network.n, dtype=int)
        for g, grp in enumerate(self.groups):
            idx[list(grp.agents)] = g
        return idx

    def aligner_as_applied(self, w: float, g: int) -> NDArray:
        """The aligner the controller of group ``g`` interpolates at mode ``w``."""
        al, gain, *_ = self.records()
        return gain.mode_scales[(w, g)] * al.aligners[(w, g)]

    def aligned_residue(self, w: float, g: int, i: int) -> NDArray:
        """Agent ``i``'s residue at mode ``w`` aligned by group ``g``'s aligner as applied,
        in the balanced output units: ``D N_i K D^-1`` (``D`` the output factors of
        :attr:`balance`; ``N_i K`` when the channels are used as given). This is the
        matrix whose phases the design certifies (``N_b K_b`` of the balanced residues
        ``D N_i E`` and aligner ``K_b = E^-1 K D^-1``); ``N_i K`` is similar to it (the
        same eigenvalues and loop) but its numerical range, and so its phases, are those
        of other units."""
        M = self.network.agents[i].persistent.residue(w) @ self.aligner_as_applied(w, g)
        if self.balance is None:
            return M
        d = np.asarray(self.balance.outputs, dtype=float)
        return d[:, None] * M / d[None, :]


# -- stage 1 ----------------------------------------------------------------------------
def check_conditions(network: Network, analysis: GraphAnalysis, architecture: str = "auto",
                     clusters=None, tol: float = 1e-6, compare: bool = True) -> ConditionReport:
    """Evaluate the conditions and choose the architecture (see the module notes).

    ``auto`` tries uniform (Theorem 2), component-wise (Theorem 1), then 4C (Theorem 3)
    and takes the first that holds; with ``compare`` the others are evaluated too, for
    the report. 4C without cluster labels (neither ``clusters`` nor the network's) uses
    the clusters of :func:`~phasesync._clustering.cluster_agents` (fewest controllers
    found, with a certified lower bound on the minimum); failing user clusters are
    explained by :func:`~phasesync._clustering.check_clusters`.
    """
    have_clusters = clusters is not None or network.clusters is not None
    order = ["uniform", "component", "4c"] if architecture == "auto" else [architecture]
    tried, chosen, clustering, check = [], None, None, None
    for arch in order:
        if arch == "4c" and not have_clusters:
            from ._clustering import cluster_agents

            logger.info("clustering the agents (4C without cluster labels)")
            clustering = cluster_agents(network, analysis)
            clusters, have_clusters = [int(c) for c in clustering.labels], True
        logger.info("checking the %s condition", arch)
        c = evaluate_conditions(network, analysis, arch, clusters, tol)
        tried.append(c)
        if c.holds:
            chosen = c
            break
        if arch == "4c" and clustering is None:
            from ._clustering import check_clusters

            check = check_clusters(network, clusters, analysis, tol=max(tol, 1e-3))
    others = []
    if compare:
        done = {c.architecture for c in tried}
        for arch in ("uniform", "component", "4c"):
            if arch in done or (arch == "4c" and not have_clusters):
                continue
            others.append(evaluate_conditions(network, analysis, arch, clusters, tol))
    if chosen is None:
        reason = "no architecture tried has a certified condition"
        if check is not None and check.failures:
            reason += "; " + " ".join(check.message.split())
    elif architecture != "auto":
        reason = f"{chosen.architecture} was requested and its condition holds"
    else:
        before = [c.architecture for c in tried[:-1]]
        reason = (f"{chosen.architecture} is the first architecture (fewest controllers) "
                  "whose condition is certified" +
                  (f"; {', '.join(before)} failed" if before else ""))
    return ConditionReport(tuple(tried), chosen, reason, tuple(others), clustering, check)


# -- stage 2 ----------------------------------------------------------------------------
def select_aligners(network: Network, cond: Conditions, kind: str = "balanced",
                    margin: float = PHASE_MARGIN) -> AlignerChoice:
    """An aligner per ``(omega, group)`` with recomputed phases inside the sector.

    ``kind``: ``"diversity"`` (the diversity-optimal aligner, phases deepest inside) or
    ``"balanced"`` (:func:`phasesync._search.balanced_aligner`: towards least squares,
    better-conditioned mode matrices, keeping ``margin`` inside
    ``beta = pi/2 - phi_ess``; never less inside than the diversity-optimal one).
    """
    al, ph, allowed = {}, {}, {}
    for item in cond.items:
        w, g = item.omega, item.group
        grp = cond.groups[g]
        beta = float(np.pi / 2 - grp.phi_ess)
        K = item.diversity.K
        if K is None:
            raise DesignError(f"no aligner for mode {mode_label(w)}, {grp.label}")
        N = np.stack([network.agents[i].persistent.residue(w) for i in grp.agents])
        if kind == "balanced":
            target = max(item.diversity.upper, beta - margin) if not grp.exempt else \
                max(item.diversity.upper, np.pi / 2 - margin)
            K, _ = balanced_aligner(N, K, min(target, np.pi / 2 - 1e-6), _real_mode(w))
        K = K.real.astype(complex) if _real_mode(w) else K
        al[(w, g)] = K
        ph[(w, g)] = max_phase(N, K)
        allowed[(w, g)] = beta
        if not grp.exempt and ph[(w, g)] >= beta:
            raise DesignError(f"aligner for mode {mode_label(w)}, {grp.label} has phase "
                              f"{ph[(w, g)]:.6f} >= allowed {beta:.6f}")
    return AlignerChoice(al, kind, ph, allowed)


# -- stage 3 ----------------------------------------------------------------------------
def _blocks_of_groups(side: AgentSide, cond: Conditions) -> list[list[int]]:
    """The groups present in each component block."""
    gi = np.zeros(side.n, dtype=int)
    for g, grp in enumerate(cond.groups):
        gi[list(grp.agents)] = g
    return [sorted(set(gi[J].tolist())) for J in side.components]


def _controllers(network, cond, aligners, scales, extra_taps=0):
    n_nodes = sum(1 if _real_mode(w) else 2 for w in network.omegas)
    out = []
    for g in range(len(cond.groups)):
        al = {w: scales[(w, g)] * aligners[(w, g)] for w in network.omegas}
        out.append(interpolate_fir(network.omegas, al, n_nodes + extra_taps))
    return tuple(out)


def _mode_scales(network, side, cond, aligners) -> dict:
    """``1 / max |mu|`` over the mode matrices of the components a group acts in."""
    scales = {}
    L = side.L
    for (w, g), K in aligners.items():
        agents = np.asarray(cond.groups[g].agents)
        worst = 0.0
        for J in side.components:
            mine = np.intersect1d(J, agents)
            if not mine.size:
                continue
            # the group's rows of the mode matrix (other rows belong to other groups)
            N = np.stack([network.agents[i].persistent.residue(w) for i in J])
            mask = np.isin(J, mine)
            Kblk = np.stack([K if mk else np.zeros_like(K) for mk in mask])
            NK = N @ Kblk if N.shape[0] else N
            worst = max(worst, _spectrum_max(NK, L[J][:, J], network.m))
        scales[(w, g)] = 1.0 / worst if worst > 0 else 1.0
    return scales


def _spectrum_max(NK, L_block, m):
    return mode_spectrum_max(NK, np.eye(m), L_block, m)


def controller_radius(side: AgentSide, ctrls, index, eps: float,
                      dense_limit: int = DENSE_STATES, bound: bool = False) -> RadiusResult:
    """Spectral radius of the disagreement dynamics with controllers ``eps K_g``
    (``bound``: with the rounding bound of the certificate, :attr:`RadiusResult.upper`)."""
    loops = component_loops(side, ctrls, index)
    return disagreement_radius(loops, side.omegas, side.m, eps, dense_limit, bound=bound)


def _linear_max(radius, eps: float, r0: float) -> float | None:
    """The first gain above ``eps`` where ``r = 1``, bracketed x2 and bisected (or ``None``
    when still stable at 1e4 eps, or unstable at ``eps``, where the radius is ``r0``: no
    interval to state)."""
    if not r0 < 1:
        return None
    lo, hi = eps, eps
    for _ in range(14):
        hi *= 2
        if radius(hi) >= 1:
            break
        lo = hi
    else:
        return None
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        if radius(mid) < 1:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1 + 1e-10:
            break
    return float(lo)


def tune(network: Network, side: AgentSide, cond: Conditions, choices: list[AlignerChoice],
         search: bool = True, baselines=()) -> tuple[GainChoice, AlignerChoice]:
    """Controllers and gain: the fastest candidate on the exact radius (module notes),
    with the aligners its controllers interpolate.

    Parameters
    ----------
    choices : list of AlignerChoice
        Aligner candidates (e.g. balanced and diversity-optimal).
    search : bool
        Also try longer FIRs (+2 taps), the other aligner kinds and mode scalings: every
        candidate's gain on a coarse grid, the :data:`REFINED_CANDIDATES` best refined
        by golden section. Without it one candidate and a shorter gain search.
    baselines : sequence of (GainChoice, Conditions, AlignerChoice)
        Coarser architectures' designs (uniform for component-wise; uniform and
        component-wise for 4C) with the conditions whose groups their controllers
        serve and the aligners they interpolate: each, its controller copied to every
        group inside its group, is a candidate too (:func:`_copied`, its aligners
        :func:`_mapped_aligners`), so the result is never slower.
    """
    m = network.m
    index = np.zeros(network.n, dtype=int)
    for g, grp in enumerate(cond.groups):
        index[list(grp.agents)] = g
    blocks = _blocks_of_groups(side, cond)
    per_block = all(len(b) == 1 for b in blocks) and len(cond.groups) == len(blocks)
    small = side.n * 10 <= SMALL_LOOP
    # longer FIRs for small loops: their free taps are what :func:`polish` tunes
    extras = (0, 2) if search and small else (0,)
    kinds = choices if search else choices[:1]
    log = []
    cands = []
    rel_grid = np.geomspace(0.1, 10.0, 9) if (search and small) else np.array([1.0])
    nonfirst = [w for w in network.omegas[1:]]
    grid = [(c, e, f) for c in kinds for e in extras for f in rel_grid]
    coarse, refine = (7, 8) if search else (5, 4)
    dense = SMALL_SEARCH_DENSE if search and small else SEARCH_DENSE
    groups_n = len(cond.groups) if per_block and len(cond.groups) > 1 else 1
    radius_of = _heartbeat(groups_n * (len(grid) * coarse + min(REFINED_CANDIDATES, len(grid))
                                       * refine))
    pending = []  # every candidate's coarse gain grid, per group when each has its block
    for ch, ex, rel in progress_bar(grid, "gain search (candidates)"):
        scales = dict(_mode_scales(network, side, cond, ch.aligners))
        for (w, g) in scales:
            if w in nonfirst:
                scales[(w, g)] *= rel
        ctrls = _controllers(network, cond, ch.aligners, scales, ex)
        label = f"{ch.kind} aligners, {ctrls[0].taps.shape[0]}-tap FIR" + (
            f", modes != 1 scaled x{rel:.3g}" if rel != 1.0 else "")
        split = per_block and len(cond.groups) > 1
        # each group acts on its own block: a gain per block, folded into K_g
        loops_all = component_loops(side, ctrls, index)
        groups = ([[lp for lp in loops_all if index[lp.agents[0]] == g]
                   for g in range(len(cond.groups))] if split else [loops_all])
        searches = [GainSearch(lambda x, loops=loops: radius_of(disagreement_radius, (
            loops, side.omegas, m, x, dense, SEARCH_TOL), x), 0.01, 2.0, coarse)
            for loops in groups]
        pending.append((ch, scales, ctrls, label, split, searches))
    # the golden-section refinement for the most promising candidates (by their coarse
    # radius; the refinement moves a radius by less than the spread of the candidates)
    score = [max(min(gs.vals) for gs in p[-1]) for p in pending]
    for i in np.argsort(score, kind="stable")[:REFINED_CANDIDATES]:
        for gs in pending[i][-1]:
            gs.refine(refine)
    for ch, scales, ctrls, label, split, searches in pending:
        best = [gs.best for gs in searches]
        if split:
            log += [(f"{label}, group {g}", a, b) for g, gs in enumerate(searches)
                    for a, b in gs.log]
            eps0 = best[0][0]
            ctrls = tuple(FIRController(ctrls[g].taps * best[g][0] / eps0)
                          for g in range(len(ctrls)))
            scales = {k: v * best[k[1]][0] / eps0 for k, v in scales.items()}
            cands.append((max(r for _, r in best), eps0, ctrls, label, scales, ch))
        else:
            log += [(label, a, b) for a, b in searches[0].log]
            cands.append((best[0][1], best[0][0], ctrls, label, scales, ch))
    for base, coarse, base_al in baselines:
        copy = _copied(side, cond, base, coarse)
        if copy is not None:
            log.append((copy.kind, copy.eps, copy.radius))
            cands.append((copy.radius, copy.eps, copy.controllers, copy.kind,
                          copy.mode_scales, _mapped_aligners(network, cond, coarse, base_al)))
    r, eps, ctrls, label, scales, chosen = min(cands, key=lambda c: c[0])
    lin = None
    if side.n * (side.p + ctrls[0].taps.shape[0] * m) <= SMALL_LOOP:
        lin = _linear_max(lambda x, c=ctrls: controller_radius(side, c, index, x).radius, eps,
                          r)
    reason = "fastest convergence of the linear network among the candidates"
    return (GainChoice(float(eps), ctrls, float(r), label, scales, lin, tuple(log), reason),
            chosen)


def _coarser_label(base: GainChoice, coarse: Conditions) -> str:
    """The candidate's name of a coarser design copied to finer groups (:func:`tune`)."""
    k = len(base.controllers)
    return f"coarser design ({coarse.architecture}, {k} controller{'s' if k > 1 else ''})"


def _copied(side: AgentSide, cond: Conditions, base: GainChoice,
            coarse: Conditions) -> GainChoice | None:
    """A coarser design for ``cond``'s groups: each group gets the controller of the
    coarse group it lies in, at the coarse gain, its radius computed (``None`` when some
    group straddles two coarse ones)."""
    owner = _coarse_owner(cond, coarse)
    if owner is None:
        return None
    index = np.zeros(side.n, dtype=int)
    for g, grp in enumerate(cond.groups):
        index[list(grp.agents)] = g
    ctrls = tuple(base.controllers[k] for k in owner)
    r = controller_radius(side, ctrls, index, base.eps, SEARCH_DENSE).radius
    omegas = {w for w, _ in base.mode_scales}
    scales = {(w, g): base.mode_scales[(w, k)] for w in omegas for g, k in enumerate(owner)}
    return GainChoice(base.eps, ctrls, float(r), _coarser_label(base, coarse), scales, None,
                      base.search, base.reason)


def _certified_best(network: Network, side: AgentSide, cond: Conditions, gain: GainChoice,
                    aligners: AlignerChoice, cert, baselines, certify_with):
    """``(gain, aligners, cert)``: the chosen design, or a coarser design copied to its
    groups where the small gain lowered the chosen one's gain and the copy certifies
    faster at its own (the search compares linear radii: on a 9-agent ring, m = 1, the
    component-wise candidate beat the uniform copy, r = 0.991686 against 0.993582, and
    was lowered to r = 0.995561 by the small-gain certificate, which the copy met at its
    gain)."""
    if cert.lowered_from is None:
        return gain, aligners, cert

    def key(c):
        return (c.outcome is not Outcome.CERTIFIED, c.radius.radius)

    for base, coarse, base_al in baselines:
        copy = _copied(side, cond, base, coarse)
        if copy is None:
            continue
        alt = certify_with(copy)
        if key(alt) < key(cert):
            logger.info("the %s is faster certified (r = %.6f against %.6f)", copy.kind,
                        alt.radius.radius, cert.radius.radius)
            why = (f"certified at its own gain faster (r = {alt.radius.radius:.6f}) than the "
                   "fastest linear candidate, whose gain the small-gain certificate lowered "
                   f"(r = {cert.radius.radius:.6f})")
            gain = replace(copy, search=gain.search + ((copy.kind, copy.eps, copy.radius),),
                           reason=why)
            cert, aligners = alt, _mapped_aligners(network, cond, coarse, base_al)
    return gain, aligners, cert


def _mapped_aligners(network: Network, cond: Conditions, coarse: Conditions,
                     base_al: AlignerChoice) -> AlignerChoice:
    """The aligners of a coarser design (:func:`_copied`) for ``cond``'s groups: each
    group takes those of the coarse group it lies in, their phases recomputed on the
    group's agents. (The finer architecture's own were reported, and polished from,
    while the controllers applied were the coarser design's: on the paper's network
    component-wise, the report gave the phases of P4 and P5 as 0 where the applied
    controller aligns them to 1.1488.)"""
    owner = _coarse_owner(cond, coarse)
    assert owner is not None  # as _copied
    al, ph, allowed = {}, {}, {}
    for g, (grp, k) in enumerate(zip(cond.groups, owner, strict=True)):
        for w in network.omegas:
            K = base_al.aligners[(w, k)]
            al[(w, g)] = K
            ph[(w, g)] = max_phase(np.stack([network.agents[i].persistent.residue(w)
                                             for i in grp.agents]), K)
            allowed[(w, g)] = np.pi / 2 - grp.phi_ess
    return AlignerChoice(al, f"{base_al.kind}, of the {coarse.architecture} design", ph,
                         allowed)


def _heartbeat(expected: int):
    """``radius_of(fn, args, eps)``: ``fn(*args).radius``, each evaluation that takes
    :data:`SLOW_EVALUATION` or longer logged with its count, of about ``expected``."""
    done = [0]
    t0 = time.perf_counter()

    def radius_of(fn, args, eps: float) -> float:
        t = time.perf_counter()
        r = float(fn(*args).radius)
        done[0] += 1
        took = time.perf_counter() - t
        if took >= SLOW_EVALUATION:
            total = max(expected, done[0])
            left = (total - done[0]) * (time.perf_counter() - t0) / done[0]
            logger.info("gain search: r = %.6f at eps = %.4g (%.1f s; evaluation %d of about "
                        "%d, about %.0f s left)", r, eps, took, done[0], total, left)
        return r

    return radius_of


def _partition(cond: Conditions) -> set:
    """The groups of ``cond`` as a set of agent sets."""
    return {frozenset(g.agents) for g in cond.groups}


def _coarse_owner(fine: Conditions, coarse: Conditions) -> list[int] | None:
    """Per group of ``fine``, the group of ``coarse`` that holds all its agents (``None``
    if some group straddles two: ``coarse`` is not coarser)."""
    where = {i: k for k, grp in enumerate(coarse.groups) for i in grp.agents}
    owner: list[int] = []
    for grp in fine.groups:
        ks = {where.get(i, -1) for i in grp.agents}
        if len(ks) != 1 or -1 in ks:
            return None
        owner.append(ks.pop())
    return owner


def _interp_null(omegas, n_taps: int) -> NDArray:
    """Real basis ``(n_taps, k)`` of the taps that vanish at every interpolation node."""
    z = []
    for w in omegas:
        p = np.exp(1j * w)
        z += [p.real] if _real_mode(w) else [p, np.conj(p)]
    V = np.asarray(z)[:, None] ** (-np.arange(n_taps))[None, :]
    Vr = np.vstack([V.real, V.imag])
    _, sv, Vh = np.linalg.svd(Vr)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    return Vh[rank:].T


def polish(network: Network, side: AgentSide, cond: Conditions, gain: GainChoice,
           aligners: AlignerChoice, max_iter: int = POLISH_ITERATIONS, extra_taps: int = 0,
           margin: float = 1e-3) -> tuple[GainChoice, AlignerChoice]:
    """Refine a small design on the exact spectral radius: aligners and free taps.

    Parameters: the aligner entries of every ``(mode, group)`` and, per group, the FIR
    taps in the null space of the interpolation conditions (they change ``K_g(z)`` away
    from the modes only; ``extra_taps`` lengthens the FIR, starting from the given taps
    padded with zeros, so the start is the given design). The closed loop is affine in
    all of them (the taps are linear in the interpolation targets, the loop linear in the
    taps), so :func:`phasesync._polish.minimize_radius` runs SLP on the near-extreme
    eigenvalues with exact gradients, with the theorem's phase condition linearised in
    each LP and recomputed at every accepted step (``margin`` inside
    ``pi/2 - phi_ess``). Returns the improved records (or the given ones).
    """
    from scipy.linalg import block_diag

    from ._descent import branches
    from ._loop import persistent_poles
    from ._operators import KroneckerOperator
    from ._phase import accretive_pencil
    from ._polish import minimize_radius

    keys = [(w, g) for g in range(len(cond.groups)) for w in network.omegas]
    real = {k: _real_mode(k[0]) for k in keys}
    G = len(cond.groups)
    n_taps = gain.controllers[0].taps.shape[0] + extra_taps
    Nul = _interp_null(network.omegas, n_taps)
    nf = Nul.shape[1]
    index = np.zeros(network.n, dtype=int)
    for g, grp in enumerate(cond.groups):
        index[list(grp.agents)] = g
    m = network.m
    sizes = {k: m * m * (1 if real[k] else 2) for k in keys}
    n_al = sum(sizes.values())

    def unpack(theta):
        out, o = {}, 0
        for k in keys:
            re = theta[o:o + m * m].reshape(m, m)
            out[k] = re.astype(complex) if real[k] else re + 1j * theta[
                o + m * m:o + 2 * m * m].reshape(m, m)
            o += sizes[k]
        F = theta[n_al:].reshape(G, nf, m, m) if nf else np.zeros((G, 0, m, m))
        return out, F

    def taps_of(theta):
        al, F = unpack(theta)
        out = []
        for g in range(G):
            t = interpolate_fir(network.omegas, {w: al[(w, g)] for w in network.omegas},
                                n_taps).taps
            if nf:
                t = t + np.einsum("tk,kij->tij", Nul, F[g])
            out.append(FIRController(t))
        return out

    def dense_loop(theta):
        loops = component_loops(side, taps_of(theta), index)
        return (block_diag(*[lp.A_a.toarray() for lp in loops]),
                block_diag(*[lp.A_b.toarray() for lp in loops]))

    start = {k: gain.eps * gain.mode_scales[k] * aligners.aligners[k] for k in keys}
    parts = []
    for k in keys:
        parts.append(start[k].real.ravel())
        if not real[k]:
            parts.append(start[k].imag.ravel())
    F0 = []
    for g in range(G):
        padded = np.zeros((n_taps, m, m))
        given = gain.eps * gain.controllers[g].taps
        padded[:given.shape[0]] = given
        base = interpolate_fir(network.omegas, {w: start[(w, g)] for w in network.omegas},
                               n_taps).taps
        F0.append(np.einsum("tk,tij->kij", Nul, padded - base))
    theta0 = np.concatenate(parts + [np.stack(F0).ravel()])
    A_a, _ = dense_loop(theta0)
    basis = _parameter_basis(side, taps_of, index, theta0.size, np.concatenate(
        [np.full(sizes[k], k[1]) for k in keys] + [np.repeat(np.arange(G), nf * m * m)]))
    stacks = {k: np.stack([network.agents[i].persistent.residue(k[0])
                           for i in cond.groups[k[1]].agents]) for k in keys}
    beta = {k: np.pi / 2 - cond.groups[k[1]].phi_ess - margin for k in keys}
    exempt = {k: cond.groups[k[1]].exempt for k in keys}

    ops, offsets, o = {}, {}, 0
    for k in keys:
        offsets[k] = (o, o + sizes[k])
        o += sizes[k]
        if not exempt[k]:
            eye = np.broadcast_to(np.eye(m, dtype=complex), stacks[k].shape).copy()
            ops[k] = KroneckerOperator([stacks[k]], [eye], not real[k])
    memo: dict = {}

    def pencils(theta):
        """The pencils of the aligned residues ``N_i K`` of every constrained key (a
        step's feasibility test and the next step's linearised condition share them)."""
        tag = theta.tobytes()
        if tag not in memo:
            memo.clear()
            memo[tag] = {k: [accretive_pencil(B) for B in op.blocks(theta[slice(*offsets[k])])]
                         for k, op in ops.items()}
        return memo[tag]

    def feasible(theta):
        return all(not np.isnan(mu).any() and float(np.abs(np.arctan(mu)).max()) <= beta[k]
                   for k, pen in pencils(theta).items() for mu, _ in pen)

    if not feasible(theta0):
        return gain, aligners

    def constraints(theta):
        vals, rows, ubs = [], [], []
        pen = pencils(theta)
        for k, op in ops.items():
            a, b = offsets[k]
            br = branches(op, theta[a:b], pen[k])
            if br is None:
                continue
            v, Gr = br
            near = v >= np.tan(beta[k]) - 0.5
            Gf = np.zeros((int(near.sum()), theta.size))
            Gf[:, a:b] = Gr[near]
            vals.append(v[near])
            rows.append(Gf)
            # half the margin inside: the linearisation of tan(phase) overshoots
            ubs.append(np.full(int(near.sum()), np.tan(beta[k] - margin / 2)))
        if not vals:
            return np.zeros(0), np.zeros((0, theta.size)), np.zeros(0)
        return np.concatenate(vals), np.vstack(rows), np.concatenate(ubs)

    poles = persistent_poles(network.omegas, m)
    theta, r, it = minimize_radius(A_a, basis, theta0, poles, feasible,
                                   budget_s=POLISH_SAFETY_S, max_iter=max_iter,
                                   constraints=constraints)
    if not r < gain.radius:
        return gain, aligners
    al, _ = unpack(theta)
    ctrls = tuple(FIRController(c.taps / gain.eps) for c in taps_of(theta))
    unit = {k: al[k] / gain.eps for k in keys}
    kind = aligners.kind if aligners.kind.startswith("polished") else \
        f"polished {aligners.kind}"  # once: a polished coarser design is polished again
    new_al = AlignerChoice(unit, kind,
                           {k: max_phase(stacks[k], unit[k]) for k in keys},
                           dict(aligners.allowed))
    lin = None
    if gain.linear_max is not None:
        lin = _linear_max(lambda x: controller_radius(side, ctrls, index, x).radius, gain.eps,
                          r)
    label = f"{gain.kind}, polished ({it} SLP steps, {n_taps} taps)"
    log = gain.search + ((label, gain.eps, r),)
    return (GainChoice(gain.eps, ctrls, float(r), label, {k: 1.0 for k in keys}, lin, log,
                       gain.reason), new_al)


def _parameter_basis(side, taps_of, index, d: int, group_of: NDArray) -> list:
    """``A_p``, the loop's matrix per unit of parameter ``p`` (its taps are linear in the
    parameters), sparse: parameter ``p`` moves only the controller of group
    ``group_of[p]``, so only the loops of the components holding that group's agents
    are built, placed at their offsets of the block-diagonal loop. (Every parameter
    built every component's loop, dense: a 20-agent tree of 20 components took 33 s and
    600 MB in this basis alone.)"""
    index = np.asarray(index)
    sizes = [lp.size for lp in component_loops(side, taps_of(np.zeros(d)), index)]
    start = np.concatenate([[0], np.cumsum(sizes)])
    N = int(start[-1])
    touched = {int(g): [j for j, J in enumerate(side.components) if np.any(index[J] == g)]
               for g in np.unique(group_of)}
    basis = []
    for p in range(d):
        e = np.zeros(d)
        e[p] = 1.0
        comps = touched[int(group_of[p])]
        rows, cols, vals = [], [], []
        for j, lp in zip(comps, component_loops(side, taps_of(e), index, set(comps)),
                         strict=True):
            C = lp.A_b.tocoo()
            rows.append(C.row + start[j])
            cols.append(C.col + start[j])
            vals.append(C.data)
        basis.append(sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                           np.concatenate(cols))),
                                   shape=(N, N)))
    return basis


# -- stage 4 ----------------------------------------------------------------------------
def _gammas(network: Network) -> NDArray:
    """Gain bound of every agent's stable part ``Delta_i`` (nonlinear plus linear: the
    gain of a sum is at most the sum of the gains; 0 without either)."""
    return np.array([(0.0 if a.nonlinear is None else a.nonlinear.gain_bound())
                     + (0.0 if a.stable is None else a.stable.gain_bound())
                     for a in network.agents])


#: A stable part's pole this close to the unit circle (``1 - |p|``) is named when the
#: small gain fails: its gain bound grows as ``1 / (1 - |p|)``, and a pole meant to be
#: persistent (on the circle) may have been written slightly inside it.
NEAR_CIRCLE = 1e-3


def _near_persistent(network: Network, agents) -> str:
    """A hint naming the agents among ``agents`` whose stable linear part has a pole
    within :data:`NEAR_CIRCLE` of the unit circle (empty when none has)."""
    found = []
    for i in agents:
        st = network.agents[i].stable
        p = np.zeros(0) if st is None else st.poles()
        if not p.size:
            continue
        k = int(np.argmax(np.abs(p)))
        if 1 - abs(p[k]) < NEAR_CIRCLE:
            found.append(f"{network.agents[i].name!r} ({p[k]:.8g})")
    if not found:
        return ""
    more = f" and {len(found) - 3} more" if len(found) > 3 else ""
    return (f"; a pole of the stable part lies within {NEAR_CIRCLE:g} of the unit circle for "
            + ", ".join(found[:3]) + more + ": it makes the gain bound large; if it is a "
            "persistent mode, give it on the circle")


def _gamma(network: Network) -> float | None:
    """``max_i gamma_i`` of the stable parts ``Delta_i``, ``None`` without any."""
    if not any(a.nonlinear is not None or a.stable is not None for a in network.agents):
        return None
    return float(_gammas(network).max())


def _uses_arcs(states: int) -> bool:
    """Loops above :data:`BISECTION_STATES` are bounded by frequency arcs."""
    return states > BISECTION_STATES


def _norm_seconds(states: int, inputs: int) -> float:
    """Estimated seconds of the small-gain test of a loop of ``states`` states and
    ``inputs`` injection channels."""
    if _uses_arcs(states):
        return ARC_SECONDS * float(inputs) ** 3
    return HINF_SECONDS * float(states) ** 3


def _norm_bytes(states: int, inputs: int) -> float:
    """Estimated peak bytes of the same test."""
    return ARC_BYTES * float(inputs) ** 2 if _uses_arcs(states) else \
        HINF_BYTES * float(states) ** 2


def _small_gain(network, side, ctrls, index, eps, gamma,
                limit: int | None = None, channels=None,
                hints: dict | None = None, screen: bool = False) -> SmallGain | None:
    """:class:`SmallGain` at gain ``eps``, one bound per component that has nonlinear
    parts (each limited to ``limit`` states, and to half the physical memory; ``None``:
    :data:`HINF_STATES`): a Hamiltonian bracket (:func:`phasesync._hinf.hinf_norm`) up to
    :data:`BISECTION_STATES` states, above them frequency arcs at the level
    ``LEVEL_FRACTION / gamma_j`` (:func:`phasesync._arcs.hinf_arcs`: ``O((n_j m)^3)`` per
    arc instead of ``O(states^3)``; the supremum on the circle is the norm because
    :func:`certify` proves the loop stable at the same gain). ``channels``: the
    channel balance ``(D, E)`` of ``side`` (the nonlinear parts' inputs and outputs are
    in the units as given, :func:`phasesync._loop.small_gain_system`). ``hints``: per
    component, the angles where earlier arc tests failed (each refined to the local peak
    of the measured norm first; updated here). ``screen``: only that measurement: the
    failed test it decides, or ``None`` when no hinted peak reaches its level (nothing
    swept)."""
    limit = HINF_STATES if limit is None else limit
    hints = {} if hints is None else hints
    per_agent = _gammas(network)
    taps = ctrls[0].taps.shape[0]
    sizes = [len(J) * (side.p + (taps - 1) * side.m) for J in side.components]
    ios = [len(J) * side.m for J in side.components]
    want = {j for j, J in enumerate(side.components) if per_agent[J].max() > 0}
    room = 0.5 * physical_memory()
    big = [j for j in want
           if sizes[j] > limit or _norm_bytes(sizes[j], ios[j]) > room]
    if big:
        j = max(big, key=lambda k: sizes[k])
        n = sizes[j]
        need = _norm_bytes(n, ios[j])
        if need > room:
            why = (f"it needs about {need / 2 ** 30:.0f} GiB, more than half this "
                   "machine's memory")
        else:
            arcs_note = " (50 arcs; near the level, hundreds)" if _uses_arcs(n) else ""
            why = (f"limit {limit} per component: about {_norm_seconds(n, ios[j]):.2g} s "
                   f"per norm here{arcs_note}; `--small-gain-states` or "
                   "`design(small_gain_states=...)` lifts it")
        return SmallGain(gamma, None, None, eps,
                         f"not computed: component {j} ({len(side.components[j])} agents) "
                         f"has a loop of {n} states ({why})")
    residues = [np.stack(network.residues(w)) for w in network.omegas]
    applied = [FIRController(eps * c.taps) for c in ctrls]
    terms = {j: ComponentGain(j, len(J), sizes[j], 0.0, None)  # gamma_j = 0: nothing to bound
             for j, J in enumerate(side.components) if j not in want}
    arcs = sorted(j for j in want if _uses_arcs(sizes[j]))

    levels = {j: LEVEL_FRACTION / float(per_agent[side.components[j]].max()) for j in arcs}
    transfers = {}
    for j in (j for j in arcs if not screen or hints.get(j)):
        try:
            transfers[j] = loop_transfer(side, applied, index, j, channels)
        except Exception as exc:  # noqa: BLE001 - a failed norm is a missing certificate
            return SmallGain(gamma, None, None, eps,
                             f"component {j}: H-infinity bound failed: {exc}")
    # a component that failed at the previous gain is measured there first: failing
    # again, it decides this gain (the others are not swept; a failed gain's result is
    # not kept by certify, which keeps the first, complete one)
    for j in (j for j in arcs if hints.get(j)):
        try:
            hb, _, where = probe(transfers[j], levels[j], hints[j], width=PEAK_WIDTH)
        except Exception:  # noqa: BLE001 - the sweep below reports it
            hb = None
        if hb is not None:
            _add_hint(hints, j, where)
            J = side.components[j]
            t = ComponentGain(j, len(J), sizes[j], float(per_agent[J].max()), hb)
            return SmallGain(t.gamma, hb, False if t.gamma * hb.lower >= 1 else None, eps,
                             f"component {j}: gamma_j ||T_jj||_inf >= "
                             f"{t.gamma * hb.lower:.6g} near a "
                             "frequency where the test failed at another gain (the other "
                             "components not tested at this gain)", per_component=(t,))
    if screen:
        return _level_screen(side, applied, index, residues, want - set(arcs), eps,
                             per_agent, sizes, channels, hints)

    def arc_bound(j: int):
        # the gain in the line: a lowered gain's test read as the same line twice
        logger.info("small gain at the normalized gain %.6g: component %d (%d states, "
                    "%d channels): frequency arcs at gamma_j ||T_jj||_inf < %g (about "
                    "%.2g s per 50 arcs; a norm near the level needs hundreds)", eps, j,
                    sizes[j], ios[j], LEVEL_FRACTION, _norm_seconds(sizes[j], ios[j]))
        try:  # (a hint was measured above)
            return sweep(transfers[j], levels[j], probes=(np.pi,))
        except Exception as exc:  # noqa: BLE001 - a failed norm is a missing certificate
            return exc

    # the components' sweeps are independent: one per idle core, one BLAS thread each
    # (the limit set once here: concurrent nested limits would restore it out of order)
    with blas_single_thread():
        threads = min(len(arcs), threads_now()) if len(arcs) > 1 else 1
        if threads > 1:
            with ThreadPoolExecutor(threads, thread_name_prefix="phasesync-arcs") as pool:
                found = list(pool.map(arc_bound, arcs))
        else:
            found = [arc_bound(j) for j in arcs]
    for j, hb in zip(arcs, found, strict=True):
        J = side.components[j]
        if isinstance(hb, Exception):
            return SmallGain(gamma, None, None, eps,
                             f"component {j}: H-infinity bound failed: {hb}")
        if hb is None:
            return SmallGain(gamma, None, None, eps, f"component {j}: the frequency-arc "
                             f"sweep did not close in {ARC_CENTRES} arcs")
        if not np.isfinite(hb.upper):
            _add_hint(hints, j, hb.frequency)
        terms[j] = ComponentGain(j, len(J), sizes[j], float(per_agent[J].max()), hb)
    for j, J, (A, B, C, D, leak) in component_small_gain_systems(
            side, applied, index, residues, want - set(arcs), channels):
        if leak > 1e-8:
            return SmallGain(gamma, None, None, eps, f"component {j}: synchronized subspace "
                             f"not unobservable (residual {leak:.1e})")
        try:
            hb = hinf_norm(A, B, C, D)
        except Exception as exc:  # noqa: BLE001 - a failed norm is a missing certificate
            return SmallGain(gamma, None, None, eps,
                             f"component {j}: H-infinity bound failed: {exc}")
        terms[j] = ComponentGain(j, len(J), A.shape[0], float(per_agent[J].max()), hb)
    per = tuple(terms[j] for j in sorted(terms))
    bound = [t for t in per if t.hinf is not None]
    if not bound:  # every gain bound is 0: the loop is linear, nothing to bound
        return SmallGain(0.0, None, True, eps, "every gain bound is 0: nothing to bound",
                         per_component=per)
    top = max(bound, key=lambda t: t.bound)  # the binding component
    if top.bound < 1:
        return SmallGain(top.gamma, top.hinf, True, eps, per_component=per)
    failed = [t for t in bound if t.hinf is not None and t.gamma * t.hinf.lower >= 1]
    if failed:
        w = max(failed, key=lambda t: t.bound)
        lower = w.gamma * cast(HinfBracket, w.hinf).lower  # unit-free (gamma_j T_jj)
        J = side.components[w.component]
        strongest = [network.agents[i].name for i in J if per_agent[i] == per_agent[J].max()]
        who = ", ".join(strongest[:3]) + (f" and {len(strongest) - 3} more"
                                          if len(strongest) > 3 else "")
        return SmallGain(top.gamma, top.hinf, False, eps,
                         f"component {w.component}: gamma_j ||T_jj||_inf >= "
                         f"{lower:.4g} >= 1 at this gain (gamma_j: the gain "
                         f"bound of agent(s) {who}: a smaller bound, or a lower gain, would "
                         "help)"
                         + _near_persistent(network, J), per_component=per)
    hb = top.hinf
    if hb is not None and not np.isfinite(hb.upper):  # the arc test failed at its level
        return SmallGain(top.gamma, hb, None, eps, f"component {top.component}: "
                         f"gamma_j ||T_jj||_inf >= {top.gamma * hb.lower:.6g}, at the level "
                         f"{LEVEL_FRACTION:g} / gamma_j of the frequency-arc test or above "
                         "(not proven below 1 / gamma_j)", per_component=per)
    return SmallGain(top.gamma, top.hinf, None, eps, f"component {top.component}: the "
                     "bracket of ||T_jj||_inf straddles 1 / gamma_j", per_component=per)


#: The key of ``hints`` that lists the components whose one-level test failed (the
#: latest first): :func:`_level_screen` tests them first.
LEVEL_HINTS = "levels"


def _level_screen(side, applied, index, residues, comps, eps, per_agent, sizes,
                  channels, hints: dict) -> SmallGain | None:
    """The screen of the components bounded by the Hamiltonian bracket (``comps``): one
    Hamiltonian test at the level ``1 / gamma_j`` each (:func:`phasesync._hinf.hinf_below`,
    a tenth of a bracket's cost: 0.8-0.9 s against 8.5-10.8 s at 400 states, one BLAS
    thread here), those that failed last first. ``None`` when every test proves
    ``gamma_j ||T_jj||_inf < 1`` (or cannot be run: the full test reports it); a
    :class:`SmallGain` that fails when one reaches its level (then the others are not
    tested)."""
    failed = [j for j in hints.get(LEVEL_HINTS, []) if j in comps]
    for j in failed + sorted(set(comps) - set(failed)):
        for _, J, (A, B, C, D, leak) in component_small_gain_systems(
                side, applied, index, residues, {j}, channels):
            if leak > 1e-8:
                return None
            g = float(per_agent[J].max())
            try:
                below = hinf_below(A, B, C, D, 1.0 / g)
            except PhaseSyncError:
                return None
            if below is None:
                hints[LEVEL_HINTS] = [j, *(i for i in hints.get(LEVEL_HINTS, []) if i != j)]
                t = ComponentGain(j, len(J), sizes[j], g, None)
                return SmallGain(g, None, False, eps, f"component {j}: ||T_jj||_inf reaches "
                                 "1 / gamma_j (one-level Hamiltonian test)",
                                 per_component=(t,))
    return None


#: Angles kept per component where its arc test failed (the latest first).
HINTS_KEPT = 6


def _add_hint(hints: dict, j: int, theta: float) -> None:
    """Keep ``theta`` first among component ``j``'s failed angles (one per peak: an
    angle within :data:`PEAK_WIDTH` of it is replaced)."""
    kept = [t for t in hints.get(j, ()) if abs(t - theta) > PEAK_WIDTH]
    hints[j] = [float(theta), *kept][:HINTS_KEPT]


def _lowering_helps(sg: SmallGain) -> bool:
    """A lower gain may certify: the test failed (``holds`` False) or was undecided with
    a bracket computed (not a size limit or a failed computation, which a gain does not
    change)."""
    return sg.holds is False or (sg.holds is None and sg.hinf is not None)


def certify(network: Network, side: AgentSide, groups, gain: GainChoice,
            small_gain_states: int | None = None,
            channels=None) -> Certificate:
    """Prove the design: exact radius, and the small-gain bound (lowering the gain by
    halves, at most 12 times, until it holds; the radius is recomputed at the gain used;
    components above ``small_gain_states`` loop states are not bounded).
    ``channels``: ``network``'s channel balance ``(D, E)``, for nonlinear parts whose
    inputs and outputs are in the units as given (:func:`_small_gain`).
    """
    index = np.zeros(network.n, dtype=int)
    for g, grp in enumerate(groups):
        index[list(grp.agents)] = g
    ctrls = gain.controllers
    eps = gain.eps
    rad = controller_radius(side, ctrls, index, eps, bound=True)
    gamma = _gamma(network)
    if gamma is None or not rad.radius < 1:
        return Certificate(rad, None, eps)

    hints: dict = {}  # where the arc tests failed, measured first at the next gain

    def small_gain_at(e: float) -> SmallGain:
        return cast(SmallGain, _small_gain(  # None only from a screen
            network, side, ctrls, index, e, gamma, small_gain_states, channels, hints))

    def screen(e: float) -> bool:
        """Not excluded by the hints: no hinted peak reaches its level at gain ``e``."""
        return _small_gain(network, side, ctrls, index, e, gamma, small_gain_states,
                           channels, hints, screen=True) is None

    sg = small_gain_at(eps)
    if not _lowering_helps(sg):
        return Certificate(rad, sg, eps)
    bound0 = sg.bound if sg.bound is not None and np.isfinite(sg.bound) else None
    eps0, rad0, sg0 = eps, rad, sg
    if any(t.hinf is not None and (t.hinf.method != ARC_METHOD or not np.isfinite(t.hinf.upper))
           for t in sg.per_component):  # a Hamiltonian bracket, or an arc test that
        # reached its level: screens can see it
        found = _screened_gain(eps0, small_gain_at, screen, hints)
        if found is not None:
            e, sg = found
            return Certificate(controller_radius(side, ctrls, index, e, bound=True), sg, e, eps0,
                               bound0, screened=True)
    best: list = []  # (radius, SmallGain, gain) of the fastest certified gain

    def certified(e: float) -> bool | None:
        s = small_gain_at(e)
        if s.holds:  # the radius compared; its rounding bound for the gain kept, below
            r = controller_radius(side, ctrls, index, e)
            if not best or r.radius <= best[0][0].radius:
                best[:] = [(r, s, e)]
            return True
        return False if _lowering_helps(s) else None

    found, tries = _largest_gain(eps0, eps0 / 2 ** HALVINGS, certified)
    if found is None:
        # no certified gain: keep the fastest linear design (a gain 4096 times lower
        # converges far slower and certifies nothing either), with its failed test
        logger.info("small-gain certificate not reached after %d halvings", tries)
        return Certificate(rad0, sg0, eps0, None, bound0, halvings=tries)
    _, sg, eps = best[0]
    return Certificate(controller_radius(side, ctrls, index, eps, bound=True), sg, eps, eps0,
                       bound0)


def _largest_gain(top: float, floor: float, test) -> tuple[float | None, int]:
    """The largest gain below ``top`` that ``test`` passes, as :func:`certify` searches:
    halvings from ``top`` (none below ``floor``) until one passes, then
    :data:`BISECT_STEPS` geometric bisection steps between it and the gain above it.

    ``test(e)``: ``True`` (passes), ``False`` (fails; a lower gain may pass) or ``None``
    (fails, and a lower gain will not: the halvings end). Returns ``(gain, halvings)``,
    ``gain`` ``None`` when no halving passed.
    """
    e, k = top, 0
    while True:
        e *= 0.5
        if e < floor:
            return None, k
        k += 1
        verdict = test(e)
        if verdict:
            break
        if verdict is None:
            return None, k
    lo, hi = e, min(2 * e, top)
    for _ in range(BISECT_STEPS):
        mid = float(np.sqrt(lo * hi))
        if test(mid):
            lo = mid
        else:
            hi = mid
    return lo, k


#: Full small-gain tests the screened search runs before it leaves the gain to the
#: search that tests every gain.
SCREENED_TESTS = 4


def _screened_gain(eps0: float, small_gain_at, screen, hints: dict):
    """The largest certified gain below ``eps0`` with few full tests: ``(eps, SmallGain)``,
    or ``None`` (the caller then tests every gain of its halvings and bisection).

    The same halvings and bisection as :func:`certify`'s search
    (:func:`_largest_gain`), but each gain is first screened (``screen``: the peaks
    near the frequencies where arc tests failed, measured, at a fraction of a sweep's
    cost, and one Hamiltonian test at the level of each component bounded by the
    bracket, :func:`_level_screen`); a screen at the level excludes the gain (a
    measured norm: the arc test fails there; a Hamiltonian test that reaches its level),
    and the full test (:func:`_small_gain`) runs only at the gain the screened search
    ends on, where it is the certificate. A full test that fails there adds its
    frequency to ``hints``, and the search goes on below that gain; one that fails with
    no new frequency (a bracket that straddles its level where the one-level test
    proved it below, a failed computation) or :data:`SCREENED_TESTS` failures end it
    (``None``).
    """
    hi = eps0  # not certified
    for _ in range(SCREENED_TESTS):
        a, _ = _largest_gain(hi, eps0 / 2 ** HALVINGS, screen)
        if a is None:
            return None
        known = {j: list(v) for j, v in hints.items()}
        sg = small_gain_at(a)
        if sg.holds:
            return a, sg
        if not _lowering_helps(sg) or hints == known:  # nothing new for the screens
            return None
        hi = a
    return None


def _polished(network: Network, side, chosen, gain: GainChoice, aligners):
    """``(gain, aligners)`` polished on the exact spectral radius (SLP,
    :func:`phasesync._polish.polish`) where the loop is small enough and that is faster,
    else as given."""
    if side.n * (side.p + (gain.controllers[0].taps.shape[0] - 1) * side.m) > SMALL_LOOP:
        return gain, aligners
    logger.info("polishing the aligners and free taps on the exact spectral radius (SLP)")
    pg, pa = polish(network, side, chosen, gain, aligners)
    return (pg, pa) if pg.radius < gain.radius else (gain, aligners)


# -- the pipeline -------------------------------------------------------------------------
@single_threaded
def design(network: Network, architecture: str = "auto", clusters=None, tol: float = 1e-6,
           search: bool = True, simulate_steps: int | None = None, seed: int = 0,
           throw: bool = True, reference=None, progress: bool = False,
           small_gain_states: int | None = None) -> Design:
    """From a network to certified synchronizing controllers (see the module notes).

    Parameters
    ----------
    network : Network
    architecture : {"auto", "uniform", "component", "4c"}
        ``auto`` takes the first of uniform, component-wise and 4C (with clusters) whose
        condition is certified; with ``search``, when that design's radius is above
        :data:`SLOW_RADIUS`, the finer architectures whose conditions hold are designed
        too and the fastest is kept (``conditions.reason`` says why).
    clusters : sequence of int, optional
        Cluster labels for 4C (default: the network's).
    tol : float
        Width of the certified diversity brackets.
    search : bool
        Try several aligner kinds and FIR lengths (``False``: one balanced candidate and a
        coarse gain search, faster).
    simulate_steps : int, optional
        Length of the simulations (``None`` or ``0``: the default ``min(20000, max(200,
        3 * settling))``).
    seed : int
        Seed of the simulations' initial states.
    throw : bool
        Raise :class:`~phasesync.errors.DesignError` when no condition holds (default);
        ``False`` returns a :class:`Design` with ``outcome = INFEASIBLE``, or ``FAILED``
        when a condition holds but no aligner passes its recheck.
    reference : callable, optional
        ``reference(design) -> dict``: a comparison stored in ``Design.reference`` (the
        embedded example compares with the paper's printed controller).
    progress : bool
        Log the stages to stderr with the elapsed time and show progress bars (see
        :func:`phasesync._progress.report_progress`; the logger is ``"phasesync"``).
    small_gain_states : int, optional
        Largest loop (states) of a component whose ``||T_jj||_inf`` is bounded
        (default :data:`HINF_STATES`): by the dense Hamiltonian bracket up to
        :data:`BISECTION_STATES` (1.3 s at 334 states here), by frequency arcs above (the
        cube of the component's channels: 5 s at 3330 states, 666 channels).
        Larger components get the linear certificate only, and loops that would need
        more than half the physical memory are refused whatever the limit.

    Returns
    -------
    Design
    """
    if progress:
        with report_progress():
            return design(network, architecture, clusters, tol, search, simulate_steps, seed,
                          throw, reference, progress=False,
                          small_gain_states=small_gain_states)
    require_network(network, "design", DesignError)
    if architecture not in ("auto", *ARCHITECTURES):
        raise DesignError(f"unknown architecture {architecture!r}; use auto, uniform, "
                          "component or 4c")
    seed = as_count(seed, "seed", low=0, error=DesignError)
    if simulate_steps is not None:
        simulate_steps = as_count(simulate_steps, "simulate_steps", low=0, error=DesignError)
    if small_gain_states is not None and (isinstance(small_gain_states, bool) or not isinstance(
            small_gain_states, (int, np.integer)) or small_gain_states < 1):
        raise DesignError(f"small_gain_states must be a positive integer; got "
                          f"{small_gain_states!r}")
    d = _pipeline(network, architecture, clusters, tol, search, simulate_steps, seed, throw,
                  reference, small_gain_states)
    chosen = d.conditions.chosen
    if (architecture != "auto" or not search or chosen is None or d.gain is None
            or not _too_slow(d.radius)):
        return d
    # "auto" took the first architecture whose condition holds; its design converges too
    # slowly to be of use (one agent's outputs 1e12 times the others' gave r = 1 - 5e-14
    # with one controller, 0.89 with 4C): the finer architectures are designed too, and
    # the fastest kept (not without the search: a quick design, as sweeps run it, whose
    # slowness the usefulness warning points at)
    order = list(ARCHITECTURES)
    first, slow = chosen.architecture, radius_text(d.radius)
    kept, tried = d, []
    for arch in order[order.index(first) + 1:]:
        if any(c.architecture == arch and not c.holds for c in d.conditions.all):
            continue  # evaluated for the report and fails (4C without labels is not)
        if arch == "component" and len(d.analysis.components) == 1:
            continue  # one component: one controller, the uniform design again (3 s)
        logger.info("the %s design %s (r = %s): designing %s too", kept.architecture,
                    _slowness(kept), radius_text(kept.radius), arch)
        other = _pipeline(network, arch, clusters, tol, search, simulate_steps, seed, False,
                          reference, small_gain_states, prior=d)
        tried.append(f"{arch} r = {radius_text(other.radius)}, {other.outcome.label}"
                     if other.gain is not None else f"{arch} {other.outcome.label}")
        if other.gain is not None and _faster(other, kept):
            kept = other
        if not _too_slow(kept.radius):
            break
    also = f"; also designed: {'; '.join(tried)}" if tried else ""
    if kept is d:
        none = (f"none certified {FASTER_FACTOR:g} times as fast" if _proven(d)
                else "none converges")
        why = (f"{d.conditions.reason} (its design {_slowness(d)}, r = {slow}{also}; "
               f"{none})")
        return replace(d, conditions=replace(d.conditions, reason=why))
    stable = _proven(d)
    faster = f" at least {FASTER_FACTOR:g} times as fast" if stable else ""
    why = (f"auto: {first} is the first architecture whose condition is certified, but its "
           f"design {_slowness(d, 'too slowly')} (r = {slow}); {kept.architecture}'s "
           f"condition holds too and its design converges{faster}{also}")
    was = "converged more slowly" if stable else _slowness(d).replace("does not", "did not")
    was = was.replace("is not proven", "was not proven")
    return replace(kept, conditions=replace(kept.conditions, reason=why),
                   message=kept.message + f" (auto: the {first} design {was}, r = {slow})")


def _requested(network: Network, analysis: GraphAnalysis, architecture: str, clusters,
               tol: float, prior: ConditionReport) -> ConditionReport:
    """The report :func:`check_conditions` gives for a request of ``architecture``, from
    the conditions ``prior`` evaluated (the caller asks for none that ``prior`` found
    failing; 4C without labels, which ``prior`` did not need, is evaluated: clustering and
    its condition, the others taken from ``prior``)."""
    c = next((c for c in prior.all if c.architecture == architecture), None)
    if c is None:
        new = check_conditions(network, analysis, architecture, clusters, tol, compare=False)
        return replace(new, others=tuple(prior.all))
    return ConditionReport((c,), c, f"{architecture} was requested and its condition holds",
                           tuple(o for o in prior.all if o is not c))


#: How much faster (in ``1 - r``) a finer architecture's design must converge for
#: ``auto`` to keep it over a slow one with the same outcome (more controllers for a gain
#: at rounding level is no gain).
FASTER_FACTOR = 2.0


def _faster(a: Design, b: Design) -> bool:
    """``a`` is better than ``b``: a better outcome, or the same and ``1 - r`` at least
    :data:`FASTER_FACTOR` times ``b``'s."""
    if _rank(a.outcome) != _rank(b.outcome):
        return _rank(a.outcome) > _rank(b.outcome)
    sa, sb = _proven(a), _proven(b)
    if not (sa and sb):  # "as fast" means nothing without a proven r < 1
        return bool(sa and not sb)
    return bool(1 - a.radius >= FASTER_FACTOR * (1 - b.radius))


def _proven(d: Design) -> bool:
    """``d``'s linear network is proven to synchronize."""
    return d.certificate is not None and d.certificate.synchronizes


def _slowness(d: Design, how: str = "very slowly") -> str:
    """``converges very slowly``; ``does not converge`` for ``r >= 1``, ``is not proven to
    converge`` for a radius within its rounding allowance of 1."""
    if _proven(d):
        return f"converges {how}"
    return "is not proven to converge" if d.radius < 1 else "does not converge"


@contextmanager
def without_usefulness_log():
    """:func:`design`'s usefulness warning left out of the ``"phasesync"`` log while
    inside (for callers that report it themselves: the CLI prints it once after its
    summary, a sweep records its outcome per point)."""
    def keep(record) -> bool:
        return not getattr(record, "usefulness", False)

    logger.addFilter(keep)
    try:
        yield
    finally:
        logger.removeFilter(keep)


def usefulness_warning(d: Design) -> str | None:
    """A warning when a design that "works" is of little use (or ``None``)."""
    if d.certificate is None:
        return None
    why = []
    unstable = not d.radius < 1
    if unstable:
        why.append(f"the linear network does not converge (r = {d.radius:.7g} >= 1)")
    elif not d.certificate.synchronizes:
        why.append(f"the linear network is not proven to converge (r = {d.radius:.7g}, "
                   "within the eigenvalues' rounding allowance of 1 or with the persistent "
                   "modes displaced)")
    elif d.radius > 0.9999 or d.settling > 1e5:
        why.append(f"it converges very slowly (r = {radius_text(d.radius)}, about "
                   f"{d.settling:.3g} steps "
                   "to reduce the disagreement 1000-fold)")
    sim = d.simulation
    what = ("the nonlinear simulation" if any(a.nonlinear is not None for a in d.network.agents)
            else "the simulation")
    if sim is not None and sim.overflow is not None:
        why.append(f"{what} overflowed at step {sim.overflow} (outputs "
                   "beyond the floating-point range" + (": the loop is unstable)" if unstable
                                                        else ": initial states too large)"))
    elif sim is not None and not sim.synchronized:
        steps = int(sim.steps[-1]) + 1
        why.append(f"{what} did not synchronize within its {steps} steps"
                   + (f", fewer than the settling time ({d.settling:.0f} steps"
                      + ("; the default length is capped at 20000)" if steps == 20000
                         else ")") if d.settling > steps else ""))
    if not why:
        return None
    hint = (" The design ran without the aligner search (search=False, --no-search in the "
            "CLI), which can cost orders of magnitude in convergence speed: run it with the "
            "search." if not d.search else "")
    if not unstable and (d.radius > 0.9999 or d.settling > 1e5):
        hint += _size_hint(d)
    return "; ".join(why).capitalize() + "." + hint


#: Residue sizes spreading by more than this within one controller group are named when
#: a design converges very slowly: one gain serves the group, and an agent whose outputs
#: were 1e12 times its neighbours' left r = 1 - 4e-14, where a cluster of its own gave
#: r = 0.968 (an independent user's network).
SIZE_SPREAD_HINT = 1e3


def _size_hint(d: Design) -> str:
    """A sentence naming the agents whose residues are :data:`SIZE_SPREAD_HINT` times
    the smallest of their controller group or more (``""`` when none)."""
    net = d.network
    size = np.array([max(float(np.abs(N).max()) for N in a.persistent.residues)
                     for a in net.agents])
    for grp in d.groups:
        idx = np.asarray(grp.agents)
        s = size[idx]
        if idx.size < 2 or not s.min() > 0 or s.max() < SIZE_SPREAD_HINT * s.min():
            continue
        big = idx[s >= SIZE_SPREAD_HINT * s.min()]
        names = ", ".join(repr(net.agents[i].name) for i in big[:3]) + (
            f" and {big.size - 3} more" if big.size > 3 else "")
        where = "Among all agents" if grp.component is None else f"In {grp.label}"
        return (f" {where}, the residues of {names} are {s.max() / s.min():.2g} times "
                "the smallest: a controller of their own (their own cluster in the spec's "
                "network.clusters, architecture 4c) may converge much faster.")
    return ""


def radius_text(r: float) -> str:
    """A spectral radius near 1 as ``1 - gap`` (``0.9999999999999`` reads as 1; a
    certified design was printed as "spectral radius 1.000000"), else six decimals."""
    return f"1 - {1 - r:.3g}" if 0.9999 < r < 1 else f"{r:.6f}"


#: A design with a larger spectral radius (1000-fold in over 6.9e4 steps) is too slow to
#: be of use: ``auto`` then designs the finer architectures too.
SLOW_RADIUS = 0.9999


def _too_slow(radius: float) -> bool:
    return bool(radius > SLOW_RADIUS)


def _rank(outcome: Outcome) -> int:
    """Outcomes ordered for ``auto``'s choice: certified, then linear only, then failed."""
    return {Outcome.CERTIFIED: 2, Outcome.NOT_CERTIFIED: 1}.get(outcome, 0)


def _pipeline(network: Network, architecture: str, clusters, tol: float, search: bool,
              simulate_steps: int | None, seed: int, throw: bool, reference,
              small_gain_states: int | None, prior: Design | None = None) -> Design:
    """:func:`design` for one architecture request (arguments checked). ``prior``: an
    earlier design of the same network, whose graph analysis and evaluated conditions
    are taken instead of being computed again (``auto``'s finer architectures)."""
    times = {}
    t0 = time.perf_counter()
    given = network
    scaling = unit_scaling(network)
    network = scaling.normalize(network)
    # every stage on channels balanced per channel (ChannelBalance); the controllers are
    # mapped back after the certificates
    balance = channel_balance(network)
    network = balance.normalize(network)
    recorded = None if balance.trivial else balance  # Design.balance
    if prior is None:
        logger.info("analysing the graph (Frobenius form, essential phases)")
        analysis = analyze_graph(network.L)
    else:
        analysis = prior.analysis  # the same normalized graph
    times["analysis"] = time.perf_counter() - t0
    t = time.perf_counter()
    cond = (check_conditions(network, analysis, architecture, clusters, tol)
            if prior is None else _requested(network, analysis, architecture, clusters, tol,
                                             prior.conditions))
    times["conditions"] = time.perf_counter() - t
    if cond.chosen is None:
        msg = _failure_message(network, cond)
        if throw:
            raise DesignError(msg.replace("\n", " | "))
        return Design(given, analysis, cond, None, None, None, None, None,
                      Outcome.INFEASIBLE, msg, times, None, seed, scaling, search,
                      recorded)
    chosen = cond.chosen
    logger.info("architecture: %s (%s)", chosen.architecture, chosen.theorem)
    t = time.perf_counter()
    side = agent_side(network, analysis.form.components)
    # both aligner kinds for loops too large to polish; small ones are polished from the
    # best balanced candidate (the kinds polish to the same optimum on the paper's network)
    small = side.n * (side.p + 3 * side.m) <= SMALL_LOOP
    kinds = ["balanced", "diversity"] if (search and not small) else ["balanced"]
    try:
        choices = [select_aligners(network, chosen, k) for k in kinds]
    except DesignError as exc:
        # the condition holds, but no aligner passed its recheck (rounding at the edge of
        # the sector): a failed design, not an exception, when throw is False
        if throw:
            raise
        worst = max(float(np.linalg.cond(network.agents[i].persistent.residue(w)))
                    for w in network.omegas for i in range(network.n))
        msg = (f"{chosen.architecture}: its condition holds, but no aligner passed the "
               f"recheck of its phases: {exc}" + (
                   f" (a residue of condition {worst:.2g}: rounding at that scale)"
                   if worst > 1e8 else ""))
        return Design(given, analysis, cond, None, None, None, None, None, Outcome.FAILED,
                      msg, times, None, seed, scaling, search,
                      recorded)
    times["aligners"] = time.perf_counter() - t
    t = time.perf_counter()
    baselines: list = []
    order = ARCHITECTURES
    # (a coarser condition with the chosen's groups, 4C clusters that are the components,
    # would be tuned twice alike: 157 s against 102 s on a 1200-agent network)
    coarser = [c for c in cond.all if c.holds and c.architecture in order and
               order.index(c.architecture) < order.index(chosen.architecture)
               and _partition(c) != _partition(chosen)]
    try:
        for base_cond in sorted(coarser, key=lambda c: order.index(c.architecture)):
            # each coarser design as the user would get it (searched and polished alike,
            # itself with the coarser ones as candidates): a search-free baseline let a
            # searched uniform design (r = 0.98296) beat the component-wise one (0.98665)
            # on a 12-agent network; a 4C design without the component-wise one came out
            # slower than it (0.992561 against 0.991193, 12 agents)
            logger.info("tuning the %s design as a baseline", base_cond.architecture)
            base_choice = select_aligners(network, base_cond, "balanced")
            base, base_al = tune(network, side, base_cond, [base_choice], search,
                                 list(baselines))
            if search:  # a coarser design copied is polished in this one's parameters
                base, base_al = _polished(network, side, base_cond, base, base_al)
            baselines.append((base, base_cond, base_al))
        logger.info("tuning the controllers and the gain")
        gain, aligners = tune(network, side, chosen, choices, search, baselines)
    except SolverError as exc:
        # the condition holds, but no controller could be built or tuned (a numerical
        # failure, not bad input): a failed design when throw is False
        if throw:
            raise
        return Design(given, analysis, cond, None, None, None, None, None, Outcome.FAILED,
                      f"{chosen.architecture}: its condition holds, but the controllers "
                      f"could not be tuned: {exc}", times, None, seed, scaling, search,
                      recorded)
    if search:  # a coarser design copied too: its groups' controllers may now differ
        gain, aligners = _polished(network, side, chosen, gain, aligners)
    times["tune"] = time.perf_counter() - t
    t = time.perf_counter()
    logger.info("certifying (spectral radius, small-gain bound)")
    # on the balanced channels (the same state-space loop, better conditioned; measured
    # with the outputs as given, one channel 1e10 larger made the reduced small-gain
    # realization unstable), the nonlinear parts in the units as given

    def certify_with(g: GainChoice) -> Certificate:
        return certify(network, side, chosen.groups, g,
                       None if small_gain_states is None else int(small_gain_states),
                       None if balance.trivial else balance.scales)

    cert = certify_with(gain)
    gain, aligners, cert = _certified_best(network, side, chosen, gain, aligners, cert,
                                           baselines, certify_with)
    if not balance.trivial:
        gain, aligners = _in_given_channels(balance, gain, aligners)
    times["certify"] = time.perf_counter() - t
    gain, cert, aligners = _in_given_units(scaling, gain, cert, aligners,
                                           (_gammas(given), analysis.form.components))
    network = given
    settle = cert.settling
    steps = simulate_steps or int(min(20000, max(200, 3 * settle if np.isfinite(settle)
                                                 else 2000)))
    t = time.perf_counter()
    logger.info("simulating the network for %d steps", steps)
    index = np.zeros(network.n, dtype=int)
    for g, grp in enumerate(chosen.groups):
        index[list(grp.agents)] = g
    taps = {g: cert.eps * c.taps for g, c in enumerate(gain.controllers)}
    sim = simulate(network, taps, steps, groups=list(index), seed=seed, store_every=1)
    sim_lin = simulate(network, taps, steps, groups=list(index), seed=seed, nonlinear=False)
    times["simulation"] = time.perf_counter() - t
    outcome = cert.outcome
    msg = _outcome_message(cert, sim)
    d = Design(network, analysis, cond, aligners, gain, cert, sim, sim_lin, outcome, msg,
               times, None, seed, scaling, search, recorded)
    if reference is not None:
        t = time.perf_counter()
        ref = reference(d)
        times["reference"] = time.perf_counter() - t
        d = replace(d, reference=ref)
    if d.warning is not None:
        logger.warning("design of %r: %s", network.name, d.warning,
                       extra={"usefulness": True})  # the CLI prints its own line
    return d


def _in_given_channels(balance: ChannelBalance, gain: GainChoice, aligners: AlignerChoice):
    """Controllers and aligners designed on balanced channels, for the channels as given
    (``E K_b D``, :meth:`phasesync._units.ChannelBalance.taps`); the recorded phases are
    those of the balanced residues ``N_b K_b``, the similar ``N K`` has the same loop."""
    ctrls = tuple(FIRController(balance.taps(c.taps)) for c in gain.controllers)
    return (replace(gain, controllers=ctrls),
            replace(aligners, aligners={k: balance.taps(K)
                                        for k, K in aligners.aligners.items()}))


def _in_given_units(scaling: UnitScaling, gain: GainChoice, cert: Certificate,
                    aligners: AlignerChoice, given_gammas=None):
    """The records of a design on the normalized network, in the units as given.
    ``given_gammas``: ``(per-agent gain bounds as given, components)``: the records'
    ``gamma_j`` are those, not the normalized ones times the scale (a gain of 1000 came
    back as 1000.0000000000001)."""
    if scaling.laplacian == 1.0 and scaling.plant == 1.0:
        return gain, cert, aligners
    e = scaling.eps
    ctrls = tuple(FIRController(scaling.taps(c.taps)) for c in gain.controllers)
    gain = replace(gain, eps=e(gain.eps), controllers=ctrls,
                   linear_max=None if gain.linear_max is None else e(gain.linear_max),
                   search=tuple((lab, e(ep), r) for lab, ep, r in gain.search))
    sg = cert.small_gain
    if sg is not None:
        hinf = sg.hinf
        def unscale(h):
            return None if h is None else replace(h, lower=h.lower / scaling.plant,
                                                  upper=h.upper / scaling.plant)

        def given(t: ComponentGain) -> float:
            if given_gammas is None:
                return t.gamma * scaling.plant
            bounds, comps = given_gammas
            return float(np.max(bounds[list(comps[t.component])]))

        per = tuple(replace(t, gamma=given(t), hinf=unscale(t.hinf)) for t in sg.per_component)
        # the certificate's gamma is its binding component's (or, failed before any
        # component was bounded, the largest of all)
        top = next((g.gamma for t, g in zip(sg.per_component, per, strict=True)
                    if t.gamma == sg.gamma), sg.gamma * scaling.plant)
        sg = replace(sg, gamma=top, hinf=unscale(hinf), eps=e(sg.eps), per_component=per)
    cert = replace(cert, eps=e(cert.eps), small_gain=sg,
                   lowered_from=None if cert.lowered_from is None else e(cert.lowered_from))
    aligners = replace(aligners, aligners={k: scaling.taps(K)
                                           for k, K in aligners.aligners.items()})
    return gain, cert, aligners


def _outcome_message(cert: Certificate, sim: SimulationResult) -> str:
    r = cert.radius.radius
    if (not cert.synchronizes and r < 1 and cert.radius.converged
            and cert.radius.mode_residual < 1e-6):  # then radius_upper >= 1
        return (f"the linear network is not proven to synchronize: its spectral radius "
                f"{radius_text(r)} is within the eigenvalues' rounding error of 1 (bound "
                f"{cert.radius_upper - r:.2g}: the persistent modes moved by "
                f"{cert.radius.mode_residual:.2g}, and the condition numbers of the "
                "eigenvalues near 1 amplify the rounding)")
    if not cert.synchronizes:
        return (f"the linear network does not synchronize with the designed controllers "
                f"(spectral radius {r:.6g})")
    parts = [f"the linear network synchronizes: spectral radius {radius_text(r)}, settling "
             f"{cert.settling:.0f} steps"]
    sg = cert.small_gain
    if sg is None:
        parts.append("no nonlinear parts")
    elif sg.holds:
        parts.append("small-gain certificate holds (max_j gamma_j ||T_jj||_inf <= "
                     f"{sg.bound:.4g} < 1)")
    else:
        parts.append("small-gain certificate " + ("fails" if sg.holds is False else
                                                  "not established") +
                     (f" ({sg.reason})" if sg.reason else ""))
    what = "the simulation" if sg is None else "the nonlinear simulation"
    if sim.overflow is not None:
        parts.append(f"{what} overflowed at step {sim.overflow} (initial "
                     "states too large for floating point)")
    elif not sim.synchronized:
        parts.append(f"{what} did not synchronize within its length")
    return "; ".join(parts)


def _failure_message(network: Network, cond: ConditionReport) -> str:
    """A short multi-line explanation of failing conditions (agents by name)."""
    lines = []
    for c in cond.tried:
        lines.append(f"{c.architecture} ({c.theorem}) does not hold:")
        for item in c.items:
            if item.holds:
                continue
            g = c.groups[item.group]
            names = ", ".join(repr(network.agents[i].name)[:40] for i in g.agents[:8])
            more = f" and {len(g.agents) - 8} more" if len(g.agents) > 8 else ""
            d = item.diversity
            what = (f"diversity >= {d.lower:.4f} (not alignable)" if not d.alignable
                    else f"diversity {d.value:.4f}")
            lines.append(f"  mode {mode_label(item.omega)}, {g.label} [{names}{more}]: "
                         f"{what} + phi_ess {item.phi_ess:.4f} leaves margin "
                         f"{item.margin:+.4f} rad")
    check = cond.cluster_check
    given = check is not None and bool(check.failures)
    if check is not None and given:
        lines.append(" ".join(check.message.split()))
    cl = cond.clustering
    if cl is not None:
        lines.append(f"the automatic 4C clustering found {cl.n_controllers} controller(s) "
                     f"(at least {cl.lower_bound} needed at its margin {cl.margin:g} rad) "
                     "but could not certify every intersection: some agents cannot be "
                     "aligned even alone at that margin")
        for j in cl.unreachable:
            room = np.pi / 2 - cl.phi_ess[j]
            alone = (f"one controller per agent (diversity 0) would meet Theorem 3 itself "
                     f"with the margin {room:.4g} rad (`clusters` in the spec: one label "
                     "per agent), a design that converges very slowly" if room > 0 else
                     "not even one controller per agent meets Theorem 3")
            lines.append(f"component {j}: pi/2 - phi_ess = {room:.4g} rad is not above the "
                         f"clustering's margin {cl.margin:g} rad: {alone}")
    how = ("other `clusters` in the spec's [network] table (the given ones fail), or none "
           "there: --architecture 4c then finds them" if given else
           "--architecture 4c finds them, or give `clusters` in the spec's [network] table")
    lines.append(f"what would help: clusters with smaller diversity (4C architecture: {how}), "
                 "or components with a smaller essential phase (more symmetric interaction)")
    return "\n".join(lines)
