"""An example third-party model: elastic with linear stress relaxation.

eps_dot_vp = sigma_dev-free toy: eps_dot_vp = D^-1 sigma / tau, i.e. the
stress relaxes as d sigma/dt = D eps_dot - sigma / tau (a Maxwell solid).
It imports only ``tsph_core.model``, as every plugin should.
"""
import numpy as np
from pydantic import Field

from tsph_core.model import ElasticParameters, StateVariable, elastic_matrix


class DampedElastic:
    name = "damped_elastic"
    version = "0.1"

    class Parameters(ElasticParameters):
        tau: float = Field(gt=0, description="relaxation time [s]")

    state: tuple[StateVariable, ...] = ()
    has_source = True

    @staticmethod
    def source(parameters, stress, state):
        dim = 1 if stress.shape[1] == 1 else 2
        compliance = np.linalg.inv(elastic_matrix(parameters.E, parameters.nu, dim))
        return stress @ compliance.T / parameters.tau, np.zeros_like(state)
