"""The linear closed loop of a network with its controllers, per strongly connected block.

Agents share one canonical modal realization ``(A0, B0, C_i)`` fixed by the common modes
(:func:`phasesync._simulate.canonical_states`): ``x_i+ = A0 x_i + B0 u_i``, ``y_i = C_i x_i``.
Controllers in state space ``(A_g, B_g, C_g, D_g)`` (gain included) act on
``e = -(L kron I_m) y`` and give ``u``. In the Frobenius order of the Laplacian (eq. (9))
the closed loop is block lower triangular, one diagonal block per strongly connected
component ``j`` (agents of ``P_j``, Laplacian ``L_jj``), so its spectrum is the union of the
blocks' spectra:

* the root block keeps ``m`` copies of every persistent mode on the unit circle for every
  gain (``L_11 1 = 0``: the synchronized trajectory); its other eigenvalues and those of
  every follower block (``L_jj`` nonsingular) must lie strictly inside the unit disk. Their
  largest modulus is the spectral radius of the disagreement dynamics;
* each block is sparse (block-diagonal agents and controllers, sparse ``L_jj``): dense
  eigenvalues for small blocks, ARPACK (largest modulus, the persistent ones identified
  by matching) with Ritz residuals for large ones.

The loop seen by the nonlinear parts (injection at ``y``, output ``u``) has the persistent
modes as unobservable modes (on the synchronized subspace ``e = 0`` and the controller
states vanish): :func:`small_gain_system` removes them exactly (the subspace is known in
closed form, ``x_{i,l} = N_{l,i}^{-1} w``) and returns a stable realization.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ._linalg import eig_left_right, eigvals, match_poles, sparse_block_diag, start_vector
from ._network import Network
from ._tolerances import is_real_mode

__all__ = ["AgentSide", "agent_side", "ComponentLoop", "component_loops", "RadiusResult",
           "disagreement_radius", "persistent_poles", "small_gain_system",
           "component_small_gain_systems", "DENSE_STATES", "DENSE_ASSEMBLY"]

#: Blocks up to this many states use dense eigenvalues (single-threaded, ~1 s at 1500).
DENSE_STATES = 1500
#: ARPACK restarts per solve (``ncv`` products each; up to :data:`DENSE_STATES` states,
#: more above: :func:`arpack_restarts`) before a block of up to
#: :data:`ARPACK_FALLBACK_STATES` states is solved dense instead: on a 120-agent
#: directed ring (840 states, its eigenvalues crowded near the unit circle) each solve
#: of the gain search took 18.6 s and 227,000 products, where dense ones take 0.4 s.
ARPACK_RESTARTS = 200
ARPACK_FALLBACK_STATES = 4000

#: The rounding allowance of the certificate (:attr:`RadiusResult.upper`) covers the
#: eigenvalues of modulus above this: the first-order condition bound holds for simple
#: eigenvalues, and the FIR controllers' delay chains are Jordan blocks at 0 (infinite
#: condition number, perturbed by far less than 1/2 at double precision).
BOUND_FROM = 0.5
#: Components up to this many loop states are assembled dense and stored sparse (the
#: embedded example's gain search builds a hundred loops of 18-42 states: the sparse
#: products of their small blocks took 2.6 ms a loop, the dense ones 0.4 ms).
DENSE_ASSEMBLY = 200


_real_mode = is_real_mode


def persistent_poles(omegas, m: int) -> list[complex]:
    """The ``m`` copies of every persistent pole (and of its conjugate)."""
    poles: list[complex] = []
    for w in omegas:
        p = complex(np.exp(1j * w))
        poles += [p] * m
        if not _real_mode(w):
            poles += [np.conj(p)] * m
    return poles


@dataclass(frozen=True)
class AgentSide:
    """The agents' side of every closed loop of one network (no controllers).

    Attributes
    ----------
    A0, B0 : ndarray
        Canonical realization shared by all agents, ``(p, p)`` and ``(p, m)``.
    C : (n, m, p) ndarray
        Output matrices (the residues).
    L : (n, n) csr_matrix
    components : list of int ndarrays
        Agents of each strongly connected component, root first.
    omegas : ndarray
    """

    A0: NDArray
    B0: NDArray
    C: NDArray
    L: sp.csr_matrix
    components: list
    omegas: NDArray
    #: per component ``j``: its controller-free blocks ``(E, A_x, B_x)`` of
    #: :func:`component_loops`, built once (the polish evaluates the radius of a hundred
    #: controllers: the sparse Kronecker products were half of its time)
    _agent_blocks: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.C.shape[0]

    @property
    def m(self) -> int:
        """Inputs = outputs per agent."""
        return self.B0.shape[1]

    @property
    def p(self) -> int:
        """States per agent."""
        return self.A0.shape[0]

    def persistent_at(self, z: complex) -> NDArray:
        """``Pbar_i(z) = C_i (zI - A0)^{-1} B0`` for every agent, ``(n, m, m)``."""
        R = np.linalg.solve(z * np.eye(self.p) - self.A0, self.B0)
        return self.C @ R


def agent_side(network: Network, components=None) -> AgentSide:
    """Assemble :class:`AgentSide` (``components`` from the Frobenius form by default)."""
    from ._graph import decompose
    from ._simulate import canonical_states

    A0, B0, C, _ = canonical_states(network)
    L = sp.csr_matrix(network.laplacian(dense=False))
    if components is None:
        components = decompose(L).components
    return AgentSide(A0, B0, C, L, [np.asarray(c, dtype=np.intp) for c in components],
                     np.asarray(network.omegas, dtype=float))


def _controller_blocks(mats, index):
    """Block-diagonal ``(A_c, B_c, C_c, D_c)`` over the agents ``index`` (sparse) from the
    groups' realizations ``mats``."""
    if not mats[0][0].size:
        return None, None, None, sparse_block_diag([mats[g][3] for g in index])
    return tuple(sparse_block_diag([mats[g][k] for g in index]) for k in range(4))


