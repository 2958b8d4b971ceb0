"""Mixed control of the material point (issue 13, item 7): a plane-stress
point with sigma_yy and sigma_xy imposed as 0 and eps_xx driven is the 1D
(uniaxial-stress) model."""
from pathlib import Path

import numpy as np
import pytest

import tsph_core as tsph
from tsph_core.cli import main

import reference_models as ref
from test_models import CC, VM

ROOT = Path(__file__).parents[1]


@pytest.mark.parametrize("name, flow, prm, rate", [
    ("perzyna_von_mises", ref.von_mises_flow, VM, 0.4),
    ("perzyna_cam_clay", ref.cam_clay_flow, CC, -0.6)])
def test_plane_stress_with_yy_and_xy_imposed_is_the_1d_model(name, flow, prm, rate):
    # at the default tolerance (1e-8) the two integrations, of three stress
    # components and of one, differ by 1.3e-6 in the step that enters yield
    # (von Mises); at 1e-10 both are converged
    mixed = tsph.material_point(name, prm, (rate, 0.0, 0.0), 0.05, 500, hold=("yy", "xy"),
                                rtol=1e-10)
    uniaxial = tsph.material_point(name, prm, rate, 0.05, 500, rtol=1e-10)
    s1 = uniaxial["stress_xx"].values
    assert np.abs(mixed["stress_yy"].values).max() == 0.0
    assert np.abs(mixed["stress_xy"].values).max() == 0.0
    assert uniaxial["ebar_vp"].values[-1] > 1e-3  # the path yields
    assert np.abs(mixed["stress_xx"].values - s1).max() <= 1e-6 * np.abs(s1).max()
    for v in uniaxial.data_vars:
        if v.startswith("stress") or v == "substeps":
            continue
        a, b = mixed[v].values, uniaxial[v].values
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max(), v
    assert mixed.attrs["held"] == "yy,xy" and '"gamma"' in mixed.attrs["parameters"]
    # and both are the independent Radau solution of the uniaxial-stress ODE
    q0 = np.array([sv.initial_value(tsph.registry.load(name).Parameters(**prm))
                   for sv in tsph.registry.load(name).state])
    s_ref, _ = ref.reference(flow, prm, rate, 0.05, 0.0, q0, mixed["time"].values)
    assert np.abs(mixed["stress_xx"].values - s_ref[:, 0]).max() <= 1e-6 * np.abs(s1).max()


def test_point_from_a_case_file_with_an_imposed_stress(tmp_path, capsys):
    out = tmp_path / "point.nc"
    assert main(["point", "--case", str(ROOT / "examples" / "soil_half.toml"),
                 "--strain-rate", "-0.5", "0", "0", "--stress", "yy=0", "--stress", "xy=0",
                 "--t-end", "0.01", "--steps", "10", "-o", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].split()[:4] == ["time", "[s]", "stress_xx", "[Pa]"]
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert ds.attrs["model"] == "perzyna_cam_clay" and ds.attrs["held"] == "yy,xy"
        assert float(ds["stress_xx"][1]) == pytest.approx(-8e7 * 0.5 * 0.001)  # E, uniaxial
    assert main(["point", "--case", str(ROOT / "examples" / "soil_half.toml"),
                 "--strain-rate", "-0.5", "0", "0", "--stress", "zz=0", "--t-end", "0.01"]) == 2
    assert "components are ['xx', 'yy', 'xy']" in capsys.readouterr().err
