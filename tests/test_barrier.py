"""Newton steps of the structured barrier method (:mod:`phasesync._barrier`).

The exact Hessian products must agree with the assembled Hessian; a step whose factor
had to be regularised (an assembled Hessian made indefinite by rounding) must still be
the exact Newton step, refined by projected CG on the exact products; a factor kept
from an earlier step (large problems) must precondition CG to the same step; and the
tiled symmetrization of large Hessians must be exact.
"""

import numpy as np
import pytest

from phasesync import _barrier as B
from phasesync._alignment import AlignmentProblem
from phasesync._operators import _symmetrize


def _point(real, m=3, n=4, seed=1):
    rng = np.random.default_rng(seed)
    mats = [rng.standard_normal((m, m)) + (0 if real else 1j) * rng.standard_normal((m, m))
            for _ in range(n)]
    P = AlignmentProblem(mats)
    op, R = P.operator, P._N
    cs = B.lmi_sides(0.9, op.real)
    x = rng.standard_normal(op.d)
    s = -1e3  # deep inside: every slack positive definite
    st = B._State(op, R, cs, x, s)
    assert st.ok
    return op, R, cs, s, st, rng


@pytest.mark.parametrize("real", [False, True])
def test_exact_products_match_the_assembled_hessian(real):
    op, R, cs, s, st, rng = _point(real)
    g, hessian = B._assemble(op, R, cs, 1.0, s, st)
    H = hessian()
    for _ in range(3):
        v = rng.standard_normal(op.d + 1)
        Hv = B._hess_vec(op, R, cs, s, st, v)
        assert np.abs(H @ v - Hv).max() <= 1e-12 * np.abs(H).max() * np.abs(v).max() * op.d


def test_exact_products_match_the_assembled_hessian_of_a_scaling_operator():
    from phasesync._operators import ScalingOperator

    rng = np.random.default_rng(2)
    r = 6
    op = ScalingOperator(rng.standard_normal((r, r)) + 3 * np.eye(r))
    R = [np.eye(r)[None]]
    cs = B.lmi_sides(1.1, op.real)
    s = -1e3
    st = B._State(op, R, cs, rng.uniform(0.5, 2.0, r), s)
    assert st.ok
    H = B._assemble(op, R, cs, 1.0, s, st)[1]()
    v = rng.standard_normal(r + 1)
    np.testing.assert_allclose(B._hess_vec(op, R, cs, s, st, v), H @ v,
                               atol=1e-12 * np.abs(H).max() * np.abs(v).max() * r)


def test_a_sparse_scaling_operator_assembles_the_dense_hessian():
    """A graph's Laplacian block (sparse) multiplies the inverse slacks as a sparse
    matrix, and so does a margin scaling with its pattern; gradient and Hessian are those
    of the dense products."""
    import phasesync._operators as O
    from phasesync._generate import random_graph
    from phasesync._graph import laplacian_matrix

    r = O.SPARSE_FROM + 20
    L = laplacian_matrix(random_graph(r, "ring_chords", components=1, seed=2))
    L = L.toarray() if hasattr(L, "toarray") else np.asarray(L)
    rng = np.random.default_rng(3)
    M = L + np.diag(rng.uniform(0.5, 2.0, r) * (rng.random(r) < 0.3))
    p = rng.uniform(0.5, 2.0, r)
    Rs = (M * p[None, :] + (M * p[None, :]).T) / 2 + 4 * np.diag(np.abs(M).sum(1))
    R = [Rs[None]]

    def assembled(op, RT):
        cs = B.lmi_sides(1.1, op.real)
        st = B._State(op, R, cs, p, -1e3)
        assert st.ok
        g, hessian = B._assemble(op, R, cs, 1.0, -1e3, st, RT)
        return g, hessian()

    sparse = O.ScalingOperator(M)
    RT = B._sparse_scalings(R)
    assert sparse._MT is not None and RT[0] is not None
    g_s, H_s = assembled(sparse, RT)
    dense = O.ScalingOperator(M)
    dense._MT = None
    g_d, H_d = assembled(dense, None)
    np.testing.assert_allclose(g_s, g_d, rtol=1e-11, atol=1e-12 * np.abs(g_d).max())
    np.testing.assert_allclose(H_s, H_d, rtol=1e-10, atol=1e-12 * np.abs(H_d).max())


