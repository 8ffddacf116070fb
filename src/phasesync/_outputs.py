"""Safe output folders: checked before any work, written whole or not at all.

A run writes into a fresh temporary folder beside the target and renames it into place
when every file is written, so a crash leaves the previous folder intact and never a half
output. A target that exists must be a folder that phasesync wrote (it holds the marker
file :data:`MARKER`), or empty; it is then replaced as a whole. Nothing else is ever
overwritten: a target that is a file, a symlink, a folder with other files, or one that
holds (or is) an input of the run is refused.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["OutputError", "MARKER", "SWEEP_MARKER", "SWEEP_FILES", "check_out_dir",
           "check_sweep_dir", "check_new_file", "write_new_file", "sweep_name",
           "output_folder"]

#: File that marks a folder written by phasesync (safe to replace by a later run).
MARKER = ".phasesync-output"
#: File that marks a sweep's folder: its store grows run after run and is never replaced.
SWEEP_MARKER = ".phasesync-sweep"
#: What a sweep writes in its folder (a folder of these alone is a sweep's, marked or not).
SWEEP_FILES = frozenset({SWEEP_MARKER, "store", "tradeoff.png", "conservatism.png",
                         "sweep_report.md"})


def check_out_dir(out, inputs=()) -> Path:
    """Check that ``out`` can receive a run's outputs; return it as an absolute path.

    Raises
    ------
    OutputError
        ``out`` is empty, a file, a symlink, a folder with files phasesync did not write,
        an input of the run, or a folder that holds an input; or its parent is missing or
        not writable.
    """
    p = _folder(out, inputs, "a run replaces the folder")
    try:
        here = Path.cwd().resolve()
    except OSError:  # the current folder was removed: nothing to protect
        here = None
    if here is not None and (p == here or p in here.parents):  # p is resolved
        raise OutputError(f"--out {str(out)!r} is the current folder or holds it, and a run "
                          "replaces the folder as a whole: give a folder inside it, e.g. "
                          "--out phasesync-out")
    if p.is_dir():
        entries = [e.name for e in p.iterdir()]
        if SWEEP_MARKER in entries or _sweep_folder(p, entries):
            raise OutputError(f"--out {str(p)!r} holds a sweep's store, which a design would "
                              "replace: choose another folder")
        marked = (p / MARKER).is_file() and not (p / MARKER).is_symlink()
        if entries and not marked:
            raise OutputError(f"--out {str(p)!r} already holds files that phasesync did not "
                              f"write ({_holds(entries)}): choose an empty or new folder")
        written = _written(p)
        added = sorted(e for e in set(entries) - {MARKER}
                       if e not in written or (p / e).is_dir() and not (p / e).is_symlink())
        if added:
            raise OutputError(f"--out {str(p)!r} holds {_holds(added)}, which phasesync did "
                              "not write, and a run replaces the folder as a whole: move "
                              "them out, or choose another folder")
    return _writable(p)


#: The marker's line before the names of the files a run wrote (one per line).
WROTE = "files:"


#: The files a design writes, by name: what a marker without its list (an earlier
#: version's, or an edited one) lets a later run replace.
DESIGN_FILES = re.compile(r"design\.json|report\.md|graph\.png|aligned_ranges\.png|"
                          r"disagreement\.png|clusters\.png|trajectories_output[0-9]+\.png")


def _written(p: Path) -> set[str]:
    """The names the marker of ``p`` lists as written by phasesync (files only: a folder
    of a listed name is the user's); for a marker without the list, the names a design
    writes (:data:`DESIGN_FILES`)."""
    try:
        text = (p / MARKER).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        text = ""
    lines = text.splitlines()
    if WROTE in lines:
        return {n for n in lines[lines.index(WROTE) + 1:] if DESIGN_FILES.fullmatch(n)}
    return {e.name for e in p.iterdir() if DESIGN_FILES.fullmatch(e.name)}


def check_sweep_dir(out, inputs=(), name: str | None = None) -> Path:
    """Check that ``out`` can hold the sweep ``name`` (new, empty, or that sweep's folder,
    which the sweep resumes); return it as an absolute path.

    Raises
    ------
    OutputError
        As :func:`check_out_dir`; also for a design's output folder (a later design would
        replace the sweep's store with it) and for another sweep's folder (its store would
        mix two sweeps).
    """
    p = _folder(out, inputs, "a sweep writes its store there")
    if p.is_dir():
        entries = [e.name for e in p.iterdir()]
        if MARKER in entries:
            raise OutputError(f"--out {str(p)!r} holds a design's outputs (a later design "
                              "would replace the sweep's store): choose another folder")
        if entries and SWEEP_MARKER not in entries and not _sweep_folder(p, entries):
            raise OutputError(f"--out {str(p)!r} already holds files that phasesync did not "
                              f"write ({_holds(entries)}): choose an empty or new folder, or "
                              "a sweep's folder to resume it")
        held = sweep_name(p) if SWEEP_MARKER in entries else None
        if name is not None and held is not None and held != name:
            raise OutputError(f"--out {str(p)!r} holds the sweep {held!r}, not {name!r}: "
                              "its store would mix two sweeps; choose another folder")
    return _writable(p)


def sweep_name(p: Path) -> str | None:
    """The sweep name that the marker of the folder ``p`` records (``None``: none)."""
    try:
        text = (Path(p) / SWEEP_MARKER).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    for line in text.splitlines():
        if line.startswith("sweep: "):
            return line[len("sweep: "):]
    return None


def _sweep_folder(p: Path, entries: list[str]) -> bool:
    """A folder of a sweep's files only, its store among them holding the sweep's points
    and nothing else (sweeps written before the marker)."""
    st = p / "store"
    if not ("store" in entries and st.is_dir() and not st.is_symlink()
            and set(entries) <= SWEEP_FILES):
        return False
    names = [q.name for q in st.iterdir()]
    return bool(names) and all(n.endswith(".parquet") and n.startswith(("point-", ".tmp-"))
                               for n in names)


def _folder(out, inputs, why: str) -> Path:
    """``out`` as an absolute path: not empty, a symlink, a file, or an input's folder."""
    if not isinstance(out, (str, os.PathLike)):
        raise OutputError(f"the output folder must be a path (str or os.PathLike); got "
                          f"{type(out).__name__}")
    if str(out).strip() == "":
        raise OutputError(f"--out {str(out)!r} is empty or blank: give a folder name")
    p = Path(out)
    try:  # a name too long, a component that is a file: the OS says why, named here
        if p.is_symlink():
            raise OutputError(f"--out {str(p)!r} is a symlink; give a real folder")
        # the real path, '..' resolved: 'r/../r' went through 'r' itself, which the run
        # moves aside, and the previous output was lost in a hidden folder
        p = p.resolve()
        if p.exists() and not p.is_dir():
            raise OutputError(f"--out {str(p)!r} is an existing file, not a folder")
        for up in p.parents:
            if up.exists():
                if not up.is_dir():
                    raise OutputError(f"--out {str(p)!r}: {str(up)!r} is a file, not a folder")
                break
        for inp in inputs:
            q = Path(inp).resolve()
            if q == p or p in q.parents:
                raise OutputError(f"--out {str(p)!r} holds the input {str(inp)!r}; {why}: "
                                  "choose another one")
    except OSError as exc:
        raise OutputError(f"--out {str(out)!r}: {exc.strerror or exc}") from None
    return p


def check_new_file(out) -> Path:
    """Check that a new file can be written at ``out`` (``--out`` of ``generate``: it
    never overwrites); return it as a ``Path``.

    Raises
    ------
    OutputError
        ``out`` is blank or exists; its folder is missing, a file, or not writable; or
        the OS refuses the name (too long ...).
    """
    if not isinstance(out, (str, os.PathLike)) or not str(out).strip():
        raise OutputError("--out is empty: give the name of the spec file to write")
    p = Path(out)
    try:
        if p.exists() or p.is_symlink():
            raise OutputError(f"--out {str(p)!r} exists; a generated spec is written to a "
                              "new path only (it never overwrites): choose a new name")
        if p.parent.exists() and not p.parent.is_dir():
            raise OutputError(f"--out {str(p)!r}: {str(p.parent)!r} is a file, not a folder")
        if not p.parent.is_dir():
            raise OutputError(f"--out {str(p)!r}: the folder {str(p.parent)!r} does not "
                              "exist")
    except OSError as exc:  # a name too long ...
        raise OutputError(f"--out {str(p)!r}: {exc.strerror or exc}") from None
    if not os.access(p.parent, os.W_OK):
        raise OutputError(f"--out {str(p)!r}: cannot write in {str(p.parent)!r}")
    return p


def write_new_file(p: Path, data: bytes) -> None:
    """Write ``data`` to the new file ``p`` exclusively (never over a file made
    meanwhile), leaving no half file behind when the write fails (a full disk)."""
    try:
        f = open(p, "xb")
    except OSError as exc:
        raise OutputError(f"--out {str(p)!r}: cannot write the spec "
                          f"({exc.strerror or exc})") from None
    try:
        with f:
            f.write(data)
    except OSError as exc:
        p.unlink(missing_ok=True)
        raise OutputError(f"--out {str(p)!r}: cannot write the spec "
                          f"({exc.strerror or exc})") from None


def _writable(p: Path) -> Path:
    """``p`` when a folder can be created beside it (checked by a probe folder)."""
    parent = p.parent
    if not parent.is_dir():
        raise OutputError(f"--out {str(p)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputError(f"--out {str(p)!r}: cannot write in {str(parent)!r}")
    try:  # the same probe the run will need, before any work
        os.rmdir(tempfile.mkdtemp(prefix=f".{p.name}.probe-", dir=parent))
    except OSError as exc:
        raise OutputError(f"--out {str(p)!r}: cannot create a folder in {str(parent)!r} "
                          f"({exc.strerror})") from None
    return p


@contextlib.contextmanager
def output_folder(out, inputs=()) -> Iterator[Path]:
    """Context manager: a temporary folder that replaces ``out`` on success.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> base = pathlib.Path(tempfile.mkdtemp())
    >>> with output_folder(base / "run") as tmp:
    ...     _ = (tmp / "a.txt").write_text("x")
    >>> sorted(p.name for p in (base / "run").iterdir())
    ['.phasesync-output', 'a.txt']
    """
    target = check_out_dir(out, inputs)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    except OSError as exc:
        raise OutputError(f"--out {str(target)!r}: cannot create a folder in "
                          f"{str(target.parent)!r} ({exc.strerror})") from None
    try:
        # mkdtemp makes it private (0700); the folder the user asked for gets the mode
        # any new folder gets under their umask
        os.chmod(tmp, 0o777 & ~_umask())
        (tmp / MARKER).write_text("written by phasesync; a later run replaces this folder\n")
        yield tmp
        names = sorted(e.name for e in tmp.iterdir() if e.name != MARKER)
        (tmp / MARKER).write_text("written by phasesync; a later run replaces this folder "
                                  "(and refuses it if it holds other files)\n" + WROTE
                                  + "\n" + "".join(n + "\n" for n in names))
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.rename(target, old / target.name)
        os.rename(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _holds(entries: list[str]) -> str:
    """``'a'``, or ``'a' and 2 more`` for the refusal of a foreign output folder."""
    first = repr(sorted(entries)[0])
    return first if len(entries) == 1 else f"{first} and {len(entries) - 1} more"
