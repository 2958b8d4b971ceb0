"""tsph core: Taylor-SPH for waves, impact and viscoplastic failure in solids.

The names below are imported on first use (PEP 562), so that ``import
tsph_core`` and ``tsph --help`` do not load numba, scipy, xarray or
matplotlib; submodules (``tsph_core.model``, ...) are reached the same way.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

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