class _Dense:
    """Exact products of an explicit Hessian, with the interface of
    :class:`phasesync._barrier._ExactHessian`."""

    def __init__(self, H, basis=None):
        self.H, self.basis = H, basis

    def restricted(self, basis):
        return _Dense(self.H, basis)

    def __call__(self, v):
        if self.basis is None:
            return self.H @ v
        return self.basis.T @ (self.H @ (self.basis @ v))

    def curvature(self, v):
        w = v if self.basis is None else self.basis @ v
        return float(w @ self.H @ w)

    def with_curvature(self, v):
        return self(v), self.curvature(v)


def _kkt_solution(H, g, A):
    n, q = H.shape[0], A.shape[0]
    K = np.block([[H, A.T], [A, np.zeros((q, q))]])
    return np.linalg.solve(K, np.concatenate([-g, np.zeros(q)]))[:n]


def _spd(rng, n, cond):
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    w = np.geomspace(1.0, 1.0 / cond, n)
    D = np.exp(rng.uniform(-3, 3, n))  # a badly scaled diagonal (undone by Jacobi)
    return (D[:, None] * (Q * w) @ Q.T) * D[None, :]


def test_regularised_factor_is_refined_to_the_exact_step():
    rng = np.random.default_rng(3)
    n = 40
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    Hs = (Q * np.geomspace(1.0, 1e-9, n)) @ Q.T
    Hs /= np.sqrt(np.outer(np.diag(Hs), np.diag(Hs)))  # unit diagonal
    w, V = np.linalg.eigh(Hs)
    D = np.exp(rng.uniform(-3, 3, n))  # a badly scaled problem (undone by Jacobi)
    H = D[:, None] * Hs * D[None, :]
    # the "assembled" Hessian: exact plus a symmetric rounding-like error along the
    # least curvatures, making it indefinite at 1e-8 of its Jacobi-scaled diagonal
    Eh = (V[:, :3] * (np.array([-3e-8, 2e-8, -1e-8]) - w[:3])) @ V[:, :3].T
    Hf = D[:, None] * (Hs + Eh) * D[None, :]
    dg = np.sqrt(np.diag(Hf))
    assert np.linalg.eigvalsh(Hf / dg[:, None] / dg[None, :]).min() < -1e-9
    g = rng.standard_normal(n)
    A = rng.standard_normal((1, n))
    exact = _kkt_solution(H, g, A)

    newton = B._Newton(A, None, n - 1)
    newton.strict = True  # exact steps (the polish); the centering stops CG earlier
    dz, dec2 = newton.step(g, lambda *_: Hf, _Dense(H))
    assert newton.rung > 0 and B.REGULARISATIONS[newton.rung] >= B.REFINE_FROM
    err = np.sqrt((dz - exact) @ H @ (dz - exact) / (exact @ H @ exact))
    assert err < 1e-5
    assert abs(A @ dz).max() < 1e-10 * np.abs(A).max() * np.abs(dz).max()
    assert dec2 == pytest.approx(exact @ H @ exact, rel=1e-4)

    # the factored step alone (no exact products) is far off: the refinement matters
    unrefined = B._Newton(A, None, n - 1)
    unrefined.strict = True
    B_saved = B.REFINE_FROM
    try:
        B.REFINE_FROM = np.inf
        dz0, _ = unrefined.step(g, lambda *_: Hf, _Dense(H))
    finally:
        B.REFINE_FROM = B_saved
    err0 = np.sqrt((dz0 - exact) @ H @ (dz0 - exact) / (exact @ H @ exact))
    assert err0 > 100 * err


