"""Local descent, active sets and the trust rules of the diversity solver."""

import numpy as np
import pytest

from phasesync._descent import accretive_point, branches, local_descent
from phasesync._sector import (
    ActiveSetProgram,
    SectorProgram,
    SolveOutcome,
    block_scores,
    minimize_sector,
)
from phasesync.alignment import AlignmentProblem, diversity
from phasesync.phase import accretive_phases, max_abs_phase
from test_alignment import alignable, check_certificate


def _problem(n, seed, a0=0.8):
    rng = np.random.default_rng(seed)
    return alignable(n, 2, a0, rng)


def test_branches_are_tangents_of_phases_with_exact_gradients():
    P = AlignmentProblem(_problem(6, 1))
    xa = accretive_point(P._basis, P.initial_point(), P._E)
    assert xa is not None
    val, grad = branches(P._basis, xa)
    ph = accretive_phases(P.program.blocks(xa)[0])
    n = ph.size  # every eigenvalue, then its negative
    assert np.allclose(val[:n].reshape(ph.shape), np.tan(ph), atol=1e-10)
    assert np.allclose(val[n:].reshape(ph.shape), -np.tan(ph), atol=1e-10)
    assert np.arctan(val.max()) == pytest.approx(np.abs(ph).max(), abs=1e-12)
    h = 1e-6
    for p in range(len(xa)):
        e = np.zeros_like(xa)
        e[p] = h
        fd = (branches(P._basis, xa + e)[0] - branches(P._basis, xa - e)[0]) / (2 * h)
        assert np.allclose(grad[:, p], fd, rtol=1e-4, atol=1e-5)


def test_branches_reject_non_accretive_points():
    P = AlignmentProblem([np.eye(2), -np.eye(2) + 0.1j * np.ones((2, 2))])
    x = np.zeros(P.program.d)
    x[0] = x[3] = 1.0  # K = I: the second block is not accretive
    assert branches(P._basis, x) is None


def test_accretive_point_from_non_accretive_start():
    P = AlignmentProblem(_problem(200, 2, a0=1.2))
    x0 = P.initial_point()
    assert branches(P._basis, x0) is None  # the least-squares point is not accretive
    xa = accretive_point(P._basis, x0, P._E)
    assert xa is not None
    assert np.isfinite(block_scores(P.program.blocks(xa))).all()
    assert block_scores(P.program.blocks(xa)).max() < np.pi / 2


def test_accretive_point_none_when_impossible():
    A = np.array([[1.0, 0.3], [0.1, 2.0]])
    P = AlignmentProblem([A, -A])
    assert accretive_point(P._basis, P.initial_point(), P._E) is None


def test_local_descent_is_monotone_and_measured():
    P = AlignmentProblem(_problem(300, 3))
    xa = accretive_point(P._basis, P.initial_point(), P._E)
    f0 = block_scores(P.program.blocks(xa)).max()
    x, f, n_iter, _ = local_descent(P._basis, xa, P._E)
    assert n_iter > 0 and f <= f0
    assert f == pytest.approx(block_scores(P.program.blocks(x)).max(), abs=1e-12)
    d = diversity(P.mats)
    assert f >= d.lower - 1e-9  # never below the certified lower bound


def test_large_set_needs_few_solves_and_is_certified():
    mats = _problem(600, 4)
    d = diversity(mats)
    check_certificate(mats, d)
    assert d.n_solves <= 6


def test_active_set_expands_and_agrees_with_full_program():
    P = AlignmentProblem(_problem(120, 5, a0=1.0))
    x0 = P.initial_point()
    kw = dict(symmetric=False, equalities=P._E)
    small = ActiveSetProgram(P._basis, P._N, x0=x0, initial=3, chunk=4, **kw)
    r_act = minimize_sector(small, tol=1e-6, x0=x0)
    assert small.n_expansions > 0 and small.n_active < 120
    r_full = minimize_sector(SectorProgram(P._basis, P._N, **kw), tol=1e-6, x0=x0)
    assert r_act.upper - r_act.lower <= 1e-6 and r_full.upper - r_full.lower <= 1e-6
    # two certified brackets of the same number must overlap
    assert r_act.lower <= r_full.upper + 1e-12 and r_full.lower <= r_act.upper + 1e-12
    # the upper end is measured on *all* matrices
    K = P.K_from_x(r_act.x)
    assert max(max_abs_phase(A @ K) for A in P.mats) <= r_act.upper + 1e-9


class _LyingProgram:
    """A program whose solver claims infeasibility while returning a feasible point."""

    def __init__(self, inner):
        self.inner = inner
        self.n_solves = 0
        self.basis = inner.basis

    def blocks(self, x):
        return self.inner.blocks(x)

    def set_scaling(self, x=None):
        self.inner.set_scaling(x)

    def farkas_bound(self, alpha):
        return None

    def expand(self, x, level=None, scores=None):
        return 0

    def solve(self, alpha):
        out = self.inner.solve(alpha)
        self.n_solves += 1
        return SolveOutcome(alpha, "optimal", "FAKE", -1e-3, out.x)


def test_negative_margin_contradicted_by_measured_point_is_not_a_certificate():
    mats = [np.diag([1.0, 2.0]), np.diag([2.0, 1.0 + 0.5j])]
    P = AlignmentProblem(mats)
    res = minimize_sector(_LyingProgram(P.program), tol=1e-6, max_solves=4, alpha_start=1.2)
    # every solve "fails" with margin -1e-3, but the points it returns measure below the
    # level tried: no lower bound may be claimed from them
    assert res.lower == 0.0
    assert res.upper < 1.2


def test_newton_level_and_closing_level():
    from phasesync._sector import bold_level, closing_level, newton_error, newton_level

    assert bold_level(1e-3) == pytest.approx(1.5e-3, rel=1e-6)
    assert bold_level(1.2) < np.pi / 2 and np.tan(bold_level(1.2)) == pytest.approx(
        1.5 * np.tan(1.2))

    a = 0.7
    assert newton_level(a, 0.0) == pytest.approx(a)
    assert newton_level(a, 1e-3) < a < newton_level(a, -1e-3)
    # first order: the margin is sin(a - a*)/cos(a*)
    star = 0.65
    s = np.sin(a - star) / np.cos(star)
    assert newton_level(a, s) == pytest.approx(star, abs=1e-12)
    assert newton_error(a, star, star) == pytest.approx(2.0 * (a - star) ** 2)
    tol = 1e-6
    # below the prediction, never above the plain probe
    lv = closing_level(0.5, 4e-7, 0.0, 0.6, tol)
    assert lv == pytest.approx(0.5 - 2e-7 - 2.5e-7)
    assert closing_level(0.5, 0.0, 0.0, 0.5 + 1e-7, tol) == pytest.approx(0.5 + 1e-7 - 9e-7)
    # a lower end already that close: a feasible solve at lo + 0.9 tol closes instead
    assert closing_level(0.5, 4e-7, 0.5 - 1e-7, 0.6, tol) == pytest.approx(0.5 - 1e-7 + 9e-7)
