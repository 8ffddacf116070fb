"""The structured block operators against their explicit bases.

The barrier method trusts ``hessian``, ``adjoint`` and ``adjoint_products`` of
:mod:`phasesync._operators` to be the exact derivatives of ``sum log det Re(c B_k(x))``;
here each is recomputed from the dense basis ``B_k(e_p)`` (the definitions in the
module notes), for complex and real unknowns, general and identity right factors
(the Hessian skips ``U = I``), several groups and one-sided real problems.
"""

import numpy as np
import pytest

from phasesync._operators import KroneckerOperator, ScalingOperator


def _hermitian_stack(rng, shape):
    Z = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    return Z @ np.swapaxes(Z.conj(), -1, -2) + np.eye(shape[-1])


def _reference_hessian(op, Y, c):
    H = np.zeros((op.d, op.d))
    for Yg, bg in zip(Y, op.dense_basis(), strict=True):
        for a, ca in enumerate(c):
            Rb = (ca * bg + np.swapaxes(np.conj(ca * bg), -1, -2)) / 2  # Re(c B(e_p))
            YR = Yg[a][:, None] @ Rb
            H += np.einsum("kpij,kqji->pq", YR, YR).real
    return H


def _kron_op(rng, complex_x, eye, real=False):
    p = q = 4
    C, U = [], []
    for n, r in ((3, 4), (2, 3)):  # two groups: full blocks and range-compressed ones
        Cg = rng.standard_normal((n, r, p)) + (0 if real else 1j) * rng.standard_normal(
            (n, r, p))
        if eye and r == q:
            Ug = np.broadcast_to(np.eye(q, dtype=complex), (n, q, r)).copy()
        else:
            Ug = rng.standard_normal((n, q, r)) + (0 if real else 1j) * rng.standard_normal(
                (n, q, r))
        C.append(Cg)
        U.append(Ug)
    return KroneckerOperator(C, U, complex_x, real_blocks=real)


@pytest.mark.parametrize("complex_x", [True, False])
@pytest.mark.parametrize("eye", [True, False])
def test_kronecker_hessian_matches_dense_basis(complex_x, eye):
    rng = np.random.default_rng(3)
    op = _kron_op(rng, complex_x, eye)
    assert op._u_eye[0] is eye and op._u_eye[1] is False
    a = 0.9
    c = np.array([np.sin(a) + 1j * np.cos(a), np.sin(a) - 1j * np.cos(a)])
    Y = [_hermitian_stack(rng, (2, n, r, r)) for n, r in zip(op.counts, op.sizes,
                                                              strict=True)]
    H = op.hessian(Y, c)
    ref = _reference_hessian(op, Y, c)
    assert np.abs(H - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.array_equal(H, H.T)
    out = np.full((op.d, op.d), np.nan)
    op.hessian(Y, c, out=out)
    assert np.array_equal(out, H)


@pytest.mark.parametrize("eye", [True, False])
def test_tiled_hessian_matches_dense_basis(eye, monkeypatch):
    """The tiled real form (large p q) against the dense-basis reference, with tiles that
    do not divide p (the tile rows lowered so that 4 x 4 has three tiles)."""
    import phasesync._operators as O

    monkeypatch.setattr(O, "TILED_FROM", 1)
    tiled = O._real_form_tiled
    monkeypatch.setattr(O, "_real_form_tiled", lambda Va, Vb, out=None: tiled(Va, Vb, out,
                                                                             rows=6))
    rng = np.random.default_rng(4)
    op = _kron_op(rng, True, eye)
    a = 1.2
    c = np.array([np.sin(a) + 1j * np.cos(a), np.sin(a) - 1j * np.cos(a)])
    Y = [_hermitian_stack(rng, (2, n, r, r)) for n, r in zip(op.counts, op.sizes,
                                                              strict=True)]
    out = np.full((op.d, op.d), np.nan)
    H = op.hessian(Y, c, out=out)
    ref = _reference_hessian(op, Y, c)
    assert np.abs(H - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.array_equal(H, H.T) and np.array_equal(out, H)
    # p != q, a tile that does not divide p: the same matrix as the untiled real form
    p, q = 7, 5
    acc_a = rng.standard_normal((p * p, q * q)) + 1j * rng.standard_normal((p * p, q * q))
    acc_b = rng.standard_normal((p * q, q * p)) + 1j * rng.standard_normal((p * q, q * p))
    Va = acc_a.reshape(p, p, q, q).transpose(0, 3, 1, 2)
    Vb = acc_b.reshape(q, p, q, p).transpose(1, 2, 3, 0)
    plain = O._real_form(Va.reshape(p * q, p * q), Vb.reshape(p * q, p * q), True)
    np.testing.assert_allclose(tiled(Va, Vb, rows=15), plain, rtol=0, atol=1e-14)


def test_kronecker_hessian_one_sided_real():
    rng = np.random.default_rng(4)
    op = _kron_op(rng, False, True, real=True)
    assert op.real
    c = np.array([np.sin(0.7) + 1j * np.cos(0.7)])
    Y = [_hermitian_stack(rng, (1, n, r, r)).real.astype(complex)
         for n, r in zip(op.counts, op.sizes, strict=True)]
    ref = _reference_hessian(op, Y, c)
    assert np.abs(op.hessian(Y, c) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_adjoints_match_dense_basis():
    rng = np.random.default_rng(5)
    for op in (_kron_op(rng, True, True), ScalingOperator(rng.standard_normal((6, 6)))):
        basis = op.dense_basis()
        W = [rng.standard_normal((n, r, r)) + 1j * rng.standard_normal((n, r, r))
             for n, r in zip(op.counts, op.sizes, strict=True)]
        g = op.adjoint(W)
        ref = sum(np.einsum("kij,kpji->p", Wg, bg).real for Wg, bg in zip(W, basis,
                                                                          strict=True))
        assert np.abs(g - ref).max() <= 1e-12 * np.abs(ref).max()
        c = np.array([0.6 + 0.8j, 0.6 - 0.8j])
        P = [_hermitian_stack(rng, (2, n, r, r)) for n, r in zip(op.counts, op.sizes,
                                                                 strict=True)]
        Q = [_hermitian_stack(rng, (2, n, r, r)) for n, r in zip(op.counts, op.sizes,
                                                                 strict=True)]
        got = op.adjoint_products(P, Q, c)
        Wpq = [np.einsum("a,akij->kij", c, Pg @ Qg) for Pg, Qg in zip(P, Q, strict=True)]
        assert np.abs(got - op.adjoint(Wpq)).max() <= 1e-10 * np.abs(got).max()


def test_scaling_hessian_matches_dense_basis():
    rng = np.random.default_rng(6)
    op = ScalingOperator(rng.standard_normal((7, 7)))
    c = np.array([np.sin(1.1) + 1j * np.cos(1.1)])
    Y = [_hermitian_stack(rng, (1, 1, 7, 7)).real.astype(complex)]
    ref = _reference_hessian(op, Y, c)
    assert np.abs(op.hessian(Y, c) - ref).max() <= 1e-12 * np.abs(ref).max()