def _dense_ops():
    """Block operations on dense arrays (``diag``, ``kron``, ``eye``, ``zeros``, ``stack``)."""
    return (lambda b: sla.block_diag(*b)), np.kron, np.eye, np.zeros, np.block


def _sparse_ops():
    """The same on CSR matrices."""
    return (sparse_block_diag, (lambda a, b: sp.kron(a, b, format="csr")),
            (lambda n: sp.eye(n, format="csr")), sp.csr_matrix,
            (lambda rows: sp.bmat(rows, format="csr")))


def _loop_matrices(side: AgentSide, j: int, mats, index, dense: bool):
    """``(A_a, A_b)`` of component ``j`` (CSR), assembled dense (small loops,
    :data:`DENSE_ASSEMBLY`) or sparse; the controller-free blocks ``(E, A_x, B_x)`` are
    built once per side and kind (``side._agent_blocks``)."""
    diag, kron, eye, zeros, stack = _dense_ops() if dense else _sparse_ops()
    J = side.components[j]
    key = ("dense", j) if dense else j
    blocks = side._agent_blocks.get(key)
    if blocks is None:
        Ljj = side.L[J][:, J]
        I = eye(len(J))  # noqa: E741
        blocks = side._agent_blocks[key] = (
            -(kron(Ljj.toarray() if dense else Ljj, eye(side.m)) @ diag(list(side.C[J]))),
            kron(I, side.A0), kron(I, side.B0))
    E, Ax, Bx = blocks
    Dc = diag([mats[g][3] for g in index])
    if not mats[0][0].size:
        A_a, A_b = Ax, Bx @ Dc @ E
    else:
        Ac, Bc, Cc = (diag([mats[g][k] for g in index]) for k in range(3))
        P, X = Ac.shape[0], Ax.shape[0]
        A_a = stack([[Ax, zeros((X, P))], [Bc @ E, Ac]])
        A_b = stack([[Bx @ Dc @ E, Bx @ Cc], [zeros((P, X)), zeros((P, P))]])
    return (sp.csr_matrix(A_a), sp.csr_matrix(A_b)) if dense else (A_a, A_b)


