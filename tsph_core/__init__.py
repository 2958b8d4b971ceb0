"""tsph core: Taylor-SPH for waves, impact and viscoplastic failure in solids."""
from .case import Case, load_case
from .contract import ModelContractError, check_model
from .model import ConstitutiveModel, ElasticParameters, StateVariable, elastic_matrix
from .point import material_point
from .recorder import OutputError, open_result, partial_path
from .simulation import Interrupted, NumericalFailure, Simulation

__version__ = "0.1.0"

__all__ = [
    "Case",
    "ConstitutiveModel",
    "ElasticParameters",
    "Interrupted",
    "ModelContractError",
    "NumericalFailure",
    "OutputError",
    "Simulation",
    "open_result",
    "partial_path",
    "StateVariable",
    "check_model",
    "elastic_matrix",
    "load_case",
    "material_point",
    "__version__",
]
