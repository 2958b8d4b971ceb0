"""The hourglass-strain control (tsph_core/hourglass.py, ``[numerics]
hourglass_strain``): its cell filter, its compiled phase against the NumPy
formula, its stability, and what it does to a boundary odd-even pattern.

Its accuracy against the independent finite-element oracle is in
tests/test_fe_comparison.py; docs/numerics.md has the measurements.
"""
import warnings

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import fused, hourglass, scene
from tsph_core.integrator import strain_rate
from tsph_core.stability import step_matrix

from setups import BOUNDARY_SETS, boundary_set, elastic_case
from zigzag import free_column_pattern

KAPPA = 0.3
#: one worker runs this file, so that one process compiles the control's
#: phases and their serial copies (pyproject.toml's --dist loadgroup)
pytestmark = pytest.mark.xdist_group("hourglass_strain")


def _lattice(nx=11, ny=21):
    return scene.rectangle(0.05 * (nx - 1), 0.05 * (ny - 1), nx, ny, 1.0)


def test_the_cell_filter_vanishes_on_quadratics_at_every_particle():
    """Boundary rows and corners included, where the shipped filter's
    ``(I - P)^2`` does not vanish (tests/test_operators.py)."""
    sc = _lattice()
    m = hourglass.cell_filter(sc)
    x, y = sc.real.x.T
    rng = np.random.default_rng(4)
    for _ in range(3):
        c = rng.normal(size=6)
        f = c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
        assert np.abs(m @ f).max() < 1e-12 * np.abs(f).max()
    # not trivially zero: a quartic with a cross term is seen, at O(d^4) (a
    # function of x alone, or y alone, has no cell hourglass coefficient)
    f = (x / x.max()) ** 3 * y / y.max()
    assert np.abs(m @ f).max() > 1e-5


def test_the_cell_filter_keeps_the_checkerboard_and_has_a_spectrum_in_0_1():
    """The checkerboard is an eigenvector with eigenvalue 1 (damped by 1 - eps
    a step, as by the shipped filter); every eigenvalue is real, in [0, 1],
    so the filter never amplifies."""
    nx, ny = 11, 21
    sc = _lattice(nx, ny)
    m = hourglass.cell_filter(sc)
    i, j = np.tile(np.arange(nx), ny), np.repeat(np.arange(ny), nx)
    board = (-1.0) ** (i + j)
    assert np.abs(m @ board - board).max() < 1e-12
    lam = np.linalg.eigvals(m.toarray())
    assert np.abs(lam.imag).max() < 1e-10
    assert lam.real.min() > -1e-12 and lam.real.max() < 1 + 1e-12


def test_the_cell_filter_refuses_a_scene_that_is_not_a_lattice_of_cells():
    import dataclasses

    sc = _lattice(5, 5)
    jittered = sc.real.x.copy()
    jittered[7] += 0.1 * sc.spacing
    bad = dataclasses.replace(sc, real=dataclasses.replace(sc.real, x=jittered))
    for build in (hourglass.cell_filter, hourglass.cell_topology):
        with pytest.raises(ValueError, match="square lattice"):
            build(bad)
    # a virtual particle missing one of its four real corners
    sc = _lattice(5, 5)
    holed = dataclasses.replace(sc, real=dataclasses.replace(sc.real, x=sc.real.x[1:]))
    for build in (hourglass.cell_filter, hourglass.cell_topology):
        with pytest.raises(ValueError, match="virtual particle 0 .* not the centre"):
            build(holed)


@pytest.mark.parametrize("nx, ny, ns", [(9, 13, 3), (21, 41, 4), (3, 3, 3), (3, 7, 4)])
def test_the_compiled_cell_filter_is_the_matrix(nx, ny, ns):
    """:func:`tsph_core.fused.cell_correction`, without a matrix, against
    ``eps M sigma`` with :func:`tsph_core.hourglass.cell_filter`'s matrix,
    on random fields (four cells, a strip two cells wide, and larger)."""
    sc = _lattice(nx, ny)
    rng = np.random.default_rng(nx + ny + ns)
    u = rng.normal(size=(sc.real.n, 2 + ns))
    want = 0.3 * (hourglass.cell_filter(sc) @ u[:, 2:])
    out = np.zeros((sc.real.n, ns))
    g, h = np.zeros((sc.virtual.n, ns)), np.zeros((sc.virtual.n, ns))
    fused.cell_correction(*hourglass.cell_topology(sc), 0.3, u, 2, g, h, out)
    assert np.abs(out - want).max() <= 1e-14 * np.abs(want).max()