def test_kept_factor_preconditions_the_next_step():
    rng = np.random.default_rng(4)
    n = 60
    H0 = _spd(rng, n, 1e4)
    W = H0 @ rng.standard_normal((n, 3)) * 0.3
    H1 = H0 + W @ W.T  # the next step's Hessian: a rank-3 change of the factored one
    A = rng.standard_normal((2, n))
    g = rng.standard_normal(n)
    newton = B._Newton(A, None, B.LAG_FROM)  # large problem: keeps its factor
    assert newton.lag
    newton.step(g, lambda *_: H0, _Dense(H0))
    assert newton.factors == 1

    def never(*_):
        raise AssertionError("the kept factor should have been used")

    newton.strict = True
    dz, _ = newton.step(g, never, _Dense(H1))
    exact = _kkt_solution(H1, g, A)
    assert newton.factors == 1 and newton.cg > 0
    err = np.sqrt((dz - exact) @ H1 @ (dz - exact) / (exact @ H1 @ exact))
    assert err < 1e-4
    # a Hessian far from the kept factor: CG does not converge, a new factor is made
    H2 = _spd(rng, n, 1e6)
    dz2, _ = newton.step(g, lambda *_: H2, _Dense(H2))
    assert newton.factors == 2
    np.testing.assert_allclose(dz2, _kkt_solution(H2, g, A), rtol=1e-6,
                               atol=1e-8 * np.abs(dz2).max())


def test_equality_constrained_step_matches_the_kkt_solution():
    rng = np.random.default_rng(5)
    n = 30
    H = _spd(rng, n + 1, 1e3)
    E = np.linalg.qr(rng.standard_normal((n, 4)))[0].T  # orthonormal rows, on x only
    c = rng.standard_normal(n)
    A = np.hstack([np.vstack([c[None], E]), np.zeros((5, 1))])
    import scipy.linalg as sla
    newton = B._Newton(A, sla.null_space(E), n)
    g = rng.standard_normal(n + 1)
    dz, dec2 = newton.step(g, lambda *_: H, _Dense(H))
    exact = _kkt_solution(H, g, A)
    np.testing.assert_allclose(dz, exact, rtol=1e-8, atol=1e-10 * np.abs(exact).max())
    assert dec2 == pytest.approx(exact @ H @ exact, rel=1e-8)


@pytest.mark.parametrize("k", [7, 513, 1000])
def test_tiled_symmetrization_is_exact(k):
    H = np.random.default_rng(k).standard_normal((k, k))
    ref = (H + H.T) * 0.25
    _symmetrize(H, 0.25)
    assert np.array_equal(H, ref)


@pytest.mark.parametrize("real", [False, True])
def test_curvature_is_the_quadratic_form(real):
    op, R, cs, s, st, rng = _point(real)
    H = B._assemble(op, R, cs, 1.0, s, st)[1]()
    hv = B._ExactHessian(op, R, cs, s, st)
    for _ in range(3):
        v = rng.standard_normal(op.d + 1)
        assert hv.curvature(v) == pytest.approx(float(v @ H @ v), rel=1e-10)
        assert hv.curvature(v) == pytest.approx(float(v @ hv(v)), rel=1e-10)
        Hv, q = hv.with_curvature(v)
        assert np.array_equal(Hv, hv(v)) and q == hv.curvature(v)



@pytest.mark.parametrize("method", ["cholesky", "lstsq"])
def test_dual_refinement_solve_handles_singular_systems(method, monkeypatch):
    # refine_duals' Hessian solve: Cholesky regularised when singular, or least squares
    # (the fallback, up to LSTSQ_MAX_D unknowns: an SVD took over 40 s at d = 5000);
    # b in the range gives a y with Hs y ~ b
    import phasesync._sector as S

    rng = np.random.default_rng(6)
    V = rng.standard_normal((30, 20))
    Hs = V @ V.T
    Hs /= np.sqrt(np.outer(np.diag(Hs), np.diag(Hs)))
    b = Hs @ rng.standard_normal(30)
    y = S._psd_solve(Hs, b, method)
    assert y is not None
    assert np.linalg.norm(Hs @ y - b) <= 1e-6 * np.linalg.norm(b)
    Hpd = Hs + np.eye(30)
    np.testing.assert_allclose(S._psd_solve(Hpd, b, method), np.linalg.solve(Hpd, b),
                               rtol=1e-10)
    monkeypatch.setattr(S, "LSTSQ_MAX_D", 10)
    assert (S._psd_solve(Hpd, b, method) is None) == (method == "lstsq")


