"""Proven phase bounds (``phasesync._definite``) and the follower blocks that use them
with weights over many decades."""

import math

import numpy as np
import pytest

from phasesync._definite import proven_phase_max
from phasesync._essential import eigen_angle, essential_phase_bound, essential_phase_exact
from phasesync._phase import max_abs_phase


def _normal_with_angles(angles, radii, rng):
    """A real normal matrix whose eigenvalues are ``radii e^{+-j angles}``: its phases
    are exactly the eigenvalue angles (the numerical range is their convex hull)."""
    k = len(angles)
    B = np.zeros((2 * k, 2 * k))
    for i, (a, r) in enumerate(zip(angles, radii, strict=True)):
        B[2 * i:2 * i + 2, 2 * i:2 * i + 2] = r * np.array([[math.cos(a), -math.sin(a)],
                                                              [math.sin(a), math.cos(a)]])
    Q, _ = np.linalg.qr(rng.standard_normal((2 * k, 2 * k)))
    return Q @ B @ Q.T


@pytest.mark.parametrize("seed", range(4))
def test_proven_phase_max_brackets_known_phases(seed):
    """The proven bound is at or above the exact phase and within 1e-8 of it, also after
    a congruence by powers of two over 2^+-30 (the same phases, exactly; entries over 36
    decades), and from a poor start."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(0.0, 1.45, 5)
    X = _normal_with_angles(angles, 10 ** rng.uniform(-2, 2, 5), rng)
    D = np.ldexp(1.0, rng.integers(-30, 31, X.shape[0]))
    Xc = X * np.outer(D, D)
    true = float(angles.max())
    for M in (X, Xc):
        for start in (true, 0.0, None):
            b = proven_phase_max(M, start)
            assert b is not None
            assert true <= b <= true + 1e-8


def test_proven_phase_max_refuses_what_it_cannot_prove():
    # 0 in the interior of the numerical range: no sector below pi/2
    assert proven_phase_max(np.array([[1.0, 2.0], [-2.0, -0.1]])) is None
    # a non-positive diagonal
    assert proven_phase_max(np.array([[0.0, 1.0], [-1.0, 1.0]])) is None
    # a rotation by 1.5 rad is sectorial, but an entry error of 10 % hides that
    X = np.array([[math.cos(1.5), -math.sin(1.5)], [math.sin(1.5), math.cos(1.5)]])
    assert proven_phase_max(X, 1.5) is not None
    assert proven_phase_max(X, 1.5, rel=0.1) is None


def _wide_follower(n: int, span: float, seed: int) -> np.ndarray:
    """A ring with two random chords per node and a quarter of the nodes grounded, every
    weight log-uniform over ``[1, span]``."""
    rng = np.random.default_rng(seed)
    A = np.zeros((n, n))
    lw = math.log10(span)
    for i in range(n):
        A[(i + 1) % n, i] = 10 ** rng.uniform(0, lw)
        for _ in range(2):
            j = int(rng.integers(n))
            if j != i:
                A[i, j] = 10 ** rng.uniform(0, lw)
    g = np.zeros(n)
    k = max(1, n // 4)
    g[rng.choice(n, k, replace=False)] = 10 ** rng.uniform(0, lw, k)
    return np.diag(A.sum(1) + g) - A


@pytest.mark.parametrize(("span", "seed"), [(1e6, 2), (1e10, 1), (1e10, 2), (1e14, 0),
                                            (1e14, 1)])
def test_follower_lmi_with_weights_over_many_decades(span, seed):
    """Weights over 6-14 decades on 12 agents: the LMI infimum converges (it fell back to
    the Perron bound, flagged, on all five: the barrier found no point on the unbalanced
    block, and its points measured as not accretive), the upper end is proven at the
    returned scaling and never above the Perron bound, and the lower end never above the
    upper (on (1e14, 0) the unproven recomputed phase had been 1e-4 below the dual's
    lower end)."""
    M = _wide_follower(12, span, seed)
    e = essential_phase_exact(M)
    assert e.method == "lmi" and not e.unknown
    assert e.lower <= e.upper <= e.lower + 1e-6
    assert e.upper <= e.bound
    assert e.lower >= eigen_angle(M) - 1e-12
    d = e.scaling
    X = (M * d[None, :]) / d[:, None]
    assert proven_phase_max(X, e.upper) <= e.upper + 1e-9


def test_follower_perron_bound_past_the_rounding():
    """Weights over 18 decades: the Perron-scaled block is not sectorial to working
    precision (phase_interval raised NoPhaseError out of essential_phase_bound); the
    bound is now a proven one or pi/2, never an error."""
    M = _wide_follower(12, 1e18, 0)
    b = essential_phase_bound(M)
    assert eigen_angle(M) <= b.upper <= math.pi / 2
    e = essential_phase_exact(M)
    assert e.lower <= e.upper <= b.upper


def test_follower_ordinary_weights_unchanged():
    """On ordinary weights the proven upper end is the computed phase to 1e-10."""
    M = _wide_follower(10, 3.0, 5)
    e = essential_phase_exact(M)
    d = e.scaling
    assert max_abs_phase((M * d[None, :]) / d[:, None]) == pytest.approx(e.upper, abs=1e-10)