@dataclass(frozen=True)
class ComponentLoop:
    """Closed loop of one component: ``z+ = (A_a + eps A_b) z``, ``z = [x_J; xi_J]``.

    ``A_b`` carries the controllers' output (``C_c``, ``D_c``), so a common gain ``eps``
    scales it; with controllers given as applied, ``eps = 1``.
    """

    agents: NDArray
    A_a: sp.csr_matrix
    A_b: sp.csr_matrix
    root: bool
    n_persistent: int
    #: the last top Ritz vector (warm start of the next ARPACK solve at a nearby gain),
    #: and ``"dense"`` once ARPACK stalled or broke down on it (solved dense from then on,
    #: up to ``DENSE_STATES`` states)
    warm: dict = field(default_factory=dict, compare=False, repr=False)

    def matrix(self, eps: float = 1.0) -> sp.csr_matrix:
        """The block's state matrix at gain ``eps``."""
        return (self.A_a + eps * self.A_b).tocsr()

    @property
    def size(self) -> int:
        """Number of states."""
        return self.A_a.shape[0]


def component_loops(side: AgentSide, ctrls, index, which=None) -> list[ComponentLoop]:
    """The diagonal blocks of the closed loop (see the module notes).

    Parameters
    ----------
    side : AgentSide
    ctrls : list of controllers
        Objects with ``state_space()`` (:mod:`phasesync._controllers`), one per group.
    index : (n,) int array_like
        Controller group of every agent.
    which : collection of int, optional
        Only these components (in order; all by default).
    """
    index = np.asarray(index)
    mats = [c.state_space() for c in ctrls]
    out = []
    for j, J in enumerate(side.components):
        if which is not None and j not in which:
            continue
        states = len(J) * side.p + sum(mats[g][0].shape[0] for g in index[J])
        A_a, A_b = _loop_matrices(side, j, mats, index[J], states <= DENSE_ASSEMBLY)
        out.append(ComponentLoop(np.asarray(J), A_a, A_b, j == 0, _persistent(side, j)))
    return out


def _persistent(side: AgentSide, j: int) -> int:
    """Persistent eigenvalues of block ``j``'s loop (the root's only)."""
    return len(persistent_poles(side.omegas, side.m)) if j == 0 else 0


@dataclass(frozen=True)
class RadiusResult:
    """Spectral radius of the disagreement dynamics.

    Attributes
    ----------
    radius : float
        Largest modulus over every block, the persistent eigenvalues of the root block
        removed.
    mode_residual : float
        Largest distance of a removed eigenvalue from its persistent mode.
    ritz_residual : float
        Largest ``||A v - lambda v|| / ||v||`` of the eigenpairs that decide (0 for dense).
    per_component : tuple of float
    method : str
        ``"dense"``, ``"arpack"`` or ``"mixed"``.
    converged : bool
        Every iterative solve converged (a dense solve always does).
    upper : float or None
        With ``bound=True``: the largest ``|lambda_k| + n u ||A||_F kappa_k`` over the
        eigenvalues of the dense blocks that must lie inside the disk, of modulus above
        :data:`BOUND_FROM` (``A`` balanced, as LAPACK balances it; ``kappa_k`` the
        condition number of ``lambda_k`` from its left and right eigenvectors, ``u`` the
        unit roundoff, ``n`` the block's states: the first-order rounding bound of a
        backward-stable eigensolver, LAPACK's ``EPS * ANORM / RCONDE``, with the factor
        ``n`` for the rounding of the loop's assembly and units, which a follower block
        with an eigenvalue 1 - 1.3e-20, computed as 1 - 3e-15, exceeded without it), and
        the radius of the ARPACK blocks; ``None`` without a bound.
    """

    radius: float
    mode_residual: float
    ritz_residual: float
    per_component: tuple
    method: str
    converged: bool = True
    upper: float | None = None


