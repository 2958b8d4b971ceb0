"""[models] acceptance 5 and 6 on the seed's soil sample (Cam-Clay, half sample)."""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import source
from tsph_core.bands import find_bands

ROOT = Path(__file__).parents[1]
#: one worker runs this file, so that its module fixtures are computed once
#: (pyproject.toml's --dist loadgroup)
pytestmark = pytest.mark.xdist_group("soil_viscoplastic")


@pytest.fixture(scope="module")
def half_sample(tmp_path_factory):
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    assert case.time.cfl == tsph.Case.model_fields["time"].annotation.model_fields["cfl"].default
    out = tmp_path_factory.mktemp("soil") / "soil_half.nc"
    sim = tsph.Simulation(case)
    tree = sim.run(out)
    return sim, tree


def test_runs_at_the_default_wave_cfl_without_blow_up(half_sample):
    sim, tree = half_sample
    assert tree.attrs["status"] == "completed"
    assert sim.time == pytest.approx(0.1)
    # the seed's parameters are stiff at this step: an explicit source update
    # (stable for lambda dt < 2) would not be
    lam = source.stiffness(sim.model, sim.parameters, sim.elastic, sim.real.stress, sim.real.state)
    assert lam.max() * sim.dt > 2.0


def test_energy_balance(half_sample):
    """[models] acceptance 5: (kinetic + strain + viscoplastic dissipation +
    the filter's dissipation) is within 5 % of the work (boundary tractions
    and velocity constraints) at 0.1 s, each computed independently
    (quadratures over the real particles, the sum of the source updates'
    work and of the filter's, the boundary power integrated in time):
    Simulation.balance.  Without the filter's share the ratio is lower by
    it: measured 0.923 against 0.963 with the default (taylor) coupling,
    0.954 against 0.974 with split (docs/numerics.md)."""
    _, tree = half_sample
    h = tree["history"].ds
    stored = h.kinetic_energy + h.strain_energy + h.vp_dissipation
    balance = (stored + h.filter_dissipation) / (h.external_work + h.constraint_work)
    assert 0.95 <= float(balance[-1]) <= 1.0
    assert float((stored / h.external_work)[-1]) > 0.9  # the physical ratio
    # the balance is not closed by dissipation alone: most of the work is
    # dissipated, and every source update removes energy
    assert float(h.vp_dissipation[-1]) > 0.5 * float(h.external_work[-1])
    assert np.all(np.diff(h.vp_dissipation.values) >= 0)


def test_history_reports_the_active_fraction(half_sample):
    _, tree = half_sample
    h = tree["history"].ds
    a = h.active_fraction.values
    assert a[0] == 0.0 and np.all((a >= 0) & (a <= 1)) and a.max() > 0.1
    # yielding starts near t = 0.017 s (numerics notes): nothing active before 0.01 s
    assert np.all(a[h.time.values < 0.01] == 0.0)
    assert h.max_ebar_vp.values[-1] > 0.3


# --- [paper]: the seed's shear bands ------------------------------------------

def test_half_sample_forms_two_bands_meeting_the_axis_at_mid_height(half_sample):
    _, tree = half_sample
    f = tree["fields"].ds.isel(time=-1)
    bands = find_bands(f.x.values, f.y.values, f.ebar_vp.values)
    assert len(bands) == 2
    low, high = sorted(bands, key=lambda b: b.start_y)
    # one from the bottom-right corner region, one from the top-right one
    assert low.start_x > 0.4 and low.start_y < 0.1
    assert high.start_x > 0.4 and high.start_y > 0.9
    for b in bands:
        assert b.end_x < 0.1               # they run to the symmetry axis ...
        assert 0.35 <= b.end_y <= 0.65     # ... and meet it near mid-height
        assert 35.0 <= b.inclination_deg <= 60.0
    # mirrored across the axis they form an X: the two meet each other
    assert abs(low.end_y - high.end_y) < 0.15


def test_full_sample_forms_four_symmetric_bands_from_the_corners():
    """The full sample, reduced to 21 x 41 (spacing 0.05 m) to keep the suite fast."""
    case = tsph.load_case(ROOT / "examples" / "soil_full.toml")
    case.geometry.nx, case.geometry.ny = 21, 41
    sim = tsph.Simulation(case)
    sim.advance()
    x, y = sim.real.x.T
    e = sim.real.state[:, [sv.name for sv in sim.model.state].index("ebar_vp")]
    grid = e.reshape(41, 21)
    assert np.abs(grid - grid[:, ::-1]).max() <= 1e-6 * e.max()
    bands = find_bands(x, y, e)
    assert len(bands) == 4
    bottom = sorted([b for b in bands if b.start_y < 0.5], key=lambda b: b.start_x)
    top = sorted([b for b in bands if b.start_y > 1.5], key=lambda b: b.start_x)
    assert len(bottom) == 2 and len(top) == 2
    h = sim.scene.spacing
    for left, right in (bottom, top):
        assert left.start_x < 0.15 and right.start_x > 0.85
        assert abs(left.start_x - (1.0 - right.start_x)) <= h
        assert abs(left.start_y - right.start_y) <= h
        assert abs(left.inclination_deg - right.inclination_deg) < 1.0


