"""Exceptions raised by torch_awft.

Every failure caused by user input is reported as a :class:`TorchAWFTError` subclass whose
message names the offending file (or ``<array>``) and the cause in one line, instead of a
traceback from deep inside ARPACK, LAPACK or trimesh.
"""

from __future__ import annotations


class TorchAWFTError(Exception):
    """Base class of every error torch_awft raises on purpose."""


class MeshError(TorchAWFTError, ValueError):
    """The mesh cannot be used: unreadable file, broken geometry or topology."""


class SolverError(TorchAWFTError, RuntimeError):
    """An eigen-solve failed or its result did not pass the residual/orthonormality checks."""


class CacheError(TorchAWFTError):
    """A cache entry is unreadable, stale or inconsistent (normally recomputed with a warning)."""


class ConfigError(TorchAWFTError, ValueError):
    """A configuration file or parameter is invalid."""


class OutputError(TorchAWFTError, OSError):
    """An output or cache location cannot be written (read-only, a file in the way of a folder
    or the reverse, a virtual file system such as /proc), or two outputs of one run would
    share a file."""
