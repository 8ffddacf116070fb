"""Local descent, active sets, solver statuses and the trust rules of the sector solver."""

import numpy as np
import pytest

from phasesync._alignment import AlignmentProblem, diversity
from phasesync._descent import accretive_point, branches, local_descent
from phasesync._phase import accretive_phases, max_abs_phase
from phasesync._sector import (
    ActiveSetProgram,
    BarrierProgram,
    ConicProgram,
    SolveOutcome,
    block_scores,
    minimize_sector,
)
from test_alignment import alignable, check_certificate


def _problem(n, seed, a0=0.8):
    rng = np.random.default_rng(seed)
    return alignable(n, 2, a0, rng)


def test_branches_are_tangents_of_phases_with_exact_gradients():
    P = AlignmentProblem(_problem(6, 1))
    op = P.operator
    xa = accretive_point(op, P.initial_point(), P._E)
    assert xa is not None
    val, grad = branches(op, xa)
    ph = accretive_phases(op.blocks(xa)[0])
    n = ph.size  # every eigenvalue, then its negative
    assert np.allclose(val[:n].reshape(ph.shape), np.tan(ph), atol=1e-10)
    assert np.allclose(val[n:].reshape(ph.shape), -np.tan(ph), atol=1e-10)
    assert np.arctan(val.max()) == pytest.approx(np.abs(ph).max(), abs=1e-12)
    h = 1e-6
    for p in range(len(xa)):
        e = np.zeros_like(xa)
        e[p] = h
        fd = (branches(op, xa + e)[0] - branches(op, xa - e)[0]) / (2 * h)
        assert np.allclose(grad[:, p], fd, rtol=1e-4, atol=1e-5)


def test_branches_reject_non_accretive_points():
    P = AlignmentProblem([np.eye(2), -np.eye(2) + 0.1j * np.ones((2, 2))])
    x = P.operator.vector(np.eye(2, dtype=complex))  # K = I: the second block is not accretive
    assert branches(P.operator, x) is None


def test_accretive_point_from_non_accretive_start():
    P = AlignmentProblem(_problem(200, 2, a0=1.2))
    x0 = P.initial_point()
    assert branches(P.operator, x0) is None  # the least-squares point is not accretive
    xa = accretive_point(P.operator, x0, P._E)
    assert xa is not None
    assert block_scores(P.operator.blocks(xa)).max() < np.pi / 2


def test_accretive_point_none_when_impossible():
    A = np.array([[1.0, 0.3], [0.1, 2.0]])
    P = AlignmentProblem([A, -A])
    assert accretive_point(P.operator, P.initial_point(), P._E) is None


def test_local_descent_is_monotone_and_measured():
    P = AlignmentProblem(_problem(300, 3))
    xa = accretive_point(P.operator, P.initial_point(), P._E)
    f0 = block_scores(P.operator.blocks(xa)).max()
    x, f, n_iter, _ = local_descent(P.operator, xa, P._E)
    assert n_iter > 0 and f <= f0
    assert f == pytest.approx(block_scores(P.operator.blocks(x)).max(), abs=1e-12)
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
    small = ActiveSetProgram(P.operator, P._N, P._E, x0=x0, initial=3, chunk=4)
    r_act = minimize_sector(small, tol=1e-6, x0=x0)
    assert small.n_expansions > 0 and small.n_active < 120
    r_full = minimize_sector(BarrierProgram(P.operator, P._N, P._E), tol=1e-6, x0=x0)
    assert r_act.upper - r_act.lower <= 1e-6 and r_full.upper - r_full.lower <= 1e-6
    # two certified brackets of the same number must overlap
    assert r_act.lower <= r_full.upper + 1e-12 and r_full.lower <= r_act.upper + 1e-12
    # the upper end is measured on *all* matrices
    K = P.K_from_x(r_act.x)
    assert max(max_abs_phase(A @ K) for A in P.mats) <= r_act.upper + 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_barrier_and_clarabel_brackets_overlap(seed):
    """Two independent margin solvers, one certification: the brackets must overlap."""
    rng = np.random.default_rng(100 + seed)
    mats = alignable(8, 3, rng.uniform(0.4, 1.1), rng)
    a = AlignmentProblem(mats).diversity()
    b = AlignmentProblem(mats, backend="clarabel").diversity()
    assert a.lower <= b.upper + 1e-12 and b.lower <= a.upper + 1e-12
    assert not a.unknown