@pytest.mark.stress
def test_full_sample_at_full_resolution(tmp_path):
    """The main job itself (41 x 81); the default suite runs it at 21 x 41."""
    case = tsph.load_case(ROOT / "examples" / "soil_full.toml")
    sim = tsph.Simulation(case)
    tree = sim.run(tmp_path / "full.nc")
    h = tree["history"].ds
    stored = h.kinetic_energy + h.strain_energy + h.vp_dissipation + h.filter_dissipation
    assert float((stored / (h.external_work + h.constraint_work))[-1]) > 0.95
    f = tree["fields"].ds.isel(time=-1)
    assert len(find_bands(f.x.values, f.y.values, f.ebar_vp.values)) == 4


# --- nonlinear stability beyond the seed's parameters --------------------------

def _soil_variant(nx, gamma, n_exp, cfl):
    data = tsph.load_case(ROOT / "examples" / "soil_half.toml").model_dump(by_alias=True)
    data["material"].update(gamma=gamma, N=n_exp)
    data["time"].update(cfl=cfl)
    data["geometry"].update(nx=nx, ny=2 * nx - 1)
    return tsph.Simulation(tsph.Case.model_validate(data))


def _check_stable_and_balanced(sim, target=0.95):
    dissipated = []
    sim.advance(callback=lambda s: dissipated.append(s.vp_dissipation))
    e = sim.energy()
    # Simulation.balance, from its parts
    balance = ((e["kinetic"] + e["strain"] + sim.vp_dissipation + sim.filter_dissipation)
               / (e["external_work"] + sim.constraint_work))
    assert sim.time == pytest.approx(0.1)
    assert target <= balance <= 1.0, balance
    assert np.all(np.diff(dissipated) >= 0)
    assert sim.real.state[:, -1].max() > 0.3  # bands formed


def test_stable_at_the_largest_cfl_coarse():
    """Reduced form of the stress test below: 11 x 21 at cfl 0.9."""
    _check_stable_and_balanced(_soil_variant(11, 20.0, 1.0, 0.9))


@pytest.mark.stress
@pytest.mark.parametrize("nx,gamma,n_exp,cfl,target", [
    (21, 1e3, 1.0, 0.5, 0.95),   # 50 x the seed's fluidity: backward Euler in the bands
    (21, 20.0, 2.0, 0.5, 0.95),  # Perzyna exponent N = 2
    (21, 20.0, 1.0, 0.9, 0.95),  # the largest documented cfl
    # 500 x the seed's fluidity, near the rate-independent limit (slow: Newton
    # iterations): stable, but the 5 % energy target is not met there
    # (measured 0.935, docs/numerics.md); this bound only guards against a
    # gross loss
    (11, 1e4, 1.0, 0.5, 0.90),
])
def test_stiffer_sources_and_other_steps_stay_stable(nx, gamma, n_exp, cfl, target):
    _check_stable_and_balanced(_soil_variant(nx, gamma, n_exp, cfl), target)


def test_the_soil_sample_in_plane_strain(tmp_path):
    """Issue 15, acceptance 5: examples/soil_half_plane_strain.toml runs to
    0.1 s, its energy balance closes within 5 %, sigma_zz is a compressive
    field of its own, and tsph bands finds the two bands of the half sample
    at 40-50 degrees."""
    from tsph_core.bands import bands_of_result
    from tsph_core.cli import main

    case = tsph.load_case(ROOT / "examples" / "soil_half_plane_strain.toml")
    assert case.hypothesis == "plane_strain"
    out = tmp_path / "plane_strain.nc"
    sim = tsph.Simulation(case)
    tree = sim.run(out)
    assert tree.attrs["status"] == "completed" and sim.time == pytest.approx(0.1)
    assert abs(sim.balance() - 1.0) < 0.05
    f = tree["fields"].ds.isel(time=-1)
    zz = f["stress_zz"].values
    elastic_zz = case.parameters.nu * (f["stress_xx"].values + f["stress_yy"].values)
    assert np.median(zz) < -1e5  # sigma_zz builds up in compression
    # and, where the soil flows, departs from its elastic value nu (sxx + syy)
    flowing = f["ebar_vp"].values > 0.05
    assert np.abs(zz - elastic_zz)[flowing].max() > 1e4
    tree.close()
    bands = bands_of_result(out)
    assert len(bands) == 2
    assert all(40.0 < b.inclination_deg < 50.0 for b in bands)
    assert main(["bands", str(out)]) == 0