def test_certify_refines_by_cholesky_then_least_squares_then_raw(monkeypatch):
    # the certificate's fallbacks, in order, each tried only when the previous one
    # certifies nothing; a certificate is a negative Farkas bound of the duals tried
    import phasesync._sector as S

    rng = np.random.default_rng(3)
    mats = [rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3)) for _ in range(4)]
    P = AlignmentProblem(mats)
    prog = S.BarrierProgram(P.operator, P._N, P._E)
    tried = []
    raw = [np.zeros((2, 1, 3, 3))]

    def refine(op, duals, c, alpha, E, method):
        tried.append(method)
        return [np.full((2, 1, 3, 3), {"cholesky": 1.0, "lstsq": 2.0}[method])]

    def farkas(duals, alpha):
        tried.append(("farkas", float(duals[0].flat[0])))
        v = float(duals[0].flat[0])  # the raw duals certify only below the solve's level
        return -1.0 if v == state["good"] and (v != 0.0 or alpha < 0.5) else 1.0

    monkeypatch.setattr(S, "refine_duals", refine)
    monkeypatch.setattr(prog, "farkas", farkas)
    out = S.SolveOutcome(0.5, "decided", "barrier", -0.1, None, True, raw)
    state = {}
    for good, order, level in ((1.0, ["cholesky"], 0.5), (2.0, ["cholesky", "lstsq"], 0.5),
                               (0.0, ["cholesky", "lstsq"], 0.5 - 1e-6 / 16)):
        state["good"] = good
        tried.clear()
        assert prog.certify(out, 1e-6) == level
        assert [t for t in tried if isinstance(t, str)] == order
    state["good"] = 7.0
    assert prog.certify(out, 1e-6) is None


def test_barrier_parameter_grows_only_as_far_as_a_small_margin_needs():
    # x30 away from a decision; near one (small negative margin) no more than 1.1 times
    # the t whose gap nu / t decides it, and at least doubled
    nu = 4001.0
    assert B._next_t(1e3, 0.2, nu) == 3e4
    assert B._next_t(1e3, -0.2, nu) == 3e4
    s = -1.4e-6
    need = nu / (B.DECIDE_INFEASIBLE * abs(s))
    t = need / 20
    assert B._next_t(t, s, nu) == pytest.approx(1.1 * need)
    assert B._next_t(need, s, nu) == 2 * need  # past it (not decided yet): doubled


def test_final_centring_stops_at_the_rounding_floor(monkeypatch):
    """The polish ran all six exact Newton steps although quadratic convergence reached
    the rounding floor after one or two (decrements 2.7e-9, 6.4e-15, 2.3e-15, 4.4e-15,
    ...), each a fresh Hessian and factor; it now stops there at infeasible levels
    (margins below -POLISH_STALL_MARGIN), with the same bracket. (Every infeasible level
    is polished here: UNPOLISHED_MARGIN = inf.)"""
    rng = np.random.default_rng(5)
    mats = [rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4)) for _ in range(6)]
    steps = []
    polish, decrement = B._polish, B._decrement
    inside = [False]

    def counted_polish(*a, **k):
        inside[0] = True
        try:
            return polish(*a, **k)
        finally:
            inside[0] = False

    def counted_decrement(*a):
        steps.append(inside[0])
        return decrement(*a)

    monkeypatch.setattr(B, "_polish", counted_polish)
    monkeypatch.setattr(B, "_decrement", counted_decrement)
    monkeypatch.setattr(B, "UNPOLISHED_MARGIN", np.inf)
    runs = {}
    for stall in (np.inf, B.POLISH_STALL):  # inf: never stalls (every polish runs its steps)
        monkeypatch.setattr(B, "POLISH_STALL", stall)
        steps.clear()
        d = AlignmentProblem(mats).diversity(tol=1e-6)
        runs[stall] = (d.lower, d.upper, d.unknown, sum(steps))
    full, stopped = runs[np.inf], runs[B.POLISH_STALL]
    assert not full[2] and not stopped[2]
    assert stopped[0] == pytest.approx(full[0], abs=1e-8)
    assert stopped[1] == pytest.approx(full[1], abs=1e-8)
    assert stopped[3] < full[3]