def arpack_restarts(n: int) -> int:
    """ARPACK's restart budget on a block of ``n <= ARPACK_FALLBACK_STATES`` states before
    it is solved dense: :data:`ARPACK_RESTARTS`, growing as ``n^2`` above
    :data:`DENSE_STATES` (a restart costs ``O(n)``, a dense solve ``O(n^3)``): on a
    follower loop of 3335 states ARPACK failed after 200 restarts (1.3 s) and converged
    after 1000 (2.5 s), where the dense solve took 9.5 s."""
    return max(ARPACK_RESTARTS, round(ARPACK_RESTARTS * (n / DENSE_STATES) ** 2))


def _block_radius(loop: ComponentLoop, eps: float, poles, dense_limit: int,
                  tol: float = 1e-12, bound: bool = False):
    """``(radius, mode residual, Ritz residual, method, converged, upper)`` of one block
    (``upper``: :attr:`RadiusResult.upper`, the radius itself without ``bound``)."""
    A = loop.matrix(eps)
    npers = loop.n_persistent
    if A.shape[0] <= dense_limit or loop.warm.get("dense"):
        Ad = A.toarray()
        if bound:  # balanced as LAPACK's eigensolver balances (exact: powers of two)
            Ad = sla.matrix_balance(Ad)[0]
            lam, VL, VR = eig_left_right(Ad)
        else:
            lam = eigvals(Ad)
        keep, worst = match_poles(lam, poles if loop.root else [])
        rest = np.abs(lam[keep])
        r = float(rest.max()) if rest.size else 0.0
        up = r
        near = rest > BOUND_FROM
        if bound and near.any():  # unit-norm eigenvectors: kappa_k = 1 / |y_k^H x_k|
            idx = np.flatnonzero(keep)[near]
            dot = np.abs(np.sum(VL[:, idx].conj() * VR[:, idx], axis=0))
            delta = Ad.shape[0] * np.finfo(float).eps * np.linalg.norm(Ad)
            err = delta / np.maximum(dot, 1e-300)
            up = max(r, float(np.max(rest[near] + err)))
        return r, worst, 0.0, "dense", True, up
    k = min(A.shape[0] - 2, npers + 6)
    ncv = min(A.shape[0] - 1, max(2 * k + 1, 60))
    converged = True
    v0 = loop.warm.get("v")
    if v0 is None:
        v0 = start_vector(A.shape[0])
    small = A.shape[0] <= ARPACK_FALLBACK_STATES
    try:
        lam, V = spla.eigs(A, k=k, which="LM", tol=tol, ncv=ncv, v0=v0,
                           maxiter=arpack_restarts(A.shape[0]) if small else 50000)
    except (spla.ArpackNoConvergence, spla.ArpackError) as exc:
        stalled = isinstance(exc, spla.ArpackNoConvergence)  # else a breakdown
        if small:  # a crowded spectrum: dense costs less than ARPACK's restarts (and at
            # the next gains too, up to DENSE_STATES: the loop is solved dense from now on;
            # a larger block's dense solve, 20 s at 4000 states, may cost more than ARPACK
            # at a gain where it converges)
            loop.warm["dense"] = A.shape[0] <= DENSE_STATES
            return _block_radius(loop, eps, poles, A.shape[0], tol, bound)
        if not stalled:
            raise
        lam, V, converged = exc.eigenvalues, exc.eigenvectors, False
        if lam.size <= npers:
            return float("nan"), float("nan"), float("inf"), "arpack", False, float("nan")
    keep, worst = match_poles(lam, poles if loop.root else [])
    res = np.linalg.norm(A @ V - V * lam[None, :], axis=0) / np.linalg.norm(V, axis=0)
    rest = np.flatnonzero(keep)
    top = rest[int(np.argmax(np.abs(lam[rest])))]
    # warm start: the decisive vector and the persistent ones (real combination)
    loop.warm["v"] = np.real(V[:, top]) + np.imag(V[:, top]) + 1e-3 * np.real(V).sum(axis=1)
    r = float(np.abs(lam[top]))
    return r, worst, float(res[top]), "arpack", converged, r


