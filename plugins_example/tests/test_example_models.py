"""Tests of the example models, as a plugin author would write them: the
contract, material-point paths against independent references, and a
soil sample with each model."""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core import registry
from tsph_core.bands import bands_of_result
from tsph_core.testing import check_model, radau_path
from tsph_example_models.drucker_prager import PerzynaDruckerPrager
from tsph_example_models.maxwell import MaxwellViscoelastic

HERE = Path(__file__).resolve().parents[1]
DP = PerzynaDruckerPrager.example
MX = MaxwellViscoelastic.example


@pytest.mark.parametrize("model", [PerzynaDruckerPrager, MaxwellViscoelastic])
def test_contract(model):
    check_model(model)
    assert registry.load(model.name) is model  # installed under its entry point


def dp_flow(prm, stress, state):
    """Drucker-Prager written again from the docstring's equations, on the
    full tensor (one particle): the independent reference."""
    if stress.size == 1:
        t = np.diag([stress[0], 0.0, 0.0])
    else:
        t = np.array([[stress[0], stress[2], 0.0], [stress[2], stress[1], 0.0], [0.0, 0.0, 0.0]])
    p = -np.trace(t) / 3.0
    s = t + p * np.eye(3)
    q = np.sqrt(1.5 * np.sum(s * s))
    k = max(prm.k0 + prm.H * state[0], prm.k_min)
    f = q - prm.alpha * p - k
    if f <= 0.0:
        return np.zeros(stress.size), np.zeros(1)
    eps = prm.gamma * (f / k) ** prm.N * (1.5 * s / q + prm.alpha / 3.0 * np.eye(3))
    eng = [eps[0, 0]] if stress.size == 1 else [eps[0, 0], eps[1, 1], 2.0 * eps[0, 1]]
    return np.array(eng), np.array([np.sqrt(2.0 / 3.0 * np.sum(eps * eps))])


@pytest.mark.parametrize("rate,stress0", [
    (-0.1, None),                                  # 1D uniaxial compression
    ((0.0, 0.0, 0.2), (-1e5, -1e5, 0.0)),          # shear under compression, softening
    ((-0.1, 0.04, 0.06), None),                    # mixed plane-stress path
])
def test_drucker_prager_material_point_matches_radau(rate, stress0):
    t_end, steps = 0.05, 1000
    ds = tsph.material_point("perzyna_drucker_prager", DP, rate, t_end, steps,
                             initial_stress=stress0)
    comps = [c for c in ("xx", "yy", "xy") if f"stress_{c}" in ds]
    s = np.column_stack([ds[f"stress_{c}"].values for c in comps])
    s_ref, q_ref = radau_path(PerzynaDruckerPrager, DP, rate, t_end, ds.time.values,
                              initial_stress=stress0, flow=dp_flow)
    assert ds["ebar_vp"].values[-1] > 1e-3, "the path must soften"
    assert np.abs(s - s_ref).max() < 1e-6 * np.abs(s_ref).max()
    assert np.abs(ds["ebar_vp"].values - q_ref[:, 0]).max() < 1e-6 * q_ref[-1, 0]


def test_maxwell_shear_relaxes_as_the_closed_form():
    """Simple shear at a constant rate: sigma_xy = G gamma_dot tau (1 - exp(-t/tau))."""
    rate, t_end = 0.01, 0.1
    ds = tsph.material_point("maxwell_viscoelastic", MX, (0.0, 0.0, rate), t_end, 2000)
    G = MX["E"] / (2 * (1 + MX["nu"]))
    t = ds.time.values
    exact = G * rate * MX["tau"] * (1 - np.exp(-t / MX["tau"]))
    assert ds.attrs["backend"] == "reference"  # no kernel: the NumPy path
    assert np.abs(ds.stress_xy.values - exact).max() < 1e-6 * exact.max()
    np.testing.assert_allclose(ds.stress_xx.values, 0.0, atol=1e-9 * exact.max())


def test_drucker_prager_soil_sample_forms_bands(tmp_path):
    case = tsph.load_case(HERE / "examples" / "soil_half_drucker_prager.toml")
    sim = tsph.Simulation(case)
    tree = sim.run(tmp_path / "dp.nc")
    tree.close()
    bands = bands_of_result(tmp_path / "dp.nc")
    assert len(bands) >= 1
    for b in bands:
        assert 25.0 < b.inclination_deg < 65.0
    e = sim.energy()
    balance = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / e["external_work"]
    assert 0.9 < balance <= 1.0


def test_maxwell_soil_sample_runs_on_the_numpy_path(tmp_path):
    case = tsph.load_case(HERE / "examples" / "soil_half_maxwell.toml")
    case.geometry.nx, case.geometry.ny = 11, 21
    case.time.end = 0.05
    sim = tsph.Simulation(case)
    sim.run(tmp_path / "mx.nc").close()
    assert not registry.load("maxwell_viscoelastic").__dict__.get("kernel")
    e = sim.energy()
    balance = (e["kinetic"] + e["strain"] + sim.vp_dissipation) / e["external_work"]
    # the dissipation is estimated per relaxation (sigma_mid : d eps_vp), so
    # the balance may exceed 1 by that estimate's error
    assert abs(balance - 1.0) < 0.01
    assert sim.vp_dissipation > 0.01 * e["external_work"]  # it does relax