def test_an_elongated_centering_ends_as_stalled(monkeypatch):
    # the mechanism, on a solve whose centerings take 6-20 steps each (39 in all at
    # level 1.2): with the cap lowered to 5 the solve ends as stalled, early
    from phasesync._generate import planted_phase_set
    from phasesync._sector import BarrierProgram

    P = AlignmentProblem(planted_phase_set(12, 5, 1.1, seed=3).matrices)
    prog = BarrierProgram(P.operator, P._N, P._E)
    x0 = P.initial_point()
    runs = {}
    monkeypatch.setattr(B, "RETREATS", 0)
    for cap in (10 ** 6, 5):
        monkeypatch.setattr(B, "CENTERING_STEPS", cap)
        runs[cap] = B.solve_margin(prog.op, prog._R, prog.norm.c, 1.2, x0, prog.E)
    assert runs[10 ** 6].status == "decided" and runs[10 ** 6].s > 0
    assert runs[5].status == "stalled"
    assert runs[5].newton_steps < runs[10 ** 6].newton_steps

    # and a whole diversity: a planted 8 x 8 set (n = 20, diversity 1) one of whose
    # centerings crawled on one machine (353 Newton steps in all without the cap, 107
    # with it; the path, and so the step counts, depend on the rounding of the BLAS
    # kernels: 103 and 99 on another): never more steps, both brackets hold the diversity
    from phasesync import _sector

    steps = []
    solve = _sector.solve_margin

    def counted(*args, **kwargs):
        res = solve(*args, **kwargs)
        steps.append(res.newton_steps)
        return res

    monkeypatch.setattr(_sector, "solve_margin", counted)
    planted = planted_phase_set(20, 8, 1.0, seed=3)
    out = {}
    for cap in (10 ** 6, 25):
        monkeypatch.setattr(B, "CENTERING_STEPS", cap)
        steps.clear()
        d = AlignmentProblem(planted.matrices).diversity(1e-6)
        assert d.outcome.label == "certified"
        assert d.lower - 1e-9 <= planted.diversity <= d.upper + 1e-9
        out[cap] = sum(steps)
    assert out[25] <= out[10 ** 6]


def test_a_long_centering_retreats_to_a_shorter_step(monkeypatch):
    # the same solve with the cap at 8 steps: without a retreat the x30 step's centering
    # reaches the cap and the solve ends as stalled (margin -0.0015, undecided); with
    # one, the barrier parameter goes back to the last central point's times sqrt(30),
    # and the solve decides feasible, as the uncapped one does
    from phasesync._generate import planted_phase_set
    from phasesync._sector import BarrierProgram

    P = AlignmentProblem(planted_phase_set(12, 5, 1.1, seed=3).matrices)
    prog = BarrierProgram(P.operator, P._N, P._E)
    x0 = P.initial_point()
    monkeypatch.setattr(B, "CENTERING_STEPS", 8)
    runs = {}
    for retreats in (0, B.RETREATS):
        monkeypatch.setattr(B, "RETREATS", retreats)
        runs[retreats] = B.solve_margin(prog.op, prog._R, prog.norm.c, 1.2, x0, prog.E)
    assert B.RETREATS > 0
    assert runs[0].status == "stalled"
    assert runs[B.RETREATS].status == "decided" and runs[B.RETREATS].s > 0
    monkeypatch.setattr(B, "CENTERING_STEPS", 10 ** 6)
    free = B.solve_margin(prog.op, prog._R, prog.norm.c, 1.2, x0, prog.E)
    assert runs[B.RETREATS].s == pytest.approx(free.s, rel=0.05)


