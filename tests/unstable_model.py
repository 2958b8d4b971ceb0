"""A deliberately unstable 'model' for the blow-up test: eps_dot_vp = -rate D^-1 sigma
makes the stress grow like exp(rate t)."""
import numpy as np

from pydantic import Field

from tsph_core.model import ElasticParameters, StateVariable, elastic_matrix


class Unstable:
    """A source that makes the stress grow like exp(rate t) (for the blow-up test)."""

    name = "unstable"
    version = "test"
    example = dict(density=2000.0, E=8e7, nu=0.3)

    class Parameters(ElasticParameters):
        rate: float = Field(1e4, description="growth rate of the stress [1/s]")

    state: tuple[StateVariable, ...] = ()
    has_source = True

    @staticmethod
    def source(parameters, stress, state):
        dim = 1 if stress.shape[1] == 1 else 2
        c = np.linalg.inv(elastic_matrix(parameters.E, parameters.nu, dim))
        return -parameters.rate * stress @ c.T, np.zeros_like(state)


# A model given only as a pointwise kernel (no vectorised ``source``): the
# core derives ``source``/``active`` from it.  A Perzyna-like flow that
# returns NaN once the compression exceeds ``limit`` after compaction has
# started (so not at the initial state, where the contract's probe looks:
# the run must catch it), to test that the compiled backend stops with exit
# status 3 instead of accepting it.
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
    value = np.nan if (pressure > limit and q[0] > 1e-6) else fluidity * (pressure - 0.5 * limit) / limit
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

    example = dict(density=2000.0, E=8e7, nu=0.3)

    class Parameters(ElasticParameters):
        fluidity: float = Field(10.0, description="fluidity [1/s]")
        limit: float = Field(1e5, description="mean pressure above which the rate is NaN [Pa]")

    state = (StateVariable("ev", "1", "volumetric viscoplastic strain", 0.0),)
    has_source = True
    source = None

    @staticmethod
    def pack(parameters):
        return np.array([parameters.fluidity, parameters.limit])

    kernel = staticmethod(_nan_kernel)
