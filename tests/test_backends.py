"""The compiled backend against its oracles.

* the pointwise kernels of the shipped models against their NumPy sources
  (written independently, from docs/models.md), and their analytic
  Jacobians against central differences;
* the compiled per-particle relaxation (ROS3P) against a Radau solution of
  the same local ODE built from the NumPy source;
* the fused step against the reference NumPy step: to round-off on every
  elastic example, and on the viscoplastic soil sample against a tightly
  integrated reference run;
* bit-identical results for any thread count, and exit status 3 when a
  kernel returns NaN.
"""
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import tsph_core as tsph
from tsph_core import fused, pointwise, registry, source
from tsph_core.cli import main
from tsph_core.model import elastic_matrix

from setups import boundary_set, elastic_case

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))

CC = dict(density=2000.0, E=8e7, nu=0.3, gamma=20.0, N=1.0, pc0=6e5, e0=1.0,
          kappa=0.08, M=1.2, **{"lambda": 1.0})
VM = dict(density=7800.0, E=2e11, nu=0.3, gamma=400.0, N=1.5, sigma_y0=3e8, H=-1e9,
          sigma_y_min=1e8)


def states(name, n, ns, rng):
    """Random stresses around the yield surface, and states."""
    scale = 6e5 if name == "perzyna_cam_clay" else 4e8
    s = rng.normal(0.0, scale, (n, ns))
    s[:, :min(2, ns)] -= 0.5 * scale
    if name == "perzyna_cam_clay":
        q = np.column_stack([rng.uniform(3e5, 7e5, n), rng.uniform(0.0, 0.1, n)])
    else:
        q = rng.uniform(0.0, 0.1, (n, 1))
    return s, q


@pytest.mark.parametrize("name, prm", [("perzyna_cam_clay", CC), ("perzyna_von_mises", VM)])
@pytest.mark.parametrize("ns", [1, 3])
def test_kernel_matches_the_numpy_source(name, prm, ns):
    m = registry.load(name)
    p = m.Parameters(**prm)
    s, q = states(name, 3000, ns, np.random.default_rng(ns))
    ep, qd = pointwise.evaluate(m.kernel, m.pack(p), s, q)
    ep_ref, qd_ref = m.source(p, s, q)
    active = m.active(p, s, q)
    assert 0.2 < active.mean() < 1.0  # both sides of the surface are sampled
    np.testing.assert_array_equal(pointwise.evaluate_active(m.kernel, m.pack(p), s, q), active)
    np.testing.assert_allclose(ep, ep_ref, rtol=0, atol=1e-13 * np.abs(ep_ref).max())
    np.testing.assert_allclose(qd, qd_ref, rtol=0, atol=1e-13 * np.abs(qd_ref).max())


@pytest.mark.parametrize("name, prm", [("perzyna_cam_clay", CC), ("perzyna_von_mises", VM)])
def test_kernel_jacobian_matches_central_differences(name, prm):
    m = registry.load(name)
    pk = m.pack(m.Parameters(**prm))
    rng = np.random.default_rng(7)
    s, q = states(name, 400, 3, rng)
    nq = q.shape[1]
    ep, qd, jac = np.empty(4), np.empty(nq), np.empty((4 + nq, 4 + nq))
    e2, q2, j2 = np.empty(4), np.empty(nq), np.empty((4 + nq, 4 + nq))
    checked, cut = 0, 0
    for i in range(s.shape[0]):
        sig = np.array([s[i, 0], s[i, 1], 0.3 * s[i, 2], s[i, 2]])
        if not m.kernel(pk, sig, q[i].copy(), ep, qd, jac, True):
            continue
        fd = np.empty_like(jac)
        x0 = np.concatenate([sig, q[i]])
        for b in range(x0.size):
            h = 1e-6 * (np.abs(sig).max() if b < 4 else abs(x0[b]) + 1e-3)
            out = []
            for sign in (1.0, -1.0):
                x = x0.copy()
                x[b] += sign * h
                m.kernel(pk, x[:4].copy(), x[4:].copy(), e2, q2, j2, False)
                out.append(np.concatenate([e2, q2]))
            fd[:, b] = (out[0] - out[1]) / (2.0 * h)
        assert np.abs(fd - jac).max() <= 1e-6 * np.abs(jac).max(), i
        checked += 1
        cut += name == "perzyna_cam_clay" and \
            -(sig[:3].sum()) / 3 < m.Parameters(**prm).p_min_ratio * q[i, 0]
    assert checked > 100
    if name == "perzyna_cam_clay":
        assert cut > 5  # the tension cut-off branch is among them


