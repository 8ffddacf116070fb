"""The Hamiltonian bracket of ||G||_inf (phasesync._hinf) on badly scaled realizations."""

import numpy as np
import pytest

from phasesync._hinf import hinf_below, hinf_norm


def _system(seed: int, n: int = 30, p: int = 4):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((n, p)), rng.standard_normal((p, n))
    return A, B, C, 0.01 * rng.standard_normal((p, p)), rng


@pytest.mark.parametrize("seed", range(8))
def test_a_state_similarity_does_not_change_the_bracket(seed):
    """``(T^-1 A T, T^-1 B, C T)`` has the transfer function of ``(A, B, C)``. With the
    states scaled by 2^-14 to 2^5 the bracket's upper end fell below the norm in 14 of 30
    such systems (201.344 for a norm of 201.567): the crossings' frequencies were off by
    rounding and dismissed. Now the states are balanced first and a crossing counts unless
    sigma_max there is 1e-6 below the level."""
    A, B, C, D, rng = _system(seed)
    ref = hinf_norm(A, B, C, D)
    s = np.ldexp(1.0, rng.integers(-14, 6, A.shape[0]))
    As, Bs, Cs = A * s[None, :] / s[:, None], B / s[:, None], C * s[None, :]
    got = hinf_norm(As, Bs, Cs, D)
    assert got.upper >= ref.lower * (1 - 1e-9) and ref.upper >= got.lower * (1 - 1e-9)
    assert got.upper <= got.lower * (1 + 1e-5)
    # the one-level test never proves a level below the norm
    assert hinf_below(As, Bs, Cs, D, ref.lower * (1 - 1e-4)) is None
    above = hinf_below(As, Bs, Cs, D, ref.upper * 1.5)
    assert above is not None and above.upper == ref.upper * 1.5


def test_balancing_near_the_overflow_threshold_is_silent_and_exact():
    """A spec's denominator of 1e300 left LAPACK's balancing scales undefined, and numpy
    printed "RuntimeWarning: invalid value encountered in cast" during loading: the
    realization is then used as it is."""
    import warnings

    from phasesync._hinf import _balanced_states

    A = np.array([[0.5, 1e300], [1e-300, 0.25]])
    B, C = np.array([[1e300], [1.0]]), np.array([[1.0, 1e-300]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        A2, B2, C2 = _balanced_states(A, B, C)
    for X in (A2, B2, C2):
        assert np.all(np.isfinite(X))
    # a similarity: the transfer function at one point is unchanged
    z = 2.0
    g = C @ np.linalg.solve(z * np.eye(2) - A, B)
    g2 = C2 @ np.linalg.solve(z * np.eye(2) - A2, B2)
    np.testing.assert_allclose(g2, g, rtol=1e-12)
