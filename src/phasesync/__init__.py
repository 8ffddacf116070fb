"""phasesync: phase-based analysis and design of synchronizing controllers.

Implements Mao, Wang, Chen, Qiu, *Diversity and Interaction Quality of a Heterogeneous
Multi-Agent System Applied to a Synchronization Problem*.

Everything public lives in this namespace (the modules ``phasesync._*`` are the
implementation); exceptions are in :mod:`phasesync.errors`.

The names are loaded lazily: ``__init__.pyi`` lists them (type checkers read it), and each
module is imported on first use (SPEC 1, :func:`lazy_loader.attach_stub`).
"""

import logging as _logging

import lazy_loader as _lazy

# a library prints nothing unless its user configures logging (Python's last-resort
# handler wrote design() warnings to stderr)
_logging.getLogger("phasesync").addHandler(_logging.NullHandler())

_lazy_getattr, _lazy_dir, __all__ = _lazy.attach_stub(__name__, __file__)

__version__ = "0.1.0"


def __getattr__(name: str):
    """The public name ``name``, imported on first use; a misspelled one says what was
    meant (lazy_loader's own message names no candidate)."""
    try:
        return _lazy_getattr(name)
    except AttributeError:
        import difflib

        near = difflib.get_close_matches(name, __all__, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise AttributeError(f"module 'phasesync' has no attribute {name!r}{hint}",
                             name=name, obj=None) from None


def __dir__() -> list[str]:
    """The public names and the module's own (``__version__``, ...)."""
    return sorted(set(_lazy_dir()) | {"__version__", "__all__", "__doc__", "__file__",
                                      "__name__", "__path__"})