def disagreement_radius(loops: list[ComponentLoop], omegas, m: int, eps: float = 1.0,
                        dense_limit: int = DENSE_STATES, tol: float = 1e-12,
                        bound: bool = False) -> RadiusResult:
    """Spectral radius of the disagreement dynamics at gain ``eps`` (module notes);
    ``tol``: ARPACK's relative tolerance of the Ritz values (blocks above
    ``dense_limit``); ``bound``: also the rounding bound :attr:`RadiusResult.upper` (the
    dense blocks' eigenvectors, for the certificate)."""
    poles = persistent_poles(omegas, m)
    radii, worst, ritz, methods, conv, ups = [], 0.0, 0.0, set(), True, []
    for loop in loops:
        r, w, res, meth, ok, up = _block_radius(loop, eps, poles, dense_limit, tol, bound)
        radii.append(r)
        ups.append(up)
        worst = max(worst, w)
        ritz = max(ritz, res)
        methods.add(meth)
        conv = conv and ok
    method = methods.pop() if len(methods) == 1 else "mixed"
    return RadiusResult(float(max(radii)), worst, ritz, tuple(radii), method, conv,
                        float(max(ups)) if bound else None)


def synchronized_basis(side: AgentSide, residues: list[NDArray], P: int) -> NDArray:
    """Orthonormal basis of the synchronized subspace of the whole closed loop.

    In the canonical coordinates each mode ``l`` occupies an ``m`` (real mode) or ``2m``
    (``(Re, Im)`` of ``zeta``) block of every agent's state and ``y_i = N_{l,i} x_{i,l}``
    (resp. ``2 Re(N_{l,i} zeta_i)``). Synchronized motion ``e = 0`` with controller
    states 0 is ``x_{i,l} = N_{l,i}^{-1} w`` for a common ``w`` (complex for complex
    modes): dimension ``m`` per real mode, ``2m`` per complex one. ``residues``:
    ``(n, m, m)`` stacks, one per mode; ``P``: controller states per agent.
    """
    n, m, p = side.n, side.m, side.p
    cols = []
    off = 0
    for w, Nl in zip(side.omegas, residues, strict=True):
        Ninv = np.linalg.inv(Nl)  # (n, m, m)
        width = m if _real_mode(w) else 2 * m
        for k in range(m):
            for part in ((1.0,) if _real_mode(w) else (1.0, 1j)):
                v = np.zeros((n, p + P))
                zeta = Ninv[:, :, k] * part  # N_i^{-1} (part e_k)
                v[:, off:off + m] = zeta.real
                if not _real_mode(w):
                    v[:, off + m:off + 2 * m] = zeta.imag
                cols.append(_agent_major_to_loop(v, n, p, P))
        off += width
    Q, _ = np.linalg.qr(np.column_stack(cols))
    return Q


def _agent_major_to_loop(v: NDArray, n: int, p: int, P: int) -> NDArray:
    """``(n, p + P)`` per-agent states -> the loop's ``[x_1..x_n, xi_1..xi_n]`` order."""
    return np.concatenate([v[:, :p].reshape(-1), v[:, p:].reshape(-1)])


