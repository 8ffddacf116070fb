"""Duals rebuilt from the slacks' eigenvalues (:func:`phasesync._barrier.eigen_duals`).

Near the optimum a Farkas certificate must resolve the dual functional to about the
margin, which is the rounding level of the inverse slacks ``S^{-1} / t``; the rebuilt
duals take the eigenvectors of ``S`` (accurate) and re-solve the near-singular part so
that the dual residual vanishes. Every candidate is still checked by
:func:`phasesync._sector.farkas_bound`.
"""

import numpy as np
import pytest

from phasesync import _barrier as B
from phasesync import _sector as S
from phasesync._alignment import AlignmentProblem
from phasesync._generate import congruent_phase_set


def _residual(prog, duals, alpha):
    """The dual residual off span(c, E^T), relative to the functional."""
    cs = S.lmi_sides(alpha, prog.op.real)
    Zs = S._hermitian_duals(duals, cs.size)
    g = prog.op.adjoint([np.einsum("a,akij->kij", cs, Zg) for Zg in Zs])
    Q = B.normal_space(prog.norm.c, prog.E)
    return float(np.linalg.norm(g - Q @ (Q.T @ g)) / np.linalg.norm(g))


def _near_optimal_solve(n, m, a0, seed, below):
    """A bracket, then a solve ``below`` its certified lower end with the margin scaled
    at the incumbent (the closing solve of the margin iteration)."""
    P = AlignmentProblem(congruent_phase_set(n, m, a0, seed))
    d = P.diversity(tol=1e-6)
    assert not d.unknown
    prog = P.program  # scaled at the incumbent by the bracket's last improvement
    level = d.lower - below
    return prog, level, prog.solve(level)


@pytest.mark.parametrize("n,m,a0,seed", [(8, 6, 1.0, 0), (30, 4, 1.0, 2), (10, 8, 0.8, 3),
                                         (10, 10, 1.0, 4)])
def test_rebuilt_duals_certify_just_below_the_diversity(n, m, a0, seed):
    prog, level, out = _near_optimal_solve(n, m, a0, seed, 2e-7)
    assert -1e-5 < out.margin < 0 and out.duals is not None and out.rebuild is not None
    Z = out.rebuild()
    assert Z is not None
    for Zg in S._hermitian_duals(Z, S.lmi_sides(level, prog.op.real).size):
        w = np.linalg.eigvalsh(Zg)
        assert w.min() >= -1e-12 * w.max()  # positive semidefinite
    rebuilt, barrier = _residual(prog, Z, level), _residual(prog, out.duals, level)
    # the residual the rebuild removes (m = 8, 10: the barrier's duals do not certify)
    assert rebuilt < 1e-5 and rebuilt < 0.01 * barrier
    fb = prog.farkas(Z, level)
    assert fb is not None and fb < 0  # a certificate, by the independent check
    assert prog.certify(out, 1e-6) is not None


def test_rebuilt_duals_keep_the_central_weights():
    # W = I + Delta with Delta the rounding of the near-singular eigenvalues: the rebuilt
    # duals stay close to the barrier's inverse slacks
    prog, level, out = _near_optimal_solve(10, 8, 0.8, 3, 2e-7)
    cs = S.lmi_sides(level, prog.op.real)
    for Zr, Zb in zip(S._hermitian_duals(out.rebuild(), cs.size),
                      S._hermitian_duals(out.duals, cs.size), strict=True):
        assert np.linalg.norm(Zr - Zb) <= 1e-3 * np.linalg.norm(Zb)


def test_eigen_duals_refuse_what_they_cannot_rebuild(monkeypatch):
    prog, level, out = _near_optimal_solve(8, 6, 1.0, 0, 2e-7)
    res = (prog.op, prog._R, S.lmi_sides(out.alpha, prog.op.real))
    x = out.x
    # no barrier parameter, a point outside the cone, or too many face unknowns: None
    assert B.eigen_duals(*res, x, -0.1, None, prog.norm.c) is None
    assert B.eigen_duals(*res, x, 10.0, 1e9, prog.norm.c) is None
    monkeypatch.setattr(B, "FACE_MAX", 1e-9)
    assert out.rebuild() is None


def test_certify_tries_the_rebuilt_duals_before_refining(monkeypatch):
    P = AlignmentProblem(congruent_phase_set(4, 3, 1.0, seed=3))
    prog = S.BarrierProgram(P.operator, P._N, P._E)
    refined = []

    def refine(*a, **k):
        refined.append(k.get("method"))
        return None

    def farkas(duals, alpha):
        return -1.0 if float(duals[0].flat[0]) == 5.0 else 1.0

    monkeypatch.setattr(S, "refine_duals", refine)
    monkeypatch.setattr(prog, "farkas", farkas)
    bad = [np.ones((2, 1, 3, 3))]
    out = S.SolveOutcome(0.5, "decided", "barrier", -1e-6, None, True, bad,
                         lambda: [np.full((2, 1, 3, 3), 5.0)])
    assert prog.certify(out, 1e-6) == 0.5
    assert refined == []  # certified by the rebuilt duals: no refinement
    out = S.SolveOutcome(0.5, "decided", "barrier", -1e-6, None, True, bad, lambda: None)
    assert prog.certify(out, 1e-6) is None
    assert refined == ["cholesky", "lstsq"]


def test_clearly_infeasible_levels_are_not_polished(monkeypatch):
    # margins below -UNPOLISHED_MARGIN return the last central point's duals: no polish,
    # and they still certify; the diversity is the same bracket either way
    mats = congruent_phase_set(10, 5, 1.0, 6)
    P = AlignmentProblem(mats)
    polished = []
    polish = B._polish

    def counted(*a, **k):
        polished.append(a[7])  # the margin
        return polish(*a, **k)

    monkeypatch.setattr(B, "_polish", counted)
    prog = S.BarrierProgram(P.operator, P._N, P._E)
    out = prog.solve(0.3)
    assert out.margin < -B.UNPOLISHED_MARGIN and polished == []
    assert prog.certify(out, 1e-6) is not None
    runs = {}
    default = B.UNPOLISHED_MARGIN
    for limit in (default, np.inf):  # inf: every infeasible level polished
        monkeypatch.setattr(B, "UNPOLISHED_MARGIN", limit)
        polished.clear()
        d = AlignmentProblem(mats).diversity(tol=1e-6)
        runs[limit] = (d.lower, d.upper, d.unknown, len(polished))
    (lo, hi, unknown, _), (lo2, hi2, unknown2, _) = runs.values()
    assert not unknown and not unknown2 and hi - lo <= 1e-6 and hi2 - lo2 <= 1e-6
    assert max(lo, lo2) <= min(hi, hi2)  # both brackets hold the diversity
    assert runs[default][3] < runs[np.inf][3]


def test_congruent_sets_are_reproducible_and_aligned_within_their_level():
    from phasesync._phase import max_abs_phase

    a = congruent_phase_set(5, 4, 0.9, seed=11)
    b = congruent_phase_set(5, 4, 0.9, seed=11)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], congruent_phase_set(5, 4, 0.9, seed=12)[0])
    # K0 (drawn first from the seed) aligns every member within the level
    rng = np.random.default_rng(11)
    K0 = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    assert max(max_abs_phase(A @ K0) for A in a) <= 0.9 + 1e-9
    d = AlignmentProblem(a).diversity(tol=1e-6)
    assert not d.unknown and d.lower <= 0.9 + 1e-9