def test_driven_source_holds_a_free_side_stress_and_matches_radau():
    """The taylor coupling's in-step source at a free-side particle, sigma_xx
    and sigma_xy held at zero: sigma' = D' (eps_dot - eps_vp) with D' the
    Schur complement, against Radau on that ODE.  Driving with the full
    elastic matrix instead drove the held components, which do not relax,
    so that F grew without bound and pc collapsed at the free corners: the
    taylor coupling stopped at step 900 of soil_half (exit 3)."""
    from tsph_core import fused
    from tsph_core.integrator import held_stiffness

    m = registry.load("perzyna_cam_clay")
    p = m.Parameters(**CC)
    D = elastic_matrix(p.E, p.nu, 2)
    Dh = held_stiffness(D, np.array([True, False, True]))
    rate = np.array([[0.2, -8.0, -10.6]])  # at the loaded free corner of soil_half
    start = np.array([[0.0, -4e5, 0.0]])
    q0 = np.array([[4e5, 0.0]])
    tau = 6e-5
    assert m.active(p, start, q0)[0]
    out = start + tau * rate @ Dh.T
    q = q0.copy()
    work, status = np.zeros(1), np.zeros(1, dtype=np.int64)
    fused._compiled_source()(pointwise.address(m.kernel), m.pack(p), np.ascontiguousarray(Dh[None]),
                             np.zeros(1, dtype=np.int64), D, np.linalg.inv(D), np.ones(1),
                             start, q, rate, tau, 1e-8, out, 0, work, status)
    assert status[0] == pointwise.OK

    def rhs(_, y):
        ep, qd = m.source(p, y[None, :3], y[None, 3:])
        return np.concatenate([Dh @ (rate[0] - ep[0]), qd[0]])

    exact = solve_ivp(rhs, (0.0, tau), np.concatenate([start[0], q0[0]]), method="Radau",
                      rtol=1e-12, atol=1e-9).y[:, -1]
    assert out[0, 0] == 0.0 and out[0, 2] == 0.0
    assert abs(out[0, 1] - exact[1]) < 1e-6 * abs(start[0, 1])
    assert q[0, 0] == pytest.approx(exact[3], rel=1e-6)
    assert abs(exact[1] - start[0, 1]) > 1e-2 * abs(start[0, 1])  # it does relax


