"""One validator for every matrix argument of the public API (as python-control's
``_ssmatrix``): numeric, rectangular, finite, of the expected shape, real when it must be.

Each caller passes the error type of its layer (:class:`~phasesync.errors.MatrixError`,
``GraphError``, ``AgentError``, ``ControllerError``) and a name for the messages.
"""

from __future__ import annotations

import math
import numbers
import os

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .errors import MatrixError, PhaseSyncError

__all__ = ["as_matrix", "as_count", "as_labels"]


def as_matrix(x, name: str = "matrix", *, real: bool = False, square: bool = False,
              ndim: int | None = 2, shape: tuple | None = None, nonempty: bool = True,
              sparse: bool = False, error: type[PhaseSyncError] = MatrixError):
    """``x`` as a finite float (``real``) or complex ndarray, checked.

    Parameters
    ----------
    x : array_like (or a scipy sparse matrix when ``sparse``)
    name : str
        Named in the messages.
    real : bool
        Require real entries: a complex input with a nonzero imaginary part is an error
        (never silently dropped).
    square, ndim, shape, nonempty : checks of the shape (``ndim=None``: any).
    sparse : bool
        Accept a sparse matrix (returned as CSR).
    error : exception type

    Examples
    --------
    >>> as_matrix([[1, 2], [3, 4]], real=True).dtype
    dtype('float64')
    >>> as_matrix([[1, 2], [3]])
    Traceback (most recent call last):
    ...
    phasesync.errors.MatrixError: matrix must be a numeric array (ragged or not numeric)
    """
    dtype = float if real else complex
    if callable(x) and not hasattr(x, "__array__"):  # net.laplacian for net.laplacian()
        what = getattr(x, "__qualname__", type(x).__name__)
        raise error(f"{name} must be a numeric array; got the callable {what!r} (call it?)")
    if sp.issparse(x):
        if not sparse:
            x = x.toarray()
        else:
            M = sp.csr_matrix(x)
            _check_values(M.data, name, real, error)
            M = M.astype(dtype)
            _check_shape(M.shape, name, square, 2, shape, nonempty, error)
            return M
    try:
        A = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric array (ragged or not numeric)") from exc
    if A.dtype == object or not (np.issubdtype(A.dtype, np.number) or A.dtype == bool):
        raise error(f"{name} must be a numeric array (ragged or not numeric)")
    if A.dtype == bool:
        raise error(f"{name} must be numeric, not boolean")
    _check_shape(A.shape, name, square, ndim, shape, nonempty, error)
    _check_values(A, name, real, error)
    return A.astype(dtype)


def _check_values(A, name, real, error):
    if not np.all(np.isfinite(A)):
        raise error(f"{name} has non-finite entries (nan or inf)")
    if real and np.iscomplexobj(A):
        if np.any(np.imag(A) != 0):
            raise error(f"{name} must be real; it has complex entries")


def _check_shape(shp, name, square, ndim, shape, nonempty, error):
    if ndim is not None and len(shp) != ndim:
        raise error(f"{name} must be {ndim}-D; got shape {shp}")
    if nonempty and 0 in shp:
        raise error(f"{name} is empty (shape {shp})")
    if square and (len(shp) != 2 or shp[0] != shp[1]):
        raise error(f"{name} must be square; got shape {shp}")
    if shape is not None and tuple(shp) != tuple(shape):
        raise error(f"{name} must have shape {tuple(shape)}; got {tuple(shp)}")


def as_bounded(x, name: str, *, low: float = 0.0, strict: bool = False,
               booleans: bool = False, error: type[PhaseSyncError] = PhaseSyncError) -> float:
    """A finite number ``>= low`` (``> low`` when ``strict``) as a float.

    ``booleans``: accept ``True``/``False`` as ``1``/``0`` (nonlinearity parameters, as
    before; elsewhere a boolean is refused).
    """
    rel = ">" if strict else ">="
    if isinstance(x, bool) and not booleans:
        raise error(f"{name} must be a finite number {rel} {low:g}; got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a number; got {x!r}") from exc
    if not math.isfinite(v) or (v <= low if strict else v < low):
        raise error(f"{name} must be a finite number {rel} {low:g}; got {v}")
    return v


def as_count(x, name: str, *, low: int = 0, high: int | None = None,
             error: type[PhaseSyncError] = PhaseSyncError) -> int:
    """An integer in ``[low, high]`` (``bool``, floats and non-finite values refused)."""
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise error(f"{name} must be an integer; got {type(x).__name__} {x!r}")
    v = int(x)
    if v < low or (high is not None and v > high):
        raise error(f"{name} = {v} is out of range [{low}, {high if high is not None else 'inf'}]")
    return v


def as_labels(x, name: str, n: int, error: type[PhaseSyncError] = PhaseSyncError) -> NDArray:
    """``n`` nonnegative integer labels (no floats, no booleans)."""
    try:
        vals = list(x)
    except TypeError as exc:
        raise error(f"{name} must be a sequence of integers") from exc
    if len(vals) != n:
        raise error(f"{name} has {len(vals)} labels for {n} agents")
    for k, v in enumerate(vals):
        as_count(v, f"{name}[{k}]", error=error)
    return np.asarray(vals, dtype=int)


def is_path_name(x) -> bool:
    """``x`` names a file or folder: a ``str`` or ``os.PathLike``, not blank."""
    return isinstance(x, (str, os.PathLike)) and bool(str(x).strip())
