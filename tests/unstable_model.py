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


# A model given only as a pointwise kernel (no vectorised ``source``): the
# core derives ``source``/``active`` from it.  A Perzyna-like flow that
# returns NaN once the compression exceeds ``limit``, to test that the
# compiled backend stops with exit status 3 instead of accepting it.
import numba  # noqa: E402

from tsph_core.model import KERNEL_SIGNATURE  # noqa: E402


@numba.njit(KERNEL_SIGNATURE, cache=True)
def _nan_kernel(prm, sig, q, ep, qd, jac, want_jac):
    fluidity, limit = prm[0], prm[1]
    ep[:] = 0.0
    qd[0] = 0.0
    if want_jac:
        jac[:, :] = 0.0
    pressure = -(sig[0] + sig[1] + sig[2]) / 3.0
    if pressure <= 0.5 * limit:
        return False
    value = np.nan if pressure > limit else fluidity * (pressure - 0.5 * limit) / limit
    for c in range(3):
        ep[c] = -value / 3.0
    qd[0] = value
    if want_jac:
        for c in range(3):
            for b in range(3):
                jac[c, b] = fluidity / (9.0 * limit)
            jac[4, c] = -fluidity / (3.0 * limit)
    return True


class KernelOnly:
    """A compaction model given only as a kernel, which fails above ``limit``."""

    name = "kernel_only"
    version = "test"

    class Parameters(ElasticParameters):
        fluidity: float = 10.0
        limit: float = 1e5

    state = (StateVariable("ev", "1", "volumetric viscoplastic strain", 0.0),)
    has_source = True
    source = None

    @staticmethod
    def pack(parameters):
        return np.array([parameters.fluidity, parameters.limit])

    kernel = staticmethod(_nan_kernel)