@pytest.mark.parametrize("name, prm, sigma, q, tau", [
    ("perzyna_von_mises", {**VM, "N": 1.0}, (-4.5e8, 1e7, 5e7), (0.01,), 3e-6),
    ("perzyna_cam_clay", CC, (-4e5, -1e5, 1.5e5), (4e5, 0.0), 3e-5),
    # a state in tension, on the cut-off branch
    ("perzyna_cam_clay", CC, (8e4, -4e4, 9e4), (6e5, 0.0), 3e-5),
])
def test_relaxation_matches_radau(name, prm, sigma, q, tau):
    """ROS3P at rtol 1e-8 over one relaxation interval against Radau at 1e-12,
    on the local ODE sigma' = -D eps_vp, q' = q_dot built from the NumPy source."""
    m = registry.load(name)
    p = m.Parameters(**prm)
    D = elastic_matrix(p.E, p.nu, 2)
    y0 = np.concatenate([sigma, q]).astype(float)
    assert m.active(p, y0[None, :3], y0[None, 3:])[0]

    def rhs(_, y):
        ep, qd = m.source(p, y[None, :3], y[None, 3:])
        return np.concatenate([-(D @ ep[0]), qd[0]])

    exact = solve_ivp(rhs, (0.0, tau), y0, method="Radau", rtol=1e-12, atol=1e-9).y[:, -1]
    for rtol, bound in ((1e-4, 2e-3), (1e-8, 5e-6)):
        y = y0.copy()
        code, steps = pointwise.relax_point(m.kernel, m.pack(p), D, np.zeros(3), y, 3, len(q),
                                            tau, rtol, 1e-9 * np.abs(D).max())
        assert code == pointwise.OK and steps >= 1
        change = np.abs(exact[:3] - y0[:3]).max()
        assert change > 1e-3 * np.abs(y0[:3]).max()  # the interval does relax
        assert np.abs(y[:3] - exact[:3]).max() <= bound * change, (rtol, steps)
        # the per-step loop, which takes the kernel's address, not the kernel:
        # the same function, so the same steps bit for bit
        stress, state = y0[None, :3].copy(), y0[None, 3:].copy()
        work, status = np.zeros(1), np.zeros(1, dtype=np.int64)
        assert pointwise.relax(pointwise.address(m.kernel), m.pack(p),
                               np.ascontiguousarray(D[None]), np.zeros(1, dtype=np.int64),
                               np.linalg.inv(D), np.ones(1), stress, state, tau, rtol, work,
                               status) == 1
        assert status[0] == pointwise.OK
        np.testing.assert_array_equal(np.concatenate([stress[0], state[0]]), y)


def test_the_plane_stress_source_variant_is_the_general_one_bit_for_bit():
    """fused._compiled_source(3, 2), whose ROS3P has the sizes as constants,
    against the general variant on random Cam-Clay particles, most of them
    above yield, some held on a free side and some driven into the cut-off:
    the same stresses, states, dissipation and status to the last bit."""
    from tsph_core import fused
    from tsph_core.integrator import held_stiffness

    m = registry.load("perzyna_cam_clay")
    p = m.Parameters(**CC)
    D = elastic_matrix(p.E, p.nu, 2)
    rng = np.random.default_rng(3)
    n = 600
    start, q0 = states("perzyna_cam_clay", n, 3, rng)
    rate = rng.normal(0.0, 5.0, (n, 3))
    stiffs = np.ascontiguousarray(np.stack([D, held_stiffness(D, np.array([True, False, True]))]))
    stiff_id = rng.integers(0, 2, n).astype(np.int64)
    tau = 3e-5
    out0 = start + tau * rate @ D.T
    results = []
    general = fused._compiled_source()
    for source in (general, fused._compiled_source(3, 2)):
        out, q = out0.copy(), q0.copy()
        work, status = np.zeros(n), np.zeros(n, dtype=np.int64)
        count = source(pointwise.address(m.kernel), m.pack(p), stiffs, stiff_id, D,
                       np.linalg.inv(D), np.ones(n), start, q, rate, tau, pointwise.RTOL, out, 0,
                       work, status)
        results.append((count, out, q, work, status))
    # two ROS3P copies behind one compiled threaded loop, which calls them
    # through their addresses rather than compiling each into a loop of its own
    assert fused._compiled_source(3, 2) is not general
    assert fused._compiled_source(3, 2).func is general.func
    assert not np.array_equal(fused._compiled_source(3, 2).args[0], general.args[0])
    assert results[0][0] > n // 2  # most particles are integrated
    assert (results[0][4] == pointwise.OK).all()
    assert results[0][0] == results[1][0]
    for a, b in zip(results[0][1:], results[1][1:]):
        np.testing.assert_array_equal(a, b)


@numba.njit  # not cached: it links pointwise._lu, whose changes numba would not see
def _lu_solve(a, b):
    piv = np.empty(a.shape[0], dtype=np.int64)
    if not pointwise._lu(a, piv):
        return False
    pointwise._solve(a, piv, b)
    return True