def test_an_accretive_start_stops_at_the_first_positive_margin():
    # the warm start of large sets needs a strictly feasible point only
    from phasesync._alignment import ALPHA_MAX
    from phasesync._generate import planted_phase_set
    from phasesync._sector import BarrierProgram, worst_phase

    P = AlignmentProblem(planted_phase_set(12, 5, 1.1, seed=3).matrices)
    prog = BarrierProgram(P.operator, P._N, P._E)
    x0 = P.initial_point()
    runs = {flag: B.solve_margin(prog.op, prog._R, prog.norm.c, ALPHA_MAX, x0, prog.E,
                                 accretive=flag) for flag in (False, True)}
    full, first = runs[False], runs[True]
    assert first.status == "decided" and 0 < first.s <= full.s + full.gap
    assert first.newton_steps < full.newton_steps
    assert worst_phase(prog, first.x) < np.pi / 2  # strictly accretive on every member


def test_a_level_decided_feasible_is_not_polished(monkeypatch):
    # its point is all the caller uses; the polish (exact centering for the duals) cost
    # half the Hessian factors at m = 50
    from phasesync._generate import planted_phase_set
    from phasesync._sector import BarrierProgram, worst_phase

    P = AlignmentProblem(planted_phase_set(12, 5, 1.1, seed=3).matrices)
    prog = BarrierProgram(P.operator, P._N, P._E)
    x0 = P.initial_point()
    calls = []
    polish = B._polish

    def counted(*args, **kwargs):
        calls.append(1)
        return polish(*args, **kwargs)

    monkeypatch.setattr(B, "_polish", counted)
    feasible = B.solve_margin(prog.op, prog._R, prog.norm.c, 1.2, x0, prog.E)
    assert feasible.status == "decided" and feasible.s > 0 and feasible.duals is None
    assert not calls
    assert worst_phase(prog, feasible.x) < 1.2  # the point is strictly inside the sector
    infeasible = B.solve_margin(prog.op, prog._R, prog.norm.c, 1.0, x0, prog.E)
    assert infeasible.s <= 0 and infeasible.duals is not None and calls
    # and the whole diversity still closes, certified, on the planted value
    d = P.diversity(1e-6)
    assert not d.unknown and d.lower - 1e-9 <= 1.1 <= d.upper + 1e-9


@pytest.mark.parametrize("lower", [False, True])
def test_cholesky_solve_matches_scipy(lower):
    """The two-triangular-solve path for vectors (BLAS dtrsv) gives cho_solve's answer,
    for either triangle, and leaves the right-hand side alone; matrices go to cho_solve."""
    import scipy.linalg as sla

    from phasesync._linalg import cholesky_solve

    rng = np.random.default_rng(5)
    H = _spd(rng, 30, 1e3)
    cf = sla.cho_factor(H, lower=lower)
    b = rng.standard_normal(30)
    b0 = b.copy()
    x = cholesky_solve(cf, b)
    np.testing.assert_array_equal(b, b0)
    np.testing.assert_allclose(x, sla.cho_solve(cf, b), rtol=1e-12)
    np.testing.assert_allclose(H @ x, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())
    Bm = rng.standard_normal((30, 3))
    np.testing.assert_allclose(cholesky_solve(cf, Bm), sla.cho_solve(cf, Bm), rtol=1e-12)