# -- fake solvers: every status branch, and no lower end claimed from any of them ---------
class _FakeProgram:
    """A program that wraps a real one and rewrites what its solver says.

    ``mode``: ``"error"`` (no answer), ``"infeasible"`` (claims infeasibility with junk
    duals), ``"inaccurate"`` (``optimal_inaccurate``, a lying negative margin and duals of
    another level), ``"liar"`` (claims a negative margin while returning a feasible
    point, with the real duals of a *feasible* level).
    """

    def __init__(self, inner, mode, rng):
        self.inner, self.mode, self.rng = inner, mode, rng
        self.n_solves = 0

    def blocks(self, x):
        return self.inner.blocks(x)

    def set_scaling(self, x=None):
        self.inner.set_scaling(x)

    def expand(self, x, level=None, scores=None):
        return 0

    def certify(self, out, tol):
        return self.inner.certify(out, tol)

    def _junk_duals(self):
        out = []
        for n, r in zip(self.inner.op.counts, self.inner.op.sizes, strict=True):
            Z = self.rng.standard_normal((2, n, r, r)) + 1j * self.rng.standard_normal((2, n, r, r))
            out.append(Z @ np.swapaxes(Z.conj(), -1, -2))
        return out

    def solve(self, alpha, start=None):
        self.n_solves += 1
        if self.mode == "error":
            return SolveOutcome(alpha, "error: solver crashed", "FAKE", None, None, False)
        if self.mode == "infeasible":
            return SolveOutcome(alpha, "infeasible", "FAKE", -np.inf, None, False,
                                self._junk_duals())
        real = self.inner.solve(min(alpha + 0.3, 1.5), start)  # a feasible level
        if self.mode == "inaccurate":
            return SolveOutcome(alpha, "optimal_inaccurate", "FAKE", -1e-3, real.x, False,
                                real.duals)
        return SolveOutcome(alpha, "optimal", "FAKE", -1e-3, real.x, True, real.duals)


@pytest.mark.parametrize("mode", ["error", "infeasible", "inaccurate", "liar"])
def test_no_lower_bound_from_failed_or_lying_solvers(mode):
    rng = np.random.default_rng(7)
    mats = alignable(6, 2, 0.9, rng)
    P = AlignmentProblem(mats)
    truth = P.diversity()
    fake = _FakeProgram(BarrierProgram(P.operator, P._N, P._E), mode, rng)
    res = minimize_sector(fake, tol=1e-6, max_solves=6, x0=P.initial_point())
    assert fake.n_solves > 0
    # nothing these solvers say is a certificate: the lower end never moves
    assert res.lower == 0.0
    assert res.lower <= truth.upper
    if res.x is not None:  # upper ends are measured, whoever proposed the point
        assert res.upper == pytest.approx(block_scores(P.operator.blocks(res.x)).max(),
                                          abs=1e-12)
        assert res.upper >= truth.lower - 1e-12


def test_clarabel_statuses_are_data():
    """The CVXPY backend's outcome carries its status; its duals are checked like any."""
    rng = np.random.default_rng(3)
    mats = alignable(5, 2, 0.6, rng)
    P = AlignmentProblem(mats, backend="clarabel")
    prog = P.program
    assert isinstance(prog, ConicProgram)
    prog.set_scaling(None)
    d = P.diversity()
    below = prog.solve(max(d.lower - 0.05, 0.01), P.initial_point())
    above = prog.solve(min(d.upper + 0.05, 1.5), P.initial_point())
    assert below.status == "optimal" and above.status == "optimal"
    assert below.margin < 0 < above.margin
    assert prog.certify(below, 1e-6) is not None
    assert prog.certify(above, 1e-6) is None  # a feasible level is never certified


def test_newton_level_and_closing_level():
    from phasesync._sector import closing_level, first_probe_level, newton_error, newton_level

    assert first_probe_level(1e-3) == pytest.approx(1.5e-3, rel=1e-6)
    assert first_probe_level(1.2) < np.pi / 2 and np.tan(first_probe_level(1.2)) == pytest.approx(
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


def test_secant_level():
    """The secant root of two same-sign, converging margins; ``None`` otherwise."""
    from phasesync._sector import newton_level, secant_level

    def margin(a):  # a margin whose slope differs from newton_level's model
        return 3.0 * (a - 0.9) + 10.0 * (a - 0.9) ** 2

    a0, a1 = 0.85, 0.89
    s0, s1 = margin(a0), margin(a1)
    pred = newton_level(a1, s1)
    root = secant_level((a0, s0), (a1, s1), pred, 0.8, 1.0)
    assert root is not None and abs(root - 0.9) < abs(pred - 0.9)
    assert abs(root - 0.9) < 0.3 * abs(pred - 0.9)
    assert secant_level(None, (a1, s1), pred, 0.8, 1.0) is None
    assert secant_level((a0, -s0), (a1, s1), pred, 0.8, 1.0) is None  # signs differ
    assert secant_level((a1, s1), (a0, s0), pred, 0.8, 1.0) is None  # not converging
    assert secant_level((a0, s0), (a1, s1), pred, 0.8, 0.895) is None  # outside (lo, hi)
    assert secant_level((a0, s0), (a1, s1), a1 - 0.01, 0.8, 1.0) is None  # other way
