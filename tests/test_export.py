"""ParaView export (issue 13, item 1): written by tsph_core.export, read back
by meshio, an independent reader of the VTK XML format."""
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core.cli import main

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def half(tmp_path_factory):
    """soil_half at 11 x 21 to 0.02 s, snapshots every 0.005 s."""
    out = tmp_path_factory.mktemp("export") / "half.nc"
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml")
    case.geometry.nx, case.geometry.ny = 11, 21
    case.time.end, case.output.field_interval = 0.02, 0.005
    tsph.Simulation(case).run(out).close()
    return out


def test_export_reads_back_with_meshio(half, tmp_path, capsys):
    assert main(["export", str(half), "-o", str(tmp_path / "vtk")]) == 0
    pvd = tmp_path / "vtk" / "half.pvd"
    assert f"wrote {pvd}" in capsys.readouterr().out
    entries = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    with tsph.open_result(half) as tree:
        ds = tree["fields"].ds.load()
    # the times are the snapshot times
    np.testing.assert_array_equal([float(e.get("timestep")) for e in entries], ds["time"].values)
    names = set(ds.data_vars)
    assert {"stress_yy", "ebar_vp", "pc", "displacement_x"} <= names
    for k, e in enumerate(entries):
        mesh = meshio.read(pvd.parent / e.get("file"))
        np.testing.assert_array_equal(mesh.points[:, 0], ds["x"].values)
        np.testing.assert_array_equal(mesh.points[:, 1], ds["y"].values)
        assert set(mesh.point_data) == names
        for v in names:  # the point data are the netCDF values, bit for bit
            np.testing.assert_array_equal(mesh.point_data[v], ds[v].values[k], err_msg=v)
    # the cells are the lattice's quads: they cover the body exactly once
    (block,) = mesh.cells
    assert block.type == "quad" and block.data.shape == (10 * 20, 4)
    p = mesh.points[block.data][:, :, :2]
    x, y = p[..., 0], p[..., 1]
    area = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    np.testing.assert_allclose(area, 0.05**2, rtol=1e-12)  # each positive: no fold, no overlap
    assert area.sum() == pytest.approx(0.5 * 1.0, rel=1e-12)
    centres = np.round(p.mean(axis=1) / 0.025).astype(int)
    assert len({tuple(c) for c in centres}) == block.data.shape[0]  # no cell twice


def test_a_bar_exports_as_segments(tmp_path):
    out = tmp_path / "bar.nc"
    case = tsph.load_case(ROOT / "examples" / "bar_pulse.toml")
    case.geometry.n, case.time.end = 21, 0.0005
    tsph.Simulation(case).run(out).close()
    from tsph_core.export import export_vtu

    pvd = export_vtu(out)
    first = pvd.parent / ET.parse(pvd).getroot().find("Collection").find("DataSet").get("file")
    (block,) = meshio.read(first).cells
    assert block.type == "line" and block.data.shape == (20, 2)


def test_export_of_a_missing_file_exits_2(tmp_path, capsys):
    assert main(["export", str(tmp_path / "none.nc")]) == 2
    assert "no such file" in capsys.readouterr().err