@pytest.mark.parametrize("ns", [3, 4])
@pytest.mark.parametrize("gated", [False, True])
def test_the_compiled_phase_is_the_numpy_formula(ns, gated):
    """:func:`tsph_core.fused.strain_control` against
    :func:`tsph_core.hourglass.strain_stress` with the operators of
    :mod:`tsph_core.operators` (plane stress and plane strain, with and
    without the yield gate), on random fields."""
    sc = _lattice(9, 13)
    nr, nv = sc.real.n, sc.virtual.n
    rng = np.random.default_rng(ns + 2 * gated)
    u, eps = rng.normal(size=(nr, 2)), rng.normal(size=(nr, ns))
    if ns == 4:
        eps[:, 3] = 0.0  # plane strain: eps_zz = 0
    rate = rng.normal(size=(nv, ns))
    if ns == 4:
        rate[:, 3] = 0.0
    yielding = (rng.random(nr) < 0.3).astype(float) if gated else np.zeros(0)
    d = rng.normal(size=(ns, ns))
    d = d @ d.T
    tau = 0.37
    e = strain_rate(sc.rv.gradient(u), ns) - sc.rv.interpolate(eps)
    gate = (np.clip(1 - sc.rv.interpolate(yielding[:, None])[:, 0], 0, 1) if gated else None)
    want = hourglass.strain_stress(KAPPA, d, e, rate, sc.rv.interpolate(sc.vr.interpolate(rate)),
                                   tau, gate)
    if gated:  # the gate does act on this data
        assert 0 < np.count_nonzero(gate < 1) < nv
    uh = rng.normal(size=(nv, 2 + ns))
    start = uh.copy()
    rv, vr = sc.rv, sc.vr
    fused.strain_control(rv.indptr, rv.indices, rv.interp, rv.grad, vr.indptr, vr.indices,
                         vr.interp, d, KAPPA, tau, u, eps, rate, yielding,
                         np.zeros((nr, ns)), uh)
    assert np.array_equal(uh[:, :2], start[:, :2])
    got = uh[:, 2:] - start[:, 2:]
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()


@pytest.mark.parametrize("example, end, gate", [("soil_elastic.toml", 0.05, False),
                                                 ("soil_half.toml", 0.022, True)])
def test_the_shipped_control_is_the_studied_variant(example, end, gate):
    """The control as tsph_core ships it, on the reference backend, against
    the subclass of benchmarks/hourglass_strain.py that measured it (its
    ``CELL`` variant; gated for the viscoplastic soil, which yields from
    0.017 s, 82 % of it by 0.022 s): the docs' measurements are the shipped
    control's."""
    import hourglass_strain as study

    over = ["geometry.nx=11", "geometry.ny=21", f"time.end={end}",
            "numerics.backend='reference'", "numerics.source_coupling='taylor'"]
    shipped = tsph.Simulation(tsph.load_case(f"examples/{example}", overrides=[
        *over, f"numerics.hourglass_strain={KAPPA}"]))
    shipped.advance()
    _, kappa, mode, beta = study.CELL
    assert kappa == KAPPA and beta == hourglass.STRAIN_VISCOSITY
    variant = study._simulation(tsph.load_case(f"examples/{example}", overrides=over),
                                kappa, mode, beta, gate)
    with study.stress_filter(mode, variant):
        variant.step(shipped.step_count)
    if gate:
        assert shipped.active_fraction > 0.5  # the gate has something to do
    for x, y in ((shipped.real.stress, variant.real.stress),
                 (shipped.displacement, variant.displacement)):
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max()


