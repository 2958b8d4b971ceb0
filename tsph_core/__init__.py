"""tsph core: Taylor-SPH for waves, impact and viscoplastic failure in solids.

The names below are imported on first use (PEP 562), so that ``import
tsph_core`` and ``tsph --help`` do not load numba, scipy, xarray or
matplotlib; submodules (``tsph_core.model``, ...) are reached the same way.
"""
from __future__ import annotations

import importlib
import os
import sys

__version__ = "0.1.0"

# A reader (xarray, ncdump) that opens a result while a run appends to it
# must not make the run fail, and HDF5's advisory file locks would: a
# locking reader's shared lock refuses the writer's exclusive one.  HDF5
# reads this setting once, when its library loads (with netCDF4 1.7.6 and
# HDF5 2.2, setting it after ``import netCDF4`` leaves the locks on), so it
# is set here, at tsph's first import.  Where netCDF4, h5py or tables was
# imported first it comes too late, and the recorder says so if a reader
# then holds it off (recorder.Recorder._append).
#: HDF5 was loaded before tsph could switch its file locking off
HDF5_LOADED_FIRST = ("HDF5_USE_FILE_LOCKING" not in os.environ
                     and any(m in sys.modules for m in ("netCDF4", "h5py", "tables")))
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")

#: public name -> the module that defines it
_EXPORTS = {
    "Case": "case",
    "load_case": "case",
    "ModelContractError": "contract",
    "check_model": "contract",
    "ConstitutiveModel": "model",
    "ElasticParameters": "model",
    "StateVariable": "model",
    "elastic_matrix": "model",
    "material_point": "point",
    "OutputError": "errors",
    "open_result": "recorder",
    "on_lattice": "recorder",
    "partial_path": "recorder",
    "Interrupted": "simulation",
    "NumericalFailure": "simulation",
    "Simulation": "simulation",
    "sweep": "sweeps",
    "open_sweep": "sweeps",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    else:
        try:
            value = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise  # a submodule's own missing dependency
            raise AttributeError(f"module 'tsph_core' has no attribute {name!r}") from None
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
