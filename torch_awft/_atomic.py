"""Atomic file writes (layer 1, stdlib only): a temporary file in the target folder, then
:func:`os.replace`, so a reader never sees a half-written file and concurrent writers of the
same path each leave a complete one.  Every on-disk cache of the package writes through here.

A writer holds an exclusive :func:`fcntl.flock` on its temporary file until the file is moved
into place, so :func:`remove_stale_temporaries` can tell the leftovers of a killed writer (the
kernel drops the lock of a dead process) from a file being written right now.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locks, no sweeping
    fcntl = None  # type: ignore[assignment]

__all__ = ["atomic_write", "file_lock", "remove_stale_temporaries"]

log = logging.getLogger(__name__)
TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: mkstemp creates 0600 files; a cache on a shared filesystem must be readable by the other
#: users' workers, so the final file gets the mode an ordinary ``open`` would have given it.
_FILE_MODE = 0o666 & ~_umask()


@contextmanager
def atomic_write(
    path: str | os.PathLike, mode: str = "wb", *, fsync: bool = False,
    newline: str | None = None, encoding: str | None = None,
    commit: Callable[[Path, Path], None] | None = None,
) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success move it onto ``path``.

    On any exception (Ctrl-C included) the temporary file is removed and ``path`` is untouched.
    ``newline`` and ``encoding`` are :func:`open`'s, for text modes (``newline=""`` for csv).
    ``commit(tmp, path)``, when given, replaces the final :func:`os.replace` (it may decide
    to keep an existing ``path``; a ``tmp`` it leaves behind is removed).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:40]}.",
                               suffix=TEMP_SUFFIX)
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # "being written" (a new file)
        text_kw = {} if "b" in mode else {"newline": newline, "encoding": encoding}
        with os.fdopen(fd, mode, **text_kw) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
            os.chmod(tmp, _FILE_MODE)
            # moved while still locked: a sweeper never sees an unlocked complete temp file
            (commit or os.replace)(Path(tmp), path)
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextmanager
def file_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive :func:`fcntl.flock` on ``path`` (created if missing) in the block."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as fh:
        if fcntl is not None:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def remove_stale_temporaries(folder: str | os.PathLike, min_age: float = 600.0) -> int:
    """Remove the temporary files of :func:`atomic_write` in ``folder`` whose writer is gone.

    A temporary file is stale when nobody holds its lock (its writer was killed) and it was
    last modified more than ``min_age`` seconds ago: the age covers the instant between its
    creation and its locking, and writers of package versions that did not lock yet (a
    shared cache may be used by both).  Returns the number of files removed.
    """
    if fcntl is None:  # pragma: no cover
        return 0
    removed = 0
    now = time.time()
    try:
        candidates = [p for p in Path(folder).glob(f".*{TEMP_SUFFIX}") if p.is_file()]
    except OSError:
        return 0
    for p in candidates:
        try:
            with open(p, "rb") as fh:
                if now - os.fstat(fh.fileno()).st_mtime < min_age:
                    continue
                try:
                    fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    continue  # a live writer holds it
                p.unlink()
                removed += 1
        except OSError:
            continue  # gone already, or not ours to remove
    if removed:
        log.warning("%s: removed %d temporary file(s) left by interrupted writers", folder,
                    removed)
    return removed
