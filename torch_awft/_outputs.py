"""Where a command's per-mesh outputs go, checked before any computation (layer 1, stdlib).

The one rule every command that writes one set of files per mesh follows (``describe``,
``saliency``, ``segment``; ``match`` when it writes per-pair files):

* :func:`check_writable_folder` — ``--out`` / ``--cache`` must be a folder this process can
  write (or creatable as one): a file in the way, a read-only location or a virtual file
  system (``/proc``, ``/sys``, ``/dev`` but ``/dev/shm``) is a one-line
  :class:`~torch_awft.errors.OutputError` before anything is computed; the check creates
  nothing.
* :func:`output_names` — a mesh's outputs are named by its stem (``OUT/<stem>...``); when two
  meshes of one run share a stem (``S1/s.off S2/s.off``), every mesh of the run is named by
  its path relative to the meshes' common folder instead (``OUT/S1/s...``, ``OUT/S2/s...``);
  when even those collide (``a.off`` and ``a.ply`` in one folder) the run is refused, before
  computing, with an error naming both.  A path listed twice is done once.  So a run never
  overwrites one of its own results (a file of an earlier run is replaced, as a rerun does).
* :func:`output_file` — an atomic write whose failure (one unwritable output) is an
  :class:`OutputError` for that mesh only, so the command reports it and goes on.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from torch_awft._atomic import atomic_write
from torch_awft.errors import OutputError, TorchAWFTError

__all__ = ["check_writable_folder", "failure_line", "output_file", "output_names",
           "plan_outputs"]

log = logging.getLogger(__name__)
_VIRTUAL = ("/proc", "/sys", "/dev")  # kernel file systems, not for results ...
_TMPFS = ("/dev/shm",)  # ... except the shared-memory tmpfs


def check_writable_folder(path: str | os.PathLike, option: str = "--out") -> Path:
    """``path`` as an absolute Path, or OutputError naming ``option``, the path and the cause.

    Probes the folder (or its nearest existing parent) with a temporary file that is removed
    at once; creates nothing else.
    """
    p = Path(path).expanduser().absolute()
    where = f"{option} {path}"
    def under(roots: tuple[str, ...]) -> bool:
        return any(p == Path(r) or Path(r) in p.parents for r in roots)

    if under(_VIRTUAL) and not under(_TMPFS):
        raise OutputError(f"{where}: on a virtual file system ({p.parts[1]}), not writable")
    q = p
    try:
        while not q.exists() and q != q.parent:
            q = q.parent
        folder = q.is_dir()
        if folder:
            fd, probe = tempfile.mkstemp(dir=q, prefix=".awft-probe-")
    except OSError as exc:
        raise OutputError(f"{where}: not writable ({exc.strerror or type(exc).__name__})") \
            from None
    if not folder:
        what = "is a file" if q == p else f"cannot be created ({q} is a file)"
        raise OutputError(f"{where}: {what}, not a folder")
    os.close(fd)
    os.unlink(probe)
    return p


def output_names(meshes: Sequence[str], out: str | os.PathLike) -> dict[str, Path]:
    """Output stem (``OUT/<name>``, no suffix) of each distinct mesh path, in input order.

    Raises OutputError when two meshes would write the same files (see the module doc).
    """
    unique: dict[str, Path] = {}
    seen_paths: set[Path] = set()
    for m in meshes:
        resolved = Path(m).expanduser().resolve()
        if resolved in seen_paths:
            log.warning("%s listed twice: done once", m)
            continue
        seen_paths.add(resolved)
        unique[m] = resolved
    names = {m: Path(r.stem) for m, r in unique.items()}
    if len({str(n).casefold() for n in names.values()}) < len(names):
        common = Path(os.path.commonpath([str(r.parent) for r in unique.values()]))
        names = {m: r.relative_to(common).with_suffix("") for m, r in unique.items()}
    seen: dict[str, str] = {}
    for m, n in names.items():
        other = seen.setdefault(str(n).casefold(), m)
        if other != m:
            raise OutputError(f"{other} and {m} would both write {Path(out) / n}.*: give "
                              "them different file names or run them separately")
    return {m: Path(out) / n for m, n in names.items()}


def plan_outputs(meshes: Sequence[str], out: str | os.PathLike,
                 cache: str | os.PathLike | None = None) -> dict[str, Path]:
    """The checks of a per-mesh command before it computes anything: ``out`` (and ``cache``
    when given) writable folders, then :func:`output_names` of ``meshes`` under ``out``."""
    folder = check_writable_folder(out, "--out")
    if cache:
        check_writable_folder(cache, "--cache")
    return output_names(meshes, folder)


def failure_line(exc: BaseException, where: object) -> str:
    """The one ``error:`` line of a mesh that failed with a library error or an OSError
    (``where`` names the mesh's outputs when the OSError does not say which file)."""
    if isinstance(exc, TorchAWFTError):
        return f"error: {exc}"
    if isinstance(exc, OSError):
        return f"error: {exc.filename or where}: {exc.strerror or exc}"
    return f"error: {where}: {type(exc).__name__}: {exc}"


@contextmanager
def output_file(path: str | os.PathLike, mode: str = "wb", **kwargs: Any) -> Iterator[IO[Any]]:
    """:func:`~torch_awft._atomic.atomic_write`, an OSError becoming a one-line OutputError."""
    try:
        with atomic_write(path, mode, **kwargs) as fh:
            yield fh
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or type(exc).__name__})") \
            from None