def test_the_rosenbrock_lu_solves_and_refuses_singular_matrices():
    """pointwise._lu / _solve (the ROS3P stage solves) against numpy.linalg.solve,
    on matrices that need row swaps, and False for a zero or a NaN pivot."""
    rng = np.random.default_rng(7)
    for n in (1, 3, 5, 6):
        for _ in range(20):
            a = rng.normal(size=(n, n))
            a[0, 0] = 1e-3 * a[0, 0]  # the first pivot must come from another row
            b = rng.normal(size=n)
            x = b.copy()
            assert _lu_solve(a.copy(), x)
            np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not _lu_solve(singular, np.ones(2))
    assert not _lu_solve(np.array([[np.nan, 1.0], [1.0, 1.0]]), np.ones(2))


def _run(path, backend, end=None, threads=None, coupling="split", cfl=None, tangential=None,
         **edit):
    case = tsph.load_case(path)
    if cfl:
        case.time.cfl = cfl
    if tangential:
        case.numerics.tangential_gradient = tangential
    case.numerics.backend = backend
    case.numerics.source_coupling = coupling
    if threads:
        case.numerics.threads = threads
    if end:
        case.time.end = end
    for key, value in edit.items():
        setattr(case.geometry, key, value)
    sim = tsph.Simulation(case)
    sim.advance()
    return sim


@pytest.mark.parametrize("example, end", [
    ("soil_elastic.toml", 0.01), ("plane_wave.toml", None), ("bar_step.toml", None),
    ("bar_pulse.toml", None)])
def test_elastic_examples_agree_to_round_off(example, end):
    a = _run(ROOT / "examples" / example, "reference", end)
    b = _run(ROOT / "examples" / example, "compiled", end)
    for name in ("velocity", "stress"):
        x, y = getattr(a.real, name), getattr(b.real, name)
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max(), name
    for x, y in ((a.displacement, b.displacement), (a.strain, b.strain)):
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max()
    assert b.external_work == pytest.approx(a.external_work, rel=1e-12)


def test_viscoplastic_soil_closer_to_a_tight_reference_than_the_reference_defaults():
    """soil_half at 11 x 21 to 0.03 s (yielding from 0.017 s), the split
    coupling, at cfl 0.5 and the linear tangential fit, where it was
    measured.  The two backends differ by their source integration; against
    the reference backend run with tight source settings (substep limit 0.1,
    implicit rtol 1e-7) the compiled default is the more accurate.  At the
    defaults since 2026-12-25 it is not: 9.2e-3 against 7.3e-3 at cfl 0.75,
    and 6.0e-3 against 3.4e-3 at cfl 0.5 with the quadratic fit on the free
    side (the reference's error is the one that moves; docs/benchmarks.md,
    "The default Courant number")."""
    path = ROOT / "examples" / "soil_half.toml"
    coarse = dict(nx=11, ny=21)
    pinned = ["time.cfl=0.5", 'numerics.tangential_gradient="linear"']
    tight_case = tsph.load_case(path, overrides=pinned)
    tight_case.numerics.backend = "reference"
    tight_case.numerics.source_coupling = "split"  # as _run's
    # lambda h <= 0.1: 5.3e-5 of the peak stress from lambda h <= 0.05 here,
    # a hundredth of the differences compared below
    tight_case.numerics.source_substep_limit = 0.1
    tight_case.time.end = 0.03
    tight_case.geometry.nx, tight_case.geometry.ny = 11, 21
    old = source.IMPLICIT_RTOL
    source.IMPLICIT_RTOL = 1e-7
    try:
        tight = tsph.Simulation(tight_case)
        tight.advance()
    finally:
        source.IMPLICIT_RTOL = old
    assert tight.active_fraction > 0.2
    ref = _run(path, "reference", 0.03, cfl=0.5, tangential="linear", **coarse)
    comp = _run(path, "compiled", 0.03, cfl=0.5, tangential="linear", **coarse)
    scale = np.abs(tight.real.stress).max()
    e_ref = np.abs(ref.real.stress - tight.real.stress).max() / scale
    e_comp = np.abs(comp.real.stress - tight.real.stress).max() / scale
    # measured: 6.1e-3 against 8.3e-3 here; 5.3e-4 against 3.1e-3 at 21 x 41
    # to 0.02 s (docs/numerics.md)
    assert e_comp < e_ref, (e_comp, e_ref)
    assert comp.vp_dissipation == pytest.approx(tight.vp_dissipation, rel=2e-3)


