"""A deliberately unstable 'model' for the blow-up test: eps_dot_vp = -rate D^-1 sigma
makes the stress grow like exp(rate t)."""
import numpy as np

from tsph_core.model import ElasticParameters, StateVariable, elastic_matrix


class Unstable:
    name = "unstable"
    version = "test"

    class Parameters(ElasticParameters):
        rate: float = 1e4

    state: tuple[StateVariable, ...] = ()
    has_source = True

    @staticmethod
    def source(parameters, stress, state):
        dim = 1 if stress.shape[1] == 1 else 2
        c = np.linalg.inv(elastic_matrix(parameters.E, parameters.nu, dim))
        return -parameters.rate * stress @ c.T, np.zeros_like(state)
