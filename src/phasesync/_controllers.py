"""Linear time-invariant controllers ``C_i(z)`` as the simulator and design use them.

A controller maps ``e_i = sum_j a_ij (y_j - y_i)`` to the control input ``v_i``. Two
representations are supported, both discrete-time, ``m`` inputs and ``m`` outputs:

* :class:`FIRController`: ``C(z) = sum_{k=0}^{K} C_k z^{-k}`` (the interpolated design of
  Sec. V; taps found on unit-circle nodes);
* :class:`StateSpaceController`: ``xi+ = A xi + B e``, ``v = C xi + D e`` (any
  python-control ``StateSpace``/``TransferFunction`` with ``dt`` set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._linalg import eigvals
from ._validate import as_matrix
from .errors import ControllerError

__all__ = ["FIRController", "StateSpaceController", "as_controller"]


@dataclass(frozen=True)
class FIRController:
    """``C(z) = sum_k taps[k] z^{-k}``.

    Parameters
    ----------
    taps : (K+1, m, m) array_like
        Real tap matrices ``C_0 .. C_K``.
    """

    taps: NDArray

    def __post_init__(self):
        T = as_matrix(self.taps, "FIR taps", real=True, ndim=None, error=ControllerError)
        if T.ndim == 2:
            T = T[None]
        if T.ndim != 3 or T.shape[1] != T.shape[2] or T.shape[0] == 0:
            raise ControllerError(f"FIR taps must have shape (K+1, m, m); got {T.shape}")
        object.__setattr__(self, "taps", T)

    @property
    def m(self) -> int:
        """Input/output dimension."""
        return self.taps.shape[1]

    def evaluate(self, z: complex) -> NDArray:
        """``C(z)``."""
        zi = 1.0 / z
        return np.asarray(sum(T * zi**k for k, T in enumerate(self.taps)))

    def scaled(self, eps: float) -> FIRController:
        """``eps * C(z)``."""
        return FIRController(eps * self.taps)

    def state_space(self):
        """Shift-register realization ``(A, B, C, D)`` (states: past inputs)."""
        K, m = self.taps.shape[0] - 1, self.m
        if K == 0:
            return np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)), self.taps[0]
        A = np.zeros((K * m, K * m))
        A[m:, :-m] = np.eye((K - 1) * m)
        B = np.zeros((K * m, m))
        B[:m] = np.eye(m)
        C = np.hstack(list(self.taps[1:]))
        return A, B, C, self.taps[0]

    def to_control(self):
        """As a python-control ``StateSpace`` (``dt=True``; the shift register)."""
        import control

        return control.ss(*self.state_space(), dt=True)

    def to_transfer_function(self):
        """As a python-control MIMO ``TransferFunction`` in ``z`` (``dt=True``)."""
        import control

        K, m = self.taps.shape[0] - 1, self.m
        num = [[list(self.taps[:, i, j]) for j in range(m)] for i in range(m)]
        den = [[[1.0] + [0.0] * K for _ in range(m)] for _ in range(m)]
        return control.tf(num, den, dt=True)


@dataclass(frozen=True)
class StateSpaceController:
    """``xi+ = A xi + B e``, ``v = C xi + D e`` (discrete-time)."""

    A: NDArray
    B: NDArray
    C: NDArray
    D: NDArray

    @property
    def m(self) -> int:
        """Input/output dimension."""
        return self.D.shape[0]

    def state_space(self):
        """``(A, B, C, D)``."""
        return self.A, self.B, self.C, self.D

    def evaluate(self, z: complex) -> NDArray:
        """``C(z)``."""
        n = self.A.shape[0]
        if n == 0:
            return self.D.astype(complex)
        return self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B) + self.D

    def scaled(self, eps: float) -> StateSpaceController:
        """``eps * C(z)``."""
        return StateSpaceController(self.A, self.B, eps * self.C, eps * self.D)


def as_controller(obj, m: int, where: str = "controller"):
    """Convert taps, a python-control system or a controller object; check ``m``.

    Raises
    ------
    ControllerError
        Wrong shapes, continuous-time systems, unstable controllers.
    """
    if isinstance(obj, (FIRController, StateSpaceController)):
        ctrl = obj
    elif hasattr(obj, "ninputs") and hasattr(obj, "dt"):
        import control

        if not control.isdtime(obj, strict=True):
            raise ControllerError(f"{where}: must be discrete-time (dt=True or dt>0)")
        if isinstance(obj, control.StateSpace):
            mats = (obj.A, obj.B, obj.C, obj.D)
        else:
            mats = _tf_to_ss(obj)
        ctrl = StateSpaceController(*(np.asarray(M, float) for M in mats))
    else:
        try:
            ctrl = FIRController(obj)
        except ControllerError as exc:
            raise ControllerError(f"{where}: {exc}") from None
    A, B, C, D = ctrl.state_space()
    if D.shape != (m, m) or B.shape[1] != m or C.shape[0] != m:
        raise ControllerError(f"{where}: must be {m}x{m} (m inputs and outputs, like the "
                              f"agents); got D of shape {D.shape}")
    if A.size and np.max(np.abs(eigvals(A))) >= 1:
        raise ControllerError(f"{where}: controller is not stable (a pole on or outside the "
                              "unit circle); RH-infinity controllers are required")
    return ctrl



def _tf_to_ss(tf):
    """Realize a MIMO TransferFunction entry by entry (SISO conversions need no Slycot).

    Non-minimal but exact: ``y_i = sum_j G_ij u_j`` with one SISO realization per entry.
    """
    import control

    p, q = tf.noutputs, tf.ninputs
    As, Bs, Cs = [], [], []
    D = np.zeros((p, q))
    for i in range(p):
        for j in range(q):
            s = control.ss(control.tf(tf.num[i][j], tf.den[i][j], tf.dt))
            D[i, j] = float(np.asarray(s.D).ravel()[0])
            k = s.nstates
            As.append(np.asarray(s.A, float).reshape(k, k))
            Bcol = np.zeros((k, q))
            Bcol[:, j] = np.asarray(s.B, float).ravel()
            Crow = np.zeros((p, k))
            Crow[i] = np.asarray(s.C, float).ravel()
            Bs.append(Bcol)
            Cs.append(Crow)
    import scipy.linalg as sla

    n = sum(A.shape[0] for A in As)
    A = sla.block_diag(*As) if n else np.zeros((0, 0))
    B = np.vstack(Bs) if n else np.zeros((0, q))
    C = np.hstack(Cs) if n else np.zeros((p, 0))
    return A, B, C, D
