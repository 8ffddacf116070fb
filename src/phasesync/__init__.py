"""phasesync: phase-based analysis and design of synchronizing controllers.

Implements Mao, Wang, Chen, Qiu, *Diversity and Interaction Quality of a Heterogeneous
Multi-Agent System Applied to a Synchronization Problem*.

Everything public lives in this namespace (the modules ``phasesync._*`` are the
implementation); exceptions are in :mod:`phasesync.errors`.

The names are loaded lazily: ``__init__.pyi`` lists them (type checkers read it), and each
module is imported on first use (SPEC 1, :func:`lazy_loader.attach_stub`).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)

__version__ = "0.1.0"
