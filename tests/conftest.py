import os
import sys
from pathlib import Path

# The suite runs on two pytest-xdist workers (pyproject.toml, addopts), each
# with numba's threads.  libgomp's idle threads spin before they sleep, and
# on two cores the spinning threads of one worker starve the other: the
# suite took more than 10 minutes, against 130 s with passive waiting
# (docs/benchmarks.md, "The test suite").  Read when the OpenMP layer loads,
# at the first threaded call, so it must be set before any test runs one.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# OpenBLAS's threads (numpy's eigenvalues of the stability tests) spin in the
# same way; one per worker.  Read when numpy loads: before the import below.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# HDF5 reads its file-locking setting once, when the library loads, and the
# tests' readers (tests/long_run.py) import netCDF4 before tsph_core, which
# sets it: set here, the suite's processes lock no more than `tsph run` does.
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

ROOT = Path(__file__).parents[1]
# scene set-ups are shared with benchmarks/ (one definition, two users)
sys.path.insert(0, str(ROOT / "benchmarks"))


def _compile_threaded():
    """The main job's compiled code: the threaded elastic phases, the
    threaded spurious-mode sums and the taylor source's loop (about 23 s on
    an empty cache; the loop last, when the other share has compiled the
    plane-stress ROS3P copy it calls)."""
    import tsph_core as tsph
    from tsph_core import fused

    sim = tsph.Simulation(tsph.load_case(ROOT / "examples" / "soil_elastic.toml"))
    sim.step(1)
    sim.spurious_energy()
    fused._compiled_source(3, 2)


def _compile_serial():
    """The plane-stress and the general ROS3P, the small scenes' serial
    phases, the split coupling's relaxation loop and the material point
    (about 23 s)."""
    import tsph_core as tsph
    from tsph_core import fused

    fused._ros3p_at((3, 2))
    fused._ros3p_at(None)
    case = tsph.load_case(ROOT / "examples" / "bar_viscoplastic.toml")
    case.numerics.source_coupling = "split"
    sim = tsph.Simulation(case)
    sim.step(20)
    sim.spurious_energy()
    from tsph_models.perzyna_cam_clay import PerzynaCamClay
    tsph.material_point(PerzynaCamClay, PerzynaCamClay.example, (-0.1, -0.1, 0.0), 1e-3, steps=2)


@pytest.fixture(scope="session", autouse=True)
def _share_the_compilation():
    """On an empty Numba cache each worker would compile the same kernels,
    and the two compilations would take the two cores for about 50 s.
    Instead each worker first compiles its share of the kernels that most
    tests need, and the other loads them from the cache when it reaches
    them.  Only the order of the compilation changes: every function is
    compiled from the same source with the same signature as when a test
    first calls it.  A warm cache makes this a load of about a second."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not worker.startswith("gw") or count < 2:
        return
    # share j goes to worker j; any further worker compiles as it goes
    for j, share in enumerate((_compile_threaded, _compile_serial)):
        if j % count == int(worker[2:]):
            share()


@pytest.fixture(autouse=True)
def _one_thread_per_worker():
    """With two or more pytest-xdist workers on the machine's cores, a run
    in a test uses one numba thread unless it sets ``[numerics] threads``
    itself (a Simulation sets the count it asks for, and it stays set, so
    it is reset before each test).  Two workers of two threads each on two
    cores take turns at every parallel loop: 13 x 13 elastic steps took 206
    to 248 us each on two threads with passive waiting, against 74 to 93 us
    on one, in one process (docs/benchmarks.md, "The test suite").  The
    threaded code still runs on one thread above fused.SERIAL_BELOW, and the
    tests that compare thread counts set theirs."""
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) >= 2:
        import numba

        numba.set_num_threads(1)
    yield


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