@pytest.mark.parametrize("coupling", ["split", "taylor"])
def test_results_do_not_depend_on_the_thread_count(coupling):
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core: no second thread count to compare")  # pragma: no cover
    path = ROOT / "examples" / "soil_half.toml"
    runs = [_run(path, "compiled", 0.025, threads=t, coupling=coupling, nx=11, ny=21)
            for t in (1, 2, 2)]
    # above fused.SERIAL_BELOW: the threaded phases run
    assert runs[0].integrator.phases.elastic_step is fused.elastic_step
    assert runs[0].real.state[:, 1].max() > 0  # it yields
    for other in runs[1:]:
        for name in ("velocity", "stress", "state"):
            np.testing.assert_array_equal(getattr(runs[0].real, name), getattr(other.real, name))


@pytest.mark.parametrize("example, coupling, edit", [
    ("bar_viscoplastic.toml", "taylor", {"n": 101}),
    ("soil_half.toml", "taylor", {"nx": 7, "ny": 13}),
    ("soil_half.toml", "split", {"nx": 7, "ny": 13}),
    ("soil_elastic.toml", "auto", {"nx": 7, "ny": 13})])
def test_small_scenes_take_the_serial_phases_bit_for_bit(example, coupling, edit):
    """A scene below fused.SERIAL_BELOW operator entries runs the serial copies
    of the elastic phases (docs/benchmarks.md, "Small scenes"); the threaded
    ones give the same results to the last bit, history included."""
    path = ROOT / "examples" / example
    serial = _run(path, "compiled", 0.02, coupling=coupling, **edit)
    sc = serial.scene
    assert sc.rv.indices.size + sc.vr.indices.size < fused.SERIAL_BELOW
    assert serial.integrator.phases.elastic_step is fused.serial_phases().elastic_step
    case = serial.case.model_copy(deep=True)
    threaded = tsph.Simulation(case)
    threaded.integrator.phases = fused.parallel_phases()
    threaded.advance()
    if serial.model.has_source:
        k = [sv.name for sv in serial.model.state].index("ebar_vp")
        assert serial.real.state[:, k].max() > 0  # it yields
    for name in ("velocity", "stress", "state"):
        np.testing.assert_array_equal(getattr(serial.real, name), getattr(threaded.real, name))
    np.testing.assert_array_equal(serial.displacement, threaded.displacement)
    assert serial.spurious_energy() == threaded.spurious_energy()
    assert serial.filter_dissipation == threaded.filter_dissipation
    assert serial.external_work == threaded.external_work


def test_a_kernel_returning_nan_stops_the_run_with_exit_3(tmp_path, capsys):
    from test_io import _failed_run

    text = (ROOT / "examples" / "soil_half.toml").read_text()
    text = text.replace("nx = 21", "nx = 11").replace("ny = 41", "ny = 21")
    start = text.index("[material]")
    end = text.index("[", start + 1)
    text = (text[:start] + '[material]\nmodel = "unstable_model:KernelOnly"\ndensity = 2000.0\n'
            'E = 8.0e7\nnu = 0.3\nlimit = 2.0e5\n\n' + text[end:])
    text = text.replace('"ebar_vp", "pc"', '"ev"').replace('"ebar_vp"', '"ev"')
    step, _, particle, path, tree = _failed_run(
        tmp_path, capsys, text, r"stress_xx \(viscoplastic source gave a non-finite rate "
        r"\(model kernel_only\)\)")
    assert step > 1
    # the derived NumPy source agrees that this particle fails next
    sim = tsph.Simulation(tsph.load_case(path))
    sim.step(step - 1)
    p = -sim.real.stress[particle, :2].sum() / 3
    assert p > 0.5 * 2.0e5


