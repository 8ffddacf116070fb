"""Stable nonlinear parts ``Delta_i`` (paper Sec. III and VI).

Each operator is causal, maps 0 to 0 and has a finite l2 gain bound ``gamma`` that the
small-gain certificate uses. It acts on the agent's input ``u`` (``m`` channels) and its
output adds to the persistent part's output (``P = Pbar + Delta``, eq. (1)).

The dynamic ones have the form ``x+ = f(x) + g u, y = c x`` (per channel) with ``f``
Lipschitz with constant ``L < 1`` and ``f(0) = 0``; then, from ``x(0) = 0``,
``||x||_2 <= L ||x||_2 + |g| ||u||_2`` so the gain is at most ``|c g| / (1 - L)``.

All operators are *strictly causal* (the output at time t depends on inputs before t):
the static ones (saturation, dead zone) act on the previous input. This keeps the loop
with a controller that has a direct ``z^0`` tap free of algebraic loops.

Adding one's own: subclass :class:`StableNonlinearity`, set ``kind``, implement
``n_states``, ``gain_bound``, ``output(x)`` and ``update(x, u)`` (vectorized with
NumPy broadcasting: parameters may be arrays of shape ``(n_agents, 1)``), and call
:func:`register`; the spec files and the simulator then accept it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from ._validate import as_bounded
from .errors import NonlinearityError

__all__ = [
    "StableNonlinearity",
    "Saturation",
    "DeadZone",
    "Oscillator",
    "NonlinearDamping",
    "LogisticMap",
    "register",
    "register_nonlinearity",
    "make_nonlinearity",
    "NONLINEARITIES",
]

NONLINEARITIES: dict[str, type] = {}


def register(cls):
    """Class decorator: make a nonlinearity available to specs under ``cls.kind``."""
    NONLINEARITIES[cls.kind] = cls
    return cls


register_nonlinearity = register


def _positive(name, value, kind, strict=True):
    return as_bounded(value, f"{kind}: {name}", low=0.0, strict=strict, booleans=True,
                      error=NonlinearityError)


class StableNonlinearity:
    """Base class. State arrays have shape ``(..., m, n_states)``, inputs ``(..., m)``."""

    kind = "base"
    n_states = 0

    def gain_bound(self) -> float:
        """An upper bound on the l2 gain (finite)."""
        raise NotImplementedError

    def output(self, x: NDArray) -> NDArray:
        """Output at the current time from the state (strictly causal: no ``u``)."""
        raise NotImplementedError

    def update(self, x: NDArray, u: NDArray) -> NDArray:
        """Next state from state ``x`` and current input ``u``."""
        raise NotImplementedError

    def step(self, x: NDArray, u: NDArray) -> tuple[NDArray, NDArray]:
        """One step: ``(x_next, y)``."""
        return self.update(x, u), self.output(x)

    def params(self) -> dict:
        """Parameters as written in a spec."""
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    def response(self, u: NDArray) -> NDArray:
        """Output sequence for an input sequence ``u`` of shape ``(T, m)`` from rest."""
        u = np.asarray(u, dtype=float)
        x = np.zeros(u.shape[1:] + (self.n_states,))
        out = np.empty_like(u)
        for t in range(u.shape[0]):
            x, out[t] = self.step(x, u[t])
        return out


class _DelayedStatic(StableNonlinearity):
    """``y(t) = gain * f(u(t-1))`` with ``|f(u)| <= |u|``: the state is the last input."""

    gain: float  # a field of every subclass (a dataclass)
    n_states = 1

    def _map(self, u):
        raise NotImplementedError

    def gain_bound(self) -> float:  # noqa: D102
        return abs(self.gain)

    def output(self, x):  # noqa: D102
        return self.gain * self._map(x[..., 0])

    def update(self, x, u):  # noqa: D102
        return np.asarray(u, dtype=float)[..., None] + 0 * x


@register
@dataclass(frozen=True)
class Saturation(_DelayedStatic):
    """``y(t) = gain * clip(u(t-1), -limit, limit)``; l2 gain ``<= gain``."""

    gain: float = 0.1
    limit: float = 1.0
    kind = "saturation"

    def __post_init__(self):
        _positive("gain", self.gain, self.kind, strict=False)
        _positive("limit", self.limit, self.kind)

    def _map(self, u):
        return np.clip(u, -self.limit, self.limit)


@register
@dataclass(frozen=True)
class DeadZone(_DelayedStatic):
    """``y(t) = gain * (u - clip(u, -width, width))`` at ``u = u(t-1)``; gain ``<= gain``."""

    gain: float = 0.1
    width: float = 0.5
    kind = "dead_zone"

    def __post_init__(self):
        _positive("gain", self.gain, self.kind, strict=False)
        _positive("width", self.width, self.kind, strict=False)

    def _map(self, u):
        return u - np.clip(u, -self.width, self.width)


@register
@dataclass(frozen=True)
class Oscillator(StableNonlinearity):
    """Input-driven, damped limit-cycle-type oscillator per channel.

    ``x+ = rho R(theta) x + gain [tanh(u), 0]^T``, ``y = x_1``: a rotation by ``theta``
    contracted by ``rho < 1`` and excited through a saturating input; ``||rho R|| = rho``
    so the gain is ``<= gain / (1 - rho)``.
    """

    gain: float = 0.05
    rho: float = 0.9
    theta: float = 0.5
    kind = "oscillator"
    n_states = 2

    def __post_init__(self):
        _positive("gain", self.gain, self.kind, strict=False)
        r = _positive("rho", self.rho, self.kind, strict=False)
        if r >= 1:
            raise NonlinearityError(f"{self.kind}: rho must be < 1 for stability; got {r}")

    def gain_bound(self) -> float:  # noqa: D102
        return abs(self.gain) / (1 - self.rho)

    def output(self, x):  # noqa: D102
        return x[..., 0]

    def update(self, x, u):  # noqa: D102
        c, s = np.cos(self.theta), np.sin(self.theta)
        x1, x2 = x[..., 0], x[..., 1]
        n1 = self.rho * (c * x1 - s * x2) + self.gain * np.tanh(u)
        n2 = self.rho * (s * x1 + c * x2)
        return np.stack([n1, n2], axis=-1)


@register
@dataclass(frozen=True)
class NonlinearDamping(StableNonlinearity):
    """``x+ = a x / (1 + c x^2) + gain u``, ``y = x``: damping grows with amplitude.

    ``|d/dx (a x / (1 + c x^2))| <= |a|`` for ``c >= 0``, so with ``|a| < 1`` the gain is
    ``<= gain / (1 - |a|)``.
    """

    gain: float = 0.05
    a: float = 0.8
    c: float = 1.0
    kind = "nonlinear_damping"
    n_states = 1

    def __post_init__(self):
        _positive("gain", self.gain, self.kind, strict=False)
        _positive("c", self.c, self.kind, strict=False)
        if not abs(float(self.a)) < 1:
            raise NonlinearityError(f"{self.kind}: |a| must be < 1 for stability; got {self.a}")

    def gain_bound(self) -> float:  # noqa: D102
        return abs(self.gain) / (1 - abs(self.a))

    def output(self, x):  # noqa: D102
        return x[..., 0]

    def update(self, x, u):  # noqa: D102
        z = x[..., 0]
        return (self.a * z / (1 + self.c * z * z) + self.gain * u)[..., None]


@register
@dataclass(frozen=True)
class LogisticMap(StableNonlinearity):
    """Logistic-map dynamics made input-driven and stable.

    ``x+ = r s (1 - |s|) + gain u`` with ``s = clip(x, -1, 1)``, ``y = x``. The map
    ``s (1 - |s|)`` is the logistic parabola (odd extension, so ``Delta(0) = 0``) with
    slope ``<= 1``; with ``|r| < 1`` it is a contraction and the gain is
    ``<= gain / (1 - |r|)``. (The classical chaotic regime ``r > 1`` is not finite-gain.)
    """

    gain: float = 0.05
    r: float = 0.9
    kind = "logistic"
    n_states = 1

    def __post_init__(self):
        _positive("gain", self.gain, self.kind, strict=False)
        if not abs(float(self.r)) < 1:
            raise NonlinearityError(f"{self.kind}: |r| must be < 1 for a finite gain; got "
                                    f"{self.r}")

    def gain_bound(self) -> float:  # noqa: D102
        return abs(self.gain) / (1 - abs(self.r))

    def output(self, x):  # noqa: D102
        return x[..., 0]

    def update(self, x, u):  # noqa: D102
        s = np.clip(x[..., 0], -1, 1)
        return (self.r * s * (1 - np.abs(s)) + self.gain * u)[..., None]


def make_nonlinearity(kind: str, **params) -> StableNonlinearity:
    """Instantiate a registered nonlinearity by ``kind`` name.

    Raises
    ------
    NonlinearityError
        Unknown kind or bad parameters.
    """
    cls = NONLINEARITIES.get(kind)
    if cls is None:
        raise NonlinearityError(f"unknown nonlinearity kind {kind!r}; known: "
                                f"{sorted(NONLINEARITIES)}")
    allowed = {f.name for f in fields(cls)}
    extra = set(params) - allowed
    if extra:
        raise NonlinearityError(f"{kind}: unknown parameter(s) {sorted(extra)}; allowed: "
                                f"{sorted(allowed)}")
    return cls(**params)
