"""Linear isotropic elasticity: no viscoplastic source, no state."""
from __future__ import annotations

import numpy as np

from tsph_core.model import ElasticParameters, StateVariable


class LinearElastic:
    """Linear elastic solid (uniaxial stress in 1D, plane stress in 2D).

    Declares no source term, so the core skips all source work.
    """

    name = "linear_elastic"
    version = "1.0"

    class Parameters(ElasticParameters):
        """Linear elastic parameters (SI units)."""

    state: tuple[StateVariable, ...] = ()
    has_source = False

    @staticmethod
    def source(parameters, stress, state):  # pragma: no cover - never called
        raise RuntimeError("linear_elastic has no source term")
