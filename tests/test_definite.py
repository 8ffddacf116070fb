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


def test_follower_whose_perron_vectors_underflow():
    """Weights from 4e-6 to 3e6 on 8 agents (smallest eigenvalue 1e-22): the eigensolver's
    left Perron vector had exact zeros, the scaling inf, and the phase a NaN that numpy
    refused (``ValueError: array must not contain infs or NaNs``, an independent user's
    report). The rebalanced scaling is finite; the Hermitian part is singular to working
    precision there, so the bracket is the trivial one, flagged."""
    w = {(0, 1): 2980034.822134902, (1, 2): 7.93389575719193e-06,
         (2, 3): 4.123682101319425e-06, (3, 4): 328326.5419075062,
         (4, 5): 0.041281512267759404, (5, 6): 0.0006096090392094137,
         (6, 7): 0.022439091075651223, (7, 0): 171.0229873147427, (2, 1): 0.6611415929753913,
         (3, 5): 1232.5665395231797, (4, 0): 22519.044001406775, (4, 3): 7.465381647941348,
         (4, 2): 259480.43736073395, (3, 1): 3.9631561857111524}
    A = np.zeros((8, 8))
    for (i, j), x in w.items():  # i -> j: j receives from i
        A[j, i] = x
    M = np.diag(A.sum(axis=1) + np.eye(8)[0]) - A  # agent 0 grounded by 1
    b = essential_phase_bound(M)
    assert np.all(np.isfinite(b.scaling)) and np.all(b.scaling > 0)
    for e in (b, essential_phase_exact(M)):
        assert 0.0 <= e.lower <= e.upper <= math.pi / 2
        assert e.unknown or e.upper - e.lower <= 1e-6