def test_regularised_cholesky_into_a_buffer_keeps_its_input():
    """Factoring into a kept buffer gives the same factor as a fresh copy, also after a
    failed rung (the input is restored and copied again), and the input is unchanged."""
    import scipy.linalg as sla

    rng = np.random.default_rng(6)
    n = 25
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    Hs = (Q * np.r_[-1e-10, np.geomspace(1.0, 1e-3, n - 1)]) @ Q.T  # indefinite by 1e-10
    Hs = (Hs + Hs.T) / 2
    H0 = Hs.copy()
    regs = (0.0, 1e-8)
    fresh, i0 = B.regularised_cholesky(Hs, regs)
    buf = np.empty((n, n), order="F")
    kept, i1 = B.regularised_cholesky(Hs, regs, into=buf)
    assert i0 == i1 == 1
    np.testing.assert_array_equal(Hs, H0)
    assert kept[0] is buf
    up = np.triu if not kept[1] else np.tril
    np.testing.assert_allclose(up(kept[0]), up(fresh[0]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sla.cho_solve(kept, H0[:, 0]), sla.cho_solve(fresh, H0[:, 0]),
                               rtol=1e-10)


def test_kept_buffers_give_the_same_steps(monkeypatch):
    """A large problem's Newton keeps its Hessian, scaled copy and factor buffers from step
    to step; the steps are those of fresh arrays (to rounding: the buffer is factored from
    the transposed copy, the same numbers up to the order of the Jacobi scaling), also
    across a new factor that overwrites the buffer of the one CG was preconditioned by,
    and the same bits run to run."""
    rng = np.random.default_rng(7)
    n = 60
    H0 = _spd(rng, n, 1e4)
    W = H0 @ rng.standard_normal((n, 3)) * 0.3
    H1 = H0 + W @ W.T
    H2 = _spd(rng, n, 1e6)
    A = rng.standard_normal((2, n))
    g = rng.standard_normal(n)

    def run():
        newton = B._Newton(A, None, B.LAG_FROM)
        newton.strict = True
        steps = []
        for H in (H0, H1, H2, H1):
            def hessian(out=None, work=None, H=H):
                if out is None:
                    return H.copy()
                out[...] = H
                return out
            steps.append(newton.step(g, hessian, _Dense(H))[0].copy())
        return steps, newton

    kept, newton = run()
    # the scaled copy is made only for a factor that fails (none here)
    assert set(newton._buffers) >= {"H", "factor"} and "Hs" not in newton._buffers
    assert newton.factors >= 2
    again, _ = run()
    monkeypatch.setattr(B._Newton, "workspace", lambda self, *a, **k: None)
    fresh, _ = run()
    for a, b, c in zip(kept, again, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(a, c, rtol=1e-9, atol=1e-12 * np.abs(c).max())
    np.testing.assert_allclose(kept[2], _kkt_solution(H2, g, A), rtol=1e-6,
                               atol=1e-8 * np.abs(kept[2]).max())


def test_a_failed_factor_in_the_buffer_retries_regularised(monkeypatch):
    """A large problem's Hessian is scaled and factored in the factor's buffer; one that
    does not factor there (indefinite by rounding) is retried regularised from a scaled
    copy: the same step as without buffers, and the rung that factored is recorded."""
    rng = np.random.default_rng(8)
    n = 40
    H = _spd(rng, n, 1e3)
    w, V = np.linalg.eigh(H)
    H = H - 2 * w[0] * np.outer(V[:, 0], V[:, 0])  # indefinite: no unregularised factor
    A = rng.standard_normal((1, n))
    g = rng.standard_normal(n)

    def step(buffered):
        newton = B._Newton(A, None, B.LAG_FROM if buffered else 2)
        newton.strict = True

        def hessian(out=None, work=None):
            if out is None:
                return H.copy()
            out[...] = H
            return out
        return newton.step(g, hessian, _Dense(H))[0], newton

    kept, newton = step(True)
    fresh, plain = step(False)
    assert "Hs" in newton._buffers and newton.rung > 0 and newton.rung == plain.rung
    np.testing.assert_allclose(kept, fresh, rtol=1e-9, atol=1e-12 * np.abs(fresh).max())
