"""One vocabulary of outcomes for every result type (as diffrax's ``RESULTS``).

A diversity, an essential phase, an alignment, a certificate and a design each carry an
:class:`Outcome`; ``outcome.message`` says what it means. ``bool(outcome.ok)`` is the
one test of "did it work as asked".
"""

from __future__ import annotations

import enum

__all__ = ["Outcome"]


class Outcome(enum.Enum):
    """What a computation established.

    ``CERTIFIED``
        Proven to the stated tolerance (a bracket within ``tol``; a design whose every
        certificate holds).
    ``UNRESOLVED``
        A valid result that is looser than asked (a certified bracket wider than ``tol``).
    ``INFEASIBLE``
        Proven not to hold (a certificate of infeasibility: not alignable, conditions
        that fail; for a design the condition is sufficient only, so other controllers
        may still synchronize the network).
    ``NOT_CERTIFIED``
        A candidate that works numerically but lacks a certificate (a design whose
        small-gain certificate fails or was not computed).
    ``FAILED``
        No usable answer (a solver or numerical failure, no stabilising gain).
    """

    CERTIFIED = ("certified", "proven within the stated tolerance")
    UNRESOLVED = ("unresolved", "valid, but the certified bracket is wider than the "
                                "tolerance asked for")
    INFEASIBLE = ("infeasible", "proven not to hold, the certificate attached (for a "
                                "design: the theorem's condition, which is sufficient, "
                                "not necessary, for synchronization)")
    NOT_CERTIFIED = ("not certified", "a candidate that works numerically, without a "
                                      "complete certificate")
    FAILED = ("failed", "no usable answer")

    def __init__(self, label: str, message: str):
        self.label = label
        self.message = message

    @property
    def ok(self) -> bool:
        """``True`` only for :attr:`CERTIFIED`."""
        return self is Outcome.CERTIFIED

    def __str__(self) -> str:
        return self.label