def small_gain_system(side: AgentSide, ctrls, index, residues: list[NDArray],
                      reduce: bool = True, channels=None):
    """Stable realization ``(A, B, C, D)`` of the loop seen by the nonlinear parts, and
    the residual ``max |C S|`` of the removed subspace (0 when nothing is removed).

    Injection ``delta`` at ``y`` (``e = -(L kron I)(y + delta)``), output ``u``:
    ``A`` the whole closed loop, ``B = [-B_x D_c L_k; -B_c L_k]``, ``C = [D_c E, C_c]``,
    ``D = -D_c L_k`` (``L_k = L kron I_m``, ``E = -L_k blockdiag(C_i)``), dense. With
    ``reduce`` (``L`` a Laplacian: ``L 1 = 0``) the synchronized subspace ``S`` is
    invariant and unobservable (``C S = 0``); with ``Q`` an orthonormal basis of
    ``S^perp`` the realization ``(Q^T A Q, Q^T B, C Q, D)`` has the same transfer function
    and no persistent mode (checked). Without it (a follower block's grounded ``L_jj``,
    whose loop has no persistent mode) the realization is returned as it is.

    ``channels``: ``(d, e)``, ``(m,)`` factors of an injection given in other output
    units than ``side``'s (``delta_side = diag(d) delta``; the columns of ``B`` and ``D``
    scaled) and of an output ``u`` read in other input units (``u = diag(e) u_side``; the
    rows of ``C`` and ``D`` scaled), so that the loop of channels balanced
    (:class:`phasesync._units.ChannelBalance`) is bounded for the nonlinear parts as
    given: ``E T_side D``.
    """
    n, m = side.n, side.m
    index = np.asarray(index)
    Lk = sp.kron(side.L, sp.eye(m), format="csr")
    Cy = sparse_block_diag(side.C)
    E = -(Lk @ Cy)
    I = sp.eye(n, format="csr")  # noqa: E741
    Ax = sp.kron(I, side.A0, format="csr")
    Bx = sp.kron(I, side.B0, format="csr")
    Ac, Bc, Cc, Dc = _controller_blocks([c.state_space() for c in ctrls], index)
    if Ac is None:
        A = (Ax + Bx @ Dc @ E).toarray()
        B = (-(Bx @ Dc @ Lk)).toarray()
        C = (Dc @ E).toarray()
        P = 0
    else:
        P = Ac.shape[0] // n
        A = sp.bmat([[Ax + Bx @ Dc @ E, Bx @ Cc], [Bc @ E, Ac]]).toarray()
        B = sp.vstack([-(Bx @ Dc @ Lk), -(Bc @ Lk)]).toarray()
        C = sp.hstack([Dc @ E, Cc]).toarray()
    D = (-(Dc @ Lk)).toarray()
    if channels is not None:
        cols = np.tile(np.asarray(channels[0], dtype=float), n)
        rows = np.tile(np.asarray(channels[1], dtype=float), n)[:, None]
        B = B * cols
        C = C * rows
        D = rows * D * cols
    if not reduce:
        return A, B, C, D, 0.0
    S = synchronized_basis(side, residues, P)
    Qfull, _ = np.linalg.qr(np.column_stack([S, np.eye(A.shape[0])]))
    Q = Qfull[:, S.shape[1]:A.shape[0]]
    return Q.T @ A @ Q, Q.T @ B, C @ Q, D, float(np.abs(C @ S).max() if S.size else 0.0)


def component_small_gain_systems(side: AgentSide, ctrls, index, residues: list[NDArray],
                                 which=None, channels=None):
    """:func:`small_gain_system` of every strongly connected component's own loop.

    In the Frobenius order the map ``T`` from the injections ``delta`` to the controller
    outputs ``u`` is block lower triangular (``u_j`` reads the states of components
    ``<= j`` through row ``j`` of ``L``, ``delta_j`` drives those of components
    ``>= j``), and its diagonal block ``T_jj`` is the loop of component ``j`` alone, with
    ``L_jj`` (grounded for a follower). Yields ``(j, agents, (A, B, C, D, leak))``; the
    root's persistent modes are removed (``reduce``), a follower's loop is stable as it
    is. ``which``: the components to build (all by default); ``channels``: see
    :func:`small_gain_system`.
    """
    index = np.asarray(index)
    for j, J in enumerate(side.components):
        if which is not None and j not in which:
            continue
        J = np.asarray(J, dtype=np.intp)
        sub = AgentSide(side.A0, side.B0, side.C[J], sp.csr_matrix(side.L[J][:, J]),
                        [np.arange(len(J))], side.omegas)
        yield j, J, small_gain_system(sub, ctrls, index[J], [R[J] for R in residues],
                                      reduce=(j == 0), channels=channels)
