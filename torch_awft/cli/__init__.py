"""The ``torch-awft`` command line: a thin shell over the library (see :mod:`.main`)."""

from torch_awft.cli.main import main

__all__ = ["main"]