@pytest.mark.parametrize("example, end, edits", [
    ("soil_elastic.toml", 0.05, []),
    ("soil_elastic.toml", 0.05, ["geometry.hypothesis='plane_strain'"]),
    ("soil_elastic.toml", 0.03, ["numerics.filter_strength=0"]),
])
def test_the_backends_agree_to_round_off_with_the_control(example, end, edits):
    """The filter off (forced: the control grows without it, slowly) runs the
    phases without the cell filter's correction."""
    from tsph_core.case import StabilityWarning

    runs = []
    for backend in ("reference", "compiled"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", StabilityWarning)
            case = tsph.load_case(f"examples/{example}", force=True, overrides=[
                "geometry.nx=11", "geometry.ny=21", f"time.end={end}",
                f"numerics.hourglass_strain={KAPPA}", f"numerics.backend='{backend}'", *edits])
        sim = tsph.Simulation(case)
        sim.advance()
        runs.append(sim)
    a, b = runs
    for x, y in ((a.real.velocity, b.real.velocity), (a.real.stress, b.real.stress),
                 (a.displacement, b.displacement), (a.strain, b.strain)):
        assert np.abs(x - y).max() <= 1e-12 * np.abs(x).max()
    assert b.filter_dissipation == pytest.approx(a.filter_dissipation, rel=1e-10)
    # and the control does change the run: not a no-op on either backend
    case = tsph.load_case(f"examples/{example}", overrides=[
        "geometry.nx=11", "geometry.ny=21", f"time.end={end}", "numerics.hourglass_strain=0",
        *edits])
    off = tsph.Simulation(case)
    off.advance()
    assert np.abs(off.displacement - b.displacement).max() > 1e-3 * np.abs(b.displacement).max()


@pytest.mark.parametrize("hypothesis", ["plane_stress", "plane_strain"])
@pytest.mark.parametrize("bset", list(BOUNDARY_SETS))
def test_spectral_radius_with_the_control(bset, hypothesis):
    """The one-step map over (velocity, stress, displacement, strain) on 9 x 9
    at cfl 0.1, 0.5 and 0.9: the 2D elastic defaults' stability, since
    "auto" runs the control on a held body (tests/test_stability.py has the
    scheme without it on 13 x 13).  The growth a defect gives is far above the
    bound: without the viscosity (beta = 0) the free set grows by 2.8e-4 a
    step at cfl 0.1, and the cell filter without the control's stress by
    up to 4e-5 in the symmetry set (benchmarks/hourglass_strain.py); the
    rigid translations' Jordan blocks give 1 + O(1e-7)."""
    for cfl in (0.1, 0.5, 0.9):
        case = elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl, hypothesis=hypothesis,
                            hourglass_strain=KAPPA)
        sim = tsph.Simulation(case)
        radius = np.abs(np.linalg.eigvals(step_matrix(sim))).max()
        assert radius <= 1 + 2e-6, (cfl, radius)


