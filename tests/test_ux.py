"""Small command-line and file-format items of issue 13 (item 6, the
out-of-range time; item 7, the point table; item 8, --version and CF)."""
from pathlib import Path

import netCDF4
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core.cli import main

ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("ux") / "elastic.nc"
    case = tsph.load_case(ROOT / "examples" / "soil_elastic.toml")
    case.time.end = 0.01
    case.output.field_interval = 0.005
    tsph.Simulation(case).run(out).close()
    return out


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"tsph {tsph.__version__}"


def test_cf_conventions_and_no_fill_value_on_reference_positions(result):
    with netCDF4.Dataset(result) as nc:
        assert nc.getncattr("Conventions") == "CF-1.10"
        for group in ("fields", "probes"):
            for name in ("x", "y"):
                assert "_FillValue" not in nc[group][name].ncattrs(), (group, name)
            assert nc[group]["x"].units == "m"


@pytest.mark.parametrize("command", [["plot", "--var", "stress_yy"], ["bands"]])
def test_a_time_outside_the_snapshots_is_an_error(command, result, tmp_path, capsys):
    argv = [command[0], str(result), *command[1:], "--time", "0.5"]
    if command[0] == "plot":
        argv += ["-o", str(tmp_path / "f.png")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--time 0.5 s is outside the recorded snapshots, 0 s to 0.01 s" in err, err
    assert not (tmp_path / "f.png").exists()


def test_a_time_within_the_snapshots_draws_the_nearest(result, tmp_path):
    assert main(["plot", str(result), "--var", "stress_yy", "--time", "0.006",
                 "-o", str(tmp_path / "f.png")]) == 0


def test_point_table_has_units_and_no_repeated_row(capsys):
    params = dict(density=2000, E=2e8, nu=0.3, gamma=50, sigma_y0=5e5, sigma_y_min=5e4)
    argv = ["point", "perzyna_von_mises", "--strain-rate", "0.1", "--t-end", "0.05",
            "--steps", "20"] + [a for k, v in params.items() for a in ("--param", f"{k}={v}")]
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["time", "[s]", "stress_xx", "[Pa]", "ebar_vp", "[1]"]
    times = [float(line.split()[0]) for line in lines[1:]]
    assert len(times) == len(set(times)) and times[-1] == pytest.approx(0.05)


def test_importing_the_package_and_the_help_load_no_heavy_module():
    """``import tsph_core`` and ``tsph --help`` load neither numba, scipy,
    xarray nor matplotlib (the names are imported on first use); times are
    in benchmarks/startup.py."""
    import subprocess
    import sys

    code = ("import sys, tsph_core, tsph_core.cli\n"
            "try:\n    tsph_core.cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numba', 'scipy', 'xarray', 'matplotlib', 'netCDF4') "
            "if m in sys.modules]\nprint('HEAVY', heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "HEAVY []" in out, out
    assert tsph.Simulation.__name__ == "Simulation"  # and the names are still there


def test_a_run_from_the_command_line_loads_neither_xarray_nor_dask(tmp_path):
    """``tsph run`` writes its file with netCDF4 alone: xarray, and dask,
    which xarray imports where it is installed, took 1.0-1.2 s of a small
    run's 2.2-2.4 s (benchmarks/startup.py).  The file still reads as the
    xarray datasets of the other tests here."""
    import subprocess
    import sys

    out = tmp_path / "bar.nc"
    code = ("import sys, tsph_core.cli\n"
            f"code = tsph_core.cli.main(['run', {str(ROOT / 'examples' / 'bar_pulse.toml')!r}, "
            f"'-o', {str(out)!r}, '--quiet'])\n"
            "print('CODE', code, 'HEAVY', [m for m in ('xarray', 'dask') if m in sys.modules])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=tmp_path).stdout
    assert "CODE 0 HEAVY []" in done, done
    with tsph.open_result(out) as tree:
        assert tree["history"].ds.sizes["time"] > 1
        assert tree["probes"].ds["probe"].values.tolist() == ["middle"]


def test_lattice_indices_and_the_grid_view(result):
    """fields carry the lattice indices i, j; tsph.on_lattice gives (time, y, x)
    with each value where the particle is."""
    import numpy as np

    with tsph.open_result(result) as tree:
        ds = tree["fields"].ds.load()
    d = 0.025
    np.testing.assert_array_equal(ds["i"].values, np.rint(ds["x"].values / d))
    np.testing.assert_array_equal(ds["j"].values, np.rint(ds["y"].values / d))
    grid = tsph.on_lattice(ds)
    assert grid["stress_yy"].dims == ("time", "y", "x") and dict(grid.sizes) == {
        "time": 3, "y": 41, "x": 21}
    for k in (0, 137, 860):
        at = grid["stress_yy"].isel(time=-1).sel(x=ds.x.values[k], y=ds.y.values[k])
        assert float(at) == float(ds["stress_yy"].isel(time=-1)[k])


def test_figure_labels_units_and_colour_maps(result, tmp_path):
    """Labels are long names with SI-prefixed units; a signed field gets a
    diverging map centred on zero, a one-signed field viridis."""
    import matplotlib.pyplot as plt

    from tsph_core.plot import plot_field, plot_history

    fig, ax = plt.subplots()
    plot_field(result, "stress_xy", None, ax=ax)
    art = ax.collections[0]
    lo, hi = art.get_clim()
    assert art.get_cmap().name == "RdBu_r" and lo == -hi < 0
    assert fig.axes[1].get_ylabel() == "Cauchy stress xy (tension positive) [kPa]"
    plt.close(fig)
    fig, ax = plt.subplots()
    plot_field(result, "stress_yy", None, ax=ax)
    assert ax.collections[0].get_cmap().name == "viridis"  # compressed everywhere
    assert ax.get_title().startswith("Cauchy stress yy (tension positive) at t = 0.01 s")
    plt.close(fig)
    png = plot_history(result, ["kinetic_energy", "external_work"], tmp_path / "e.png")
    assert Path(png).read_bytes()[:4] == b"\x89PNG"


def test_history_plot_from_the_command_line(result, tmp_path, capsys):
    png = tmp_path / "h.png"
    assert main(["plot", str(result), "--history", "kinetic_energy,strain_energy",
                 "-o", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["plot", str(result), "--history", "kinetic_energy,dt"]) == 2
    assert "mixes units" in capsys.readouterr().err
    assert main(["plot", str(result), "--history", "nope"]) == 2
    assert "no history series 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("mode", [["--var", "stress_yy"], ["--history", "kinetic_energy"],
                                  ["--panel"]])
def test_a_plot_to_an_unwritable_place_exits_2_without_a_traceback(result, tmp_path, capsys,
                                                                    mode):
    """A missing directory, or a directory, as the PNG: one line and exit 2
    (it was a FileNotFoundError traceback and exit 1), nothing written."""
    (tmp_path / "adir").mkdir()
    for out, message in ((tmp_path / "missing" / "f.png",
                          f"directory {tmp_path / 'missing'} does not exist"),
                         (tmp_path / "adir", f"output {tmp_path / 'adir'}: is a directory")):
        assert main(["plot", str(result), *mode, "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "missing").exists() and not list((tmp_path / "adir").iterdir())


@pytest.mark.parametrize("argv", [["bands"], ["plot", "--var", "stress_yy"]])
def test_a_file_that_is_not_a_result_is_named_as_such(tmp_path, capsys, argv):
    junk = tmp_path / "junk.nc"
    junk.write_text("not netCDF")
    assert main([argv[0], str(junk), *argv[1:]]) == 2
    err = capsys.readouterr().err
    assert f"{junk}: not a tsph result file" in err and "Traceback" not in err, err


def test_bands_of_a_missing_field_names_it_whole(result, capsys):
    assert main(["bands", str(result), "--var", "nope"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"{result}: no field 'nope'")


def test_what_a_1d_result_cannot_draw_is_refused_with_the_reason(tmp_path, capsys):
    """--panel (ebar_vp on a 2D body) and --mirror (across x = 0 in 2D) on a
    1D bar: exit 2, one line each, and no PNG (--mirror was ignored)."""
    out = tmp_path / "bar.nc"
    case = tsph.load_case(ROOT / "examples" / "bar_pulse.toml", overrides=["time.end=1e-4"])
    tsph.Simulation(case).run(out).close()
    for argv, message in ((["--panel"], f"--panel: {out}: no field 'ebar_vp'"),
                          (["--var", "velocity_x", "--mirror"],
                           f"{out}: --mirror needs a 2D result")):
        assert main(["plot", str(out), *argv, "-o", str(tmp_path / "f.png")]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "f.png").exists()


def test_every_option_has_help_and_the_help_has_no_markup(capsys):
    import argparse

    from tsph_core.cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {a.dest}" for name, sub in [("tsph", parser), *subparsers.choices.items()]
               for a in sub._actions
               if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
               and not a.help]
    assert not missing, missing
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "``" not in capsys.readouterr().out


def test_a_fold_is_found_at_the_scale_where_a_cell_turns_over():
    """A node of a 3 x 3 lattice (spacing h) moved along +x by s passes its
    right-hand neighbours' column at s = h: the cells fold there, not
    before; a uniform stretch never folds them."""
    from tsph_core.plot import cell_areas, unfolded_scale

    h = 0.1
    y, x = np.mgrid[0:3, 0:3] * h
    ux, uy = np.zeros_like(x), np.zeros_like(y)
    ux[1, 1] = 1.0
    assert abs(unfolded_scale(x, y, ux, uy, 10.0) - h) < 1e-9
    assert np.all(cell_areas(x + 0.99 * h * ux, y) > 0)
    assert unfolded_scale(x, y, x, y, 50.0) == 50.0


@pytest.fixture(scope="module")
def banded(tmp_path_factory):
    """The half soil sample on an 11 x 21 lattice to 0.03 s: bands
    have started."""
    out = tmp_path_factory.mktemp("panel") / "half.nc"
    case = tsph.load_case(ROOT / "examples" / "soil_half.toml",
                          overrides=["geometry.nx=11", "geometry.ny=21", "time.end=0.03",
                                     "output.field_interval=0.015"])
    tsph.Simulation(case).run(out).close()
    return out


def test_the_panel_draws_the_bands_on_the_deformed_body(banded, tmp_path):
    import matplotlib.pyplot as plt

    from tsph_core.bands import bands_of_result
    from tsph_core.plot import plot_field

    bands = bands_of_result(banded)
    assert bands
    fig, ax = plt.subplots()
    plot_field(banded, "ebar_vp", None, deformed=1.0, mirror=True, ax=ax, bands=bands)
    lines = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert len(lines) == 2 * len(bands)  # each band and its mirror image
    # the lattice cells are drawn: (ny, nx) nodes of the mirrored lattice
    mesh = ax.collections[0]
    assert mesh.get_coordinates().shape[:2] == (21, 21)
    plt.close(fig)
    assert main(["plot", str(banded), "--panel", "--mirror", "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_a_folding_scale_is_reported_with_the_largest_safe_one(banded, tmp_path, capsys):
    from tsph_core.plot import plot_field

    with pytest.warns(UserWarning, match="fold over at displacement x 10000; the largest scale"):
        plot_field(banded, "ebar_vp", tmp_path / "f.png", deformed=1e4)


def test_negative_numbers_in_scientific_notation_are_values(capsys):
    """--strain-rate -1e-2 and --initial-stress -1e5 are numbers, not options."""
    argv = ["point", "perzyna_von_mises", "--param", "density=2000", "--param", "E=2e8",
            "--param", "nu=0.3", "--param", "gamma=5", "--param", "N=1", "--param",
            "sigma_y0=1e5", "--param", "H=0", "--param", "sigma_y_min=1e5",
            "--strain-rate", "-1e-2", "--initial-stress", "-5e4", "--t-end", "0.1",
            "--steps", "10"]
    assert main(argv) == 0
    out = capsys.readouterr().out.splitlines()
    assert float(out[1].split()[1]) == -5e4  # the first row: the initial stress


def test_a_result_without_lattice_indices_still_draws(result, tmp_path):
    """Results written before i, j were recorded: the lattice comes from x, y."""
    import matplotlib.pyplot as plt
    import xarray as xr

    from tsph_core.plot import _grid

    snap = xr.open_dataset(result, group="fields", engine="netcdf4").isel(time=-1)
    with_ij = _grid(snap, ["x", "y", "stress_yy"])
    without = _grid(snap.drop_vars(["i", "j"]), ["x", "y", "stress_yy"])
    for a, b in zip(with_ij, without):
        np.testing.assert_array_equal(a, b)
    plt.close("all")


def test_the_summary_warns_when_the_energy_balance_is_off(tmp_path, capsys):
    """A coarse soil sample at a forced Courant number of 2: the viscoplastic
    source caps the growing step, so the run ends (exit 0) with finite fields
    and an energy balance far from 1, which the summary states.  The same
    case at the default Courant number balances within 5 % and does not."""
    coarse = ["--set", "time.end=0.03", "--set", "geometry.nx=11", "--set", "geometry.ny=21",
              "--set", "output.fields=[]"]
    case = str(ROOT / "examples" / "soil_half.toml")
    forced = tmp_path / "forced.nc"
    assert main(["run", case, "--quiet", "--force", "--set", "time.cfl=2.0", *coarse,
                 "-o", str(forced)]) == 0
    err = capsys.readouterr().err
    assert "warning: the energy balance" in err and "Traceback" not in err
    printed = float(err.split("/ (W + W_c) is ")[1].split()[0])
    with tsph.open_result(forced) as tree:
        history = tree["history"].ds.load()
    h, u0 = history.isel(time=-1), float(history["strain_energy"][0])
    stored = sum(float(h[k]) for k in ("kinetic_energy", "strain_energy", "vp_dissipation",
                                       "filter_dissipation"))
    balance = (stored - u0) / float(h["external_work"] + h["constraint_work"])
    assert abs(balance - 1) > 0.05 and printed == pytest.approx(balance, rel=1e-3)
    assert main(["run", case, "--quiet", *coarse, "-o", str(tmp_path / "default.nc")]) == 0
    assert "energy balance" not in capsys.readouterr().err
