"""Exceptions that the command line catches, in a module light enough to
import before anything else (``tsph --help`` must not load numba or HDF5)."""


class OutputError(RuntimeError):
    """The result file cannot be written (a path, a permission, a full disk):
    exit status 2 from the command line."""


class OutputBusy(OutputError):
    """Another run holds the lock on this output."""