def test_the_step_flushes_subnormal_values_and_keeps_nan():
    """Values ahead of a wave decay into the subnormal range, where the step
    runs at half its speed (fused.FLUSH_BELOW); the step sets magnitudes
    below 1e-250 to zero, and a NaN still stops the run."""
    from tsph_core import fused

    sim = tsph.Simulation(elastic_case(2, boundary_set("free", 2), n=13))
    r = sim.real
    rng = np.random.default_rng(3)
    for f in (r.velocity, r.stress, sim.displacement, sim.strain):
        f[:] = rng.standard_normal(f.shape) * 1e-300  # below the threshold, some subnormal
    r.velocity[40, 0] = 1e-3  # one value of physical size
    sim.step(1)
    fields = (r.velocity, r.stress, sim.displacement, sim.strain)
    assert all(((f == 0) | (np.abs(f) >= fused.FLUSH_BELOW)).all() for f in fields)
    assert np.abs(r.velocity).max() > 1e-4  # the real signal is untouched
    r.velocity[7, 1] = np.nan
    with pytest.raises(tsph.NumericalFailure, match="velocity"):
        sim.step(1)


def test_the_closed_predictor_acts_next_to_traction_sides_only():
    """``[numerics] predictor = "closed"`` (tsph_core.boundary.predictor_cells):
    the virtual particles whose step-1 support holds a particle of a side with
    a prescribed traction, and no others; none in a box with every side fixed,
    where the step is the seed's to the last bit."""
    from setups import boundary_set, elastic_case
    from tsph_core.boundary import predictor_cells

    sim = tsph.Simulation(tsph.load_case(ROOT / "examples" / "soil_elastic.toml"))
    cells = predictor_cells(sim.scene, sim.boundary)
    xv = sim.scene.virtual.x
    d = sim.scene.spacing
    # free right side x = 0.5 and symmetry left side x = 0 (shear traction):
    # the two cell columns next to each, support 2h = 2 spacings
    near = (xv[:, 0] < 2 * d) | (xv[:, 0] > 0.5 - 2 * d)
    assert set(cells) == set(np.flatnonzero(near))
    runs = []
    for predictor in ("closed", "seed"):
        case = elastic_case(2, boundary_set("fixed", 2), n=9, predictor=predictor)
        s = tsph.Simulation(case)
        rng = np.random.default_rng(3)
        s.real.velocity[:] = rng.normal(size=s.real.velocity.shape)
        s.step(20)
        runs.append(s.real.velocity.copy())
    assert predictor_cells(s.scene, s.boundary).size == 0
    assert np.array_equal(runs[0], runs[1])


def test_the_backends_agree_in_uniaxial_strain():
    """A 1D bar in uniaxial strain (stress xx and the lateral l), ramped at
    the left end and free at the right, where the closed predictor acts:
    the reference backend (whose stress divergence once read the lateral
    stress as a 2D component and failed) agrees with the compiled one."""
    def case(backend):
        return tsph.Case(
            geometry={"kind": "bar", "length": 1.0, "n": 41, "hypothesis": "uniaxial_strain"},
            material={"model": "linear_elastic", "density": 1.0, "E": 1.0, "nu": 0.3},
            time={"end": 0.5},
            boundary=[{"side": "left", "velocity": {"x": {"kind": "ramp", "value": 1.0,
                                                           "t0": 0.05}}}],
            numerics={"backend": backend})

    runs = [tsph.Simulation(case(b)) for b in ("reference", "compiled")]
    for s in runs:
        s.step(s.n_steps)
    a, b = runs
    assert a.real.stress.shape[1] == 2 and b.predictor == "closed"
    for name in ("velocity", "stress"):
        x, y = getattr(a.real, name), getattr(b.real, name)
        assert np.abs(x).max() > 0.1
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max(), name