def test_an_injected_boundary_odd_even_pattern_is_held_and_damped():
    """Without the control the pattern keeps the displacement its velocity
    gave it.  With it the pattern is restored and its energy damped: the
    late amplitude is a small fraction of the uncontrolled one, and the
    kinetic and strain energy fall."""
    free, _ = free_column_pattern("hourglass_strain", 0.0)
    held, left = free_column_pattern("hourglass_strain", KAPPA)
    late = slice(len(free) // 2, None)
    assert free[late].min() > 0.5 * free.max()          # not restored
    assert held[late].max() < 0.1 * free[late].min()    # restored
    assert left < 0.2, left  # damped, not only stiffened


def test_auto_runs_the_control_for_an_elastic_lattice_where_it_was_measured():
    """``hourglass_strain = "auto"`` (the default): 0.3 for a model without a
    source term on a 2D lattice inside the control's measured limits, the
    Courant number included (at 1.1 it grows by 0.24-0.33 a step on 9 x 9,
    docs/stability.md), on a body held in x and y (a floating one drifts:
    docs/numerics.md), 0 elsewhere, and never an error; an explicit value is
    used as given."""
    from tsph_core.case import StabilityWarning

    def kappa(example, *edits):
        return tsph.load_case(f"examples/{example}", overrides=list(edits)).strain_kappa

    assert tsph.load_case("examples/soil_elastic.toml").numerics.hourglass_strain == "auto"
    assert kappa("soil_elastic.toml") == 0.3
    assert kappa("soil_elastic.toml", "geometry.hypothesis='plane_strain'") == 0.3
    assert kappa("soil_half.toml") == 0.0        # a source term: the yield moves
    assert kappa("bar_pulse.toml") == 0.0        # 1D
    for edit in ("numerics.h_factor=0.9", "numerics.free_side='follow'"):
        assert kappa("soil_elastic.toml", edit) == 0.0, edit
    assert kappa("soil_elastic.toml", "geometry.hypothesis='plane_strain'",
                 "material.nu=0.47") == 0.0      # D_xy / D_xx = 0.887 > 0.852
    # below filter_strength 0.08, the filter off included, on a held body up
    # to D_xy / D_xx = 0.786 (plane strain nu 0.44), not to 0.852
    strain = ("geometry.hypothesis='plane_strain'",)
    for f in (0.0, 0.05):
        assert kappa("soil_elastic.toml", f"numerics.filter_strength={f}") == 0.3, f
        assert kappa("soil_elastic.toml", *strain, "material.nu=0.44",
                     f"numerics.filter_strength={f}") == 0.3, f
        assert kappa("soil_elastic.toml", *strain, "material.nu=0.46",
                     f"numerics.filter_strength={f}") == 0.0, f
    assert kappa("soil_elastic.toml", *strain, "material.nu=0.46") == 0.3
    assert kappa("soil_elastic.toml", "numerics.hourglass=0.5",
                 "numerics.predictor='seed'") == 0.0
    assert kappa("soil_elastic.toml", "numerics.hourglass_strain=0") == 0.0
    with warnings.catch_warnings():  # forced past the measured Courant numbers
        warnings.simplefilter("ignore", StabilityWarning)
        fast = tsph.load_case("examples/soil_elastic.toml", force=True,
                              overrides=["time.cfl=1.1"])
    assert fast.strain_kappa == 0.0
    # a floating body (every side free) or one held in x only: off
    for bset, on in (("free", 0.0), ("fixed", 0.3), ("symmetry", 0.3), ("base_top", 0.3)):
        assert elastic_case(2, boundary_set(bset, 2)).strain_kappa == on, bset
    held_x = tsph.load_case("examples/soil_elastic.toml", overrides=[
        "boundary[0].velocity={x=0.0}", "boundary[2].velocity={x=0.0}"])
    assert held_x.strain_kappa == 0.0
    # asked for on such a body, it runs, with a warning
    floating = dict(geometry={"kind": "rectangle", "width": 1.0, "height": 1.0, "nx": 9,
                              "ny": 9},
                    material={"model": "linear_elastic", "density": 1.0, "E": 1.0, "nu": 0.3},
                    time={"end": 1.0})
    assert tsph.Case(**floating).strain_kappa == 0.0
    with pytest.warns(StabilityWarning, match="floating body drifts"):
        asked = tsph.Case(**floating, numerics={"hourglass_strain": KAPPA})
    assert asked.strain_kappa == KAPPA
    assert kappa("soil_half.toml", "numerics.hourglass_strain=0.3") == 0.3
    sim = tsph.Simulation(tsph.load_case("examples/soil_elastic.toml", overrides=[
        "geometry.nx=11", "geometry.ny=21"]))
    assert sim.hourglass_strain == 0.3 and sim.integrator._strain_kappa == 0.3


def test_the_case_file_refuses_the_control_where_it_is_not_measured():
    def load(*edits):
        return tsph.load_case("examples/soil_elastic.toml",
                              overrides=[f"numerics.hourglass_strain={KAPPA}", *edits])

    load()  # accepted as it is
    with pytest.raises(ValueError, match="hourglass_strain.*not both"):
        load("numerics.hourglass=0.5", "numerics.predictor='seed'")
    with pytest.raises(ValueError, match="free_side = 'momentum'"):
        load("numerics.free_side='follow'")
    with pytest.raises(ValueError, match="less than or equal to 0.3"):
        tsph.load_case("examples/soil_elastic.toml", overrides=["numerics.hourglass_strain=0.5"])
    with pytest.raises(ValueError, match="2D lattices"):
        tsph.load_case("examples/bar_pulse.toml", overrides=[
            f"numerics.hourglass_strain={KAPPA}"])
    with pytest.raises(ValueError, match="h_factor 1 only"):
        load("numerics.h_factor=0.9")
    # below filter_strength 0.08: on a held body up to plane strain nu 0.44
    load("numerics.filter_strength=0.05")
    load("numerics.filter_strength=0", "geometry.hypothesis='plane_strain'", "material.nu=0.44")
    with pytest.raises(ValueError, match="below filter_strength 0.08"):
        load("numerics.filter_strength=0", "geometry.hypothesis='plane_strain'", "material.nu=0.46")
    with pytest.raises(ValueError, match="below filter_strength 0.08.*floating body"):
        tsph.Case(geometry={"kind": "rectangle", "width": 1.0, "height": 1.0, "nx": 9, "ny": 9},
                  material={"model": "linear_elastic", "density": 1.0, "E": 1.0, "nu": 0.3},
                  time={"end": 1.0},
                  numerics={"hourglass_strain": KAPPA, "filter_strength": 0.05})


def test_the_control_is_refused_and_grows_above_its_poisson_ratio_limit(monkeypatch):
    """Plane strain nu = 0.46 (D_xy / D_xx = 0.852) is accepted and stable;
    0.47 is refused.  With the limit lifted, 0.48 grows: by more than 1e-4
    a step in the free set at cfl 0.5 (measured 2.0e-3)."""
    from tsph_core import case as case_module

    def free(nu):
        return elastic_case(2, boundary_set("free", 2), n=9, cfl=0.5, hypothesis="plane_strain",
                            nu=nu, hourglass_strain=KAPPA)

    sim = tsph.Simulation(free(0.46))
    assert np.abs(np.linalg.eigvals(step_matrix(sim))).max() <= 1 + 2e-6
    with pytest.raises(ValueError, match="grows for D_xy / D_xx = 0.887"):
        free(0.47)
    monkeypatch.setattr(case_module, "STRAIN_RATIO_MAX", 1.0)
    sim = tsph.Simulation(free(0.48))
    assert np.abs(np.linalg.eigvals(step_matrix(sim))).max() > 1 + 1e-4


def test_with_the_quadratic_fit_the_control_has_a_lower_poisson_ratio_limit(monkeypatch):
    """With ``tangential_gradient = "quadratic"`` plane strain nu = 0.44
    (D_xy / D_xx = 0.786) is accepted and stable, 0.45 refused (and "auto"
    leaves the control off there); with the limit lifted 0.46 grows (measured
    9.0e-4 a step in the free set at cfl 0.5; stable with the linear fit)."""
    from tsph_core import case as case_module

    def free(nu, **kw):
        return elastic_case(2, boundary_set("free", 2), n=9, cfl=0.5, hypothesis="plane_strain",
                            nu=nu, tangential_gradient="quadratic", **kw)

    sim = tsph.Simulation(free(0.44, hourglass_strain=KAPPA))
    assert np.abs(np.linalg.eigvals(step_matrix(sim))).max() <= 1 + 2e-6
    with pytest.raises(ValueError, match="'quadratic' the control grows for D_xy / D_xx = 0.818"):
        free(0.45, hourglass_strain=KAPPA)
    held = elastic_case(2, boundary_set("fixed", 2), n=9, hypothesis="plane_strain", nu=0.45,
                        tangential_gradient="quadratic")
    assert held.strain_kappa == 0.0
    monkeypatch.setattr(case_module, "STRAIN_QUADRATIC_RATIO_MAX", 1.0)
    sim = tsph.Simulation(free(0.46, hourglass_strain=KAPPA))
    assert np.abs(np.linalg.eigvals(step_matrix(sim))).max() > 1 + 1e-4


@pytest.mark.parametrize("filter_strength, fit, growth", [
    (0.1, "linear", None), (0.0, "linear", 1e-4), (0.1, "auto", None), (0.02, "auto", 5e-5)])
def test_without_the_filter_the_control_grows_on_a_floating_body(filter_strength, fit, growth):
    """Why the case file asks for filter_strength >= 0.08 on a floating body:
    on the free 9 x 9 square at cfl 0.1 the one-step map with the filter
    off grows by 1.7e-4 a step, and at 0.02 by 1.0e-4 ("auto" takes the
    linear fit below 0.08); with the default filter it stays at 1 + 9e-8."""
    from tsph_core.case import StabilityWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        case = elastic_case(2, boundary_set("free", 2), n=9, cfl=0.1, force=True,
                            hourglass_strain=KAPPA, filter_strength=filter_strength,
                            tangential_gradient=fit)
    radius = np.abs(np.linalg.eigvals(step_matrix(tsph.Simulation(case)))).max()
    assert (radius > 1 + growth) if growth else (radius < 1 + 1e-6), radius


@pytest.mark.parametrize("bset, hypothesis, cfl", [
    ("symmetry", "plane_stress", 0.9), ("symmetry", "plane_strain", 0.9),
    ("base_top", "plane_stress", 0.9), ("fixed", "plane_strain", 0.5)])
def test_without_the_filter_the_control_holds_a_held_body(bset, hypothesis, cfl):
    """With the filter off, "auto" runs the control on a held body (with the
    linear tangential fit), whose one-step map stays at 1 + 1.4e-7 or less
    (9 x 9, nu 0.3, the three held sets, cfl 0.1-0.9; docs/stability.md,
    "Without the filter"), where the scheme without the control grows in
    the symmetry set: by 6.0e-6 a step in plane stress and 5.5e-5 in plane
    strain at cfl 0.9."""
    def radius(**numerics):
        case = elastic_case(2, boundary_set(bset, 2), n=9, cfl=cfl, hypothesis=hypothesis,
                            filter_strength=0.0, **numerics)
        sim = tsph.Simulation(case)
        return sim, np.abs(np.linalg.eigvals(step_matrix(sim))).max()

    sim, controlled = radius()
    assert sim.hourglass_strain == KAPPA and sim.tangential_fit == "linear"
    assert controlled < 1 + 1e-6
    if bset == "symmetry":
        assert radius(hourglass_strain=0.0)[1] > 1 + 5e-6


def test_below_h_factor_1_the_control_grows():
    """Why the case file refuses the control at h_factor < 1: forced, the
    one-step map at h_factor 0.9, cfl 0.7 grows by more than 1e-2 a step
    (measured 0.13 fixed, 0.20 symmetry), where at h_factor 1 it is at
    round-off (the spectral-radius test above)."""
    from tsph_core.case import StabilityWarning

    with pytest.warns(StabilityWarning, match="h_factor 1 only"):
        case = tsph.Case.model_validate(
            elastic_case(2, boundary_set("fixed", 2), n=9, cfl=0.7).model_dump(by_alias=True)
            | {"numerics": {"hourglass_strain": KAPPA, "h_factor": 0.9}},
            context={"force": True})
    sim = tsph.Simulation(case)
    assert np.abs(np.linalg.eigvals(step_matrix(sim))).max() > 1.01


def test_the_soil_sample_with_the_control_forms_its_bands_and_balances():
    """The seed's soil_half (gamma = 20, 21 x 41, 0.1 s) with the control: the
    yield gate leaves the bands free to form, at the 45 deg of the FE
    reference (issue 9), and the energy balances within 5 % (acceptance 7).
    Measured: 46.9 / 45.0 deg, balance 0.988 (0.962 without the control)."""
    from tsph_core.bands import find_bands

    sim = tsph.Simulation(tsph.load_case("examples/soil_half.toml", overrides=[
        f"numerics.hourglass_strain={KAPPA}"]))
    sim.advance()
    assert abs(sim.balance() - 1) < 0.05
    names = [sv.name for sv in sim.model.state]
    x, y = sim.real.x.T
    found = find_bands(x, y, sim.real.state[:, names.index("ebar_vp")])
    assert len(found) == 2
    for band in found:
        assert abs(band.inclination_deg - 45.0) < 3.0, band


@pytest.mark.parametrize("coupling", ["split", "taylor"])
def test_the_compiled_gate_is_the_models_yield_check_at_the_step_start(coupling):
    """The compiled backend's gate (``_yielding``, from the kernel's check) is
    the model's own ``active`` at t^n, before the split coupling's first
    relaxation, as the reference backend takes it."""
    from tsph_core import source

    sim = tsph.Simulation(tsph.load_case("examples/soil_half.toml", overrides=[
        "geometry.nx=11", "geometry.ny=21", f"numerics.source_coupling='{coupling}'",
        f"numerics.hourglass_strain={KAPPA}"]))
    sim.step(int(0.025 / sim.dt))
    stress, state = sim.real.stress.copy(), sim.real.state.copy()
    want = source.active(sim.model, sim.parameters, stress, state)
    assert 0 < want.sum() < want.size  # some yield, some do not
    sim.step(1)
    assert np.array_equal(sim.integrator._yielding, want.astype(float))
