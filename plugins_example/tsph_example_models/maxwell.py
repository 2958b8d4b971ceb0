"""A Maxwell viscoelastic solid: a model given only as a vectorised NumPy
``source``, with no kernel (the slow path, which every tsph backend runs)."""
from __future__ import annotations

import numpy as np
from pydantic import Field

from tsph_core.model import ElasticParameters, StateVariable, engineering_rate, invariants


class MaxwellViscoelastic:
    """Maxwell viscoelastic solid: the deviatoric stress relaxes with time tau.

    ``eps_dot_vp = s / (2 G tau)`` with ``s`` the stress deviator and
    ``G = E / (2 (1 + nu))`` the shear modulus: at frozen strain, in 3D, the
    deviator decays as ``exp(-t / tau)`` and the mean stress stays.  Stress is
    tension positive.  There is no yield surface: every particle flows, so the
    model declares no ``active`` check.
    """

    name = "maxwell_viscoelastic"
    version = "0.2"
    protocol = 2
    #: parameters of the contract's probe (tsph_core.contract)
    example = dict(density=2000.0, E=8e7, nu=0.3, tau=0.02)

    class Parameters(ElasticParameters):
        """Maxwell parameters (SI units)."""

        tau: float = Field(gt=0, description="relaxation time of the deviatoric stress [s]")

    state: tuple[StateVariable, ...] = ()
    has_source = True

    @staticmethod
    def source(parameters, stress, state):
        """Engineering ``eps_dot_vp`` (n, nstress) and no state rates (n, 0)."""
        _, s, _ = invariants(stress)  # deviator, tensor components (xx, yy, zz, xy)
        G = parameters.E / (2.0 * (1.0 + parameters.nu))
        rate4 = s / (2.0 * G * parameters.tau)
        return engineering_rate(rate4, stress.shape[1]), np.zeros((stress.shape[0], 0))
