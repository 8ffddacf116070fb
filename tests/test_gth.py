"""The GTH null vector's a-priori spread (``phasesync._gth``) against exact null
vectors: integer flows that balance exactly with ``v`` a vector of powers of two, so that
``L = diag(row sums) - F / v`` is exact in floating point (see tests/test_root_bracket.py)
and the true deviation of the computed ``v`` is known."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

import phasesync._essential as E
from phasesync._gth import gth_null_vector
from phasesync._root_bracket import null_vector_spread
from test_root_bracket import _balanced_flows, _from_flows, _reference


def _true_spread(w, v) -> float:
    ratio = np.asarray(w, dtype=np.longdouble) / np.asarray(v, dtype=np.longdouble)
    return float(ratio.max() / ratio.min())


@pytest.mark.parametrize("dtype", [np.float64, np.longdouble])
@pytest.mark.parametrize("n,spread,seed", [(8, 60, 0), (40, 40, 1), (120, 20, 2)])
def test_gth_spread_bounds_the_true_deviation(n, spread, seed, dtype):
    """The exact v lies within the a-priori spread of the computed one, and that spread
    is about (2/3) n^3 u (the module's accounting, not a loose constant)."""
    rng = np.random.default_rng(seed)
    F = _balanced_flows(n, rng, 2.0 ** 20, chords=2 * n)
    L, v = _from_flows(F, rng.integers(-spread, spread + 1, n))
    g = gth_null_vector(L, dtype)
    assert _true_spread(g.v, v) <= g.spread
    u = float(np.finfo(dtype).eps) / 2
    assert g.log_spread <= 1.5 * (2 / 3) * n ** 3 * u + 8 * n * n * u


def test_gth_spread_where_the_residual_proves_little():
    """A ring whose symmetric flows alternate 2^50 / 2^10 around a unit circulation, v
    over 2^+-30: the residual moves the weak edges' flows by u 2^40 (its spread 3.5e-5),
    while the elimination's own bound is 1e-12 -- and the true deviation is below both.
    The bracket's lower end, 0 before (the spread swamped the skew form), now holds
    the flows' value from below within 11 %."""
    rng = np.random.default_rng(0)
    n = 20
    F = np.zeros((n, n))
    for i in range(n):
        w = 2.0 ** 50 if i % 2 == 0 else 2.0 ** 10
        F[i, (i + 1) % n] += w + 1
        F[(i + 1) % n, i] += w
    L, v = _from_flows(F, rng.integers(-30, 31, n))
    g = gth_null_vector(L, np.longdouble)
    residual = null_vector_spread(sp.csr_matrix(L), np.asarray(g.v, dtype=np.longdouble))
    assert residual > 1e-6
    assert g.psi < 1e-12
    assert math.sqrt(_true_spread(g.v, v)) - 1 <= g.psi
    ref = _reference(F)
    res = E.essential_phase_root(L)
    assert 0.85 * ref <= res.lower <= ref <= res.upper


def test_gth_spread_is_infinite_past_the_normal_range():
    """A subnormal weight beside unit ones: the relative-error model does not hold for
    it, and the bound says so (the vector is still returned)."""
    n = 6
    A = np.zeros((n, n))
    A[np.arange(n), (np.arange(n) + 1) % n] = 1.0
    A[0, 3] = 1e-310
    g = gth_null_vector(np.diag(A.sum(axis=1)) - A)
    assert math.isinf(g.spread) and math.isinf(g.psi)
    assert np.all(g.v > 0)
    A[0, 3] = 1e-300
    assert math.isfinite(gth_null_vector(np.diag(A.sum(axis=1)) - A).psi)
