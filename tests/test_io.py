"""Acceptance of [io]: examples, result files, kill safety, probes, schema, docs."""
import json
import os
import signal
from pathlib import Path

import jsonschema
import netCDF4
import numpy as np
import pytest
import tomllib
import xarray as xr

import tsph_core as tsph
from tsph_core import scene
from tsph_core.cli import main

from long_run import Run

ROOT = Path(__file__).parents[1]
#: the example case files; examples/sweep_*.toml are sweep files (tests/test_sweeps.py)
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml")
                  if not p.name.startswith("sweep_"))
SWEEPS = sorted((ROOT / "examples").glob("sweep_*.toml"))
#: examples small enough to run in the test suite (a few seconds each)
SMALL = ["bar_pulse.toml", "bar_step.toml", "plane_wave.toml", "soil_elastic.toml"]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_every_example_passes_check(path, capsys):
    assert main(["check", str(path)]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.mark.parametrize("example, sets, expected", [
    ("soil_half.toml", [], "predictor closed (auto), source coupling taylor (auto)"),
    ("soil_elastic.toml", ["numerics.hourglass=1.0"],
     "predictor seed (auto), source coupling none (auto), filter 0.1, h_factor 1, hourglass 1"),
    ("bar_viscoplastic.toml", ['numerics.source_coupling="split"', 'numerics.backend="reference"'],
     "backend reference, predictor closed (auto), source coupling split, filter 0.1"),
    ("soil_elastic.toml", ['numerics.free_side="follow"'], "h_factor 1, free side follow"),
    ("soil_elastic.toml", ["numerics.hourglass_strain=0.3"],
     "predictor closed (auto), source coupling none (auto), filter 0.1, h_factor 1, "
     "hourglass strain 0.3"),
    ("soil_elastic.toml", ['numerics.tangential_gradient="quadratic"'],
     "h_factor 1, hourglass strain 0.3 (auto), tangential gradient quadratic"),
    ("soil_elastic.toml", [], "h_factor 1, hourglass strain 0.3 (auto),"),
    ("soil_elastic.toml", ["numerics.threads=1"],
     "h_factor 1, hourglass strain 0.3 (auto), tangential gradient quadratic on the free sides "
     "(auto), 1 thread"),
    ("soil_elastic.toml", ["numerics.hourglass_strain=0", "numerics.threads=1"],
     "h_factor 1, tangential gradient linear (auto), 1 thread"),
    ("soil_elastic.toml", ["numerics.filter_strength=0", "numerics.threads=1"],
     "filter 0, h_factor 1, hourglass strain 0.3 (auto), tangential gradient linear (auto), "
     "1 thread"),
    ("soil_elastic.toml", ["numerics.h_factor=0.9", "numerics.threads=1"],
     "h_factor 0.9, tangential gradient linear (auto), 1 thread"),
    ("plane_wave.toml", ["numerics.threads=1"],
     "hourglass strain 0.3 (auto), tangential gradient linear (auto), 1 thread"),
])
def test_check_prints_what_auto_resolves_to(example, sets, expected, capsys):
    overrides = [a for s in sets for a in ("--set", s)]
    assert main(["check", str(ROOT / "examples" / example), *overrides]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("  numerics")]
    assert expected in line


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.name)
def test_every_example_sweep_is_valid(path):
    from tsph_core.sweeps import load_sweep

    assert len(load_sweep(path).points) >= 2


@pytest.mark.parametrize("name", SMALL)
def test_small_examples_run(name, tmp_path, capsys):
    out = tmp_path / "r.nc"
    assert main(["run", str(ROOT / "examples" / name), "-o", str(out), "--quiet"]) == 0
    tree = tsph.open_result(out)
    case = tsph.load_case(ROOT / "examples" / name)
    assert float(tree["fields"]["time"][-1]) == pytest.approx(case.time.end, rel=1e-12)
    assert tree.attrs["status"] == "completed"
    # step 1's predictor, "auto" resolved: closed unless the hourglass control is on
    assert tree.attrs["predictor"] == ("seed" if case.numerics.hourglass else "closed")


def test_round_trip(tmp_path):
    case = tsph.load_case(ROOT / "examples" / "soil_elastic.toml")
    case.time.end = 0.01
    case.output.field_interval = 0.005
    out = tmp_path / "soil.nc"
    tree = tsph.Simulation(case).run(out)
    probes = xr.open_dataset(out, group="probes")
    assert list(probes["probe"].values) == ["centre", "top_corner"]
    assert probes["velocity_y"].dims == ("time", "probe")
    assert probes["stress_yy"].attrs["units"] == "Pa"
    fields = tree["fields"].ds
    assert fields["velocity_x"].dims == ("time", "particle")
    assert set(fields.coords) >= {"time", "x", "y"}
    expected = {"velocity_x", "velocity_y", "stress_xx", "stress_yy", "stress_xy",
                "displacement_x", "displacement_y"}
    assert set(fields.data_vars) == expected
    for group in ("fields", "probes", "history"):
        for v in tree[group].ds.data_vars.values():
            assert v.attrs["units"] and v.attrs["long_name"], v.name
    hist = tree["history"].ds
    assert {"kinetic_energy", "strain_energy", "external_work", "dt"} <= set(hist.data_vars)
    assert "vp_dissipation" not in hist  # linear elastic: no dissipation to report
    assert hist["kinetic_energy"].attrs["units"] == "J/m"
    assert json.loads(tree.attrs["case"]) == json.loads(case.model_dump_json())
    assert tree.attrs["model"] == "linear_elastic" and tree.attrs["tsph_version"]
    assert tree.attrs["start_time"] <= tree.attrs["end_time"]
    # the snapshots: t = 0, 0.005, 0.01 (final state always written)
    np.testing.assert_allclose(fields["time"].values, [0.0, 0.005, 0.01], atol=1e-12)
    # the top moves at the ramped velocity: v(t) = -t / 0.05 m/s
    top = fields["y"].values == 1.0
    np.testing.assert_allclose(fields["velocity_y"].isel(time=-1).values[top], -0.2)


def test_killed_run_leaves_a_readable_file(tmp_path):
    case = tmp_path / "long.toml"
    text = (ROOT / "examples" / "soil_elastic.toml").read_text()
    text = text.replace("end = 0.2 ", "end = 50.0 ").replace("field_interval = 0.02",
                                                              "field_interval = 0.002")
    case.write_text(text)
    target = tmp_path / "long.nc"
    run = Run(case, target, tmp_path)
    out = run.partial  # where a run writes until it completes
    try:
        seen = run.wait_for(3)
        os.kill(run.proc.pid, signal.SIGKILL)
    finally:
        run.close()
    assert run.proc.returncode == -signal.SIGKILL
    assert not target.exists()
    # a kill inside a record's write leaves that one record without a time;
    # open_result leaves it out and keeps every complete one
    raw = xr.open_dataset(out, group="fields").sizes["time"]
    ds = tsph.open_result(out)["fields"].ds
    n = ds.sizes["time"]
    assert n >= seen and raw - n <= 1
    dt = tsph.load_case(case).time.cfl * 0.025 / 209.7  # an upper bound on the step
    assert np.abs(ds["time"].values - 0.002 * np.arange(n)).max() <= dt
    assert np.isfinite(ds["stress_yy"].values).all()


def test_probes_read_particles_exactly_and_linear_fields_between(rng):
    sc = scene.rectangle(0.5, 1.0, 11, 21, 1.0)
    f = rng.normal(size=(sc.real.n, 1))
    at_particles = sc.real.x[[0, 7, 120, sc.real.n - 1]]
    np.testing.assert_allclose(scene.probe_operator(sc, at_particles).interpolate(f)[:, 0],
                               f[[0, 7, 120, sc.real.n - 1], 0], rtol=0, atol=1e-14)
    between = rng.uniform([0, 0], [0.5, 1.0], size=(20, 2))
    linear = (3.0 - 2.0 * sc.real.x[:, 0] + 5.0 * sc.real.x[:, 1])[:, None]
    got = scene.probe_operator(sc, between).interpolate(linear)[:, 0]
    np.testing.assert_allclose(got, 3.0 - 2.0 * between[:, 0] + 5.0 * between[:, 1], atol=1e-12)


def test_schema_is_valid_and_examples_validate(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    jsonschema.Draft202012Validator.check_schema(schema)
    for path in EXAMPLES:
        jsonschema.validate(tomllib.loads(path.read_text()), schema)



def test_models_lists_parameters_with_units(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "`linear_elastic`" in out and "| `E` | Pa |" in out and "| `density` | kg/m^3 |" in out


def test_plot_field_and_probe(tmp_path):
    case = tsph.load_case(ROOT / "examples" / "soil_elastic.toml")
    case.time.end = 0.01
    out = tmp_path / "r.nc"
    tsph.Simulation(case).run(out)
    png = tmp_path / "f.png"
    assert main(["plot", str(out), "--var", "stress_yy", "--deformed", "10", "--mirror",
                 "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(out), "--var", "velocity_y", "--probe", "centre", "-o",
                 str(tmp_path / "p.png")]) == 0
    assert main(["plot", str(out), "--var", "nope"]) == 2


def _failed_run(tmp_path, capsys, text, variable):
    """Run the case ``text`` through the command line, expecting exit 3 with
    no traceback and a message naming the step, time, ``variable`` (a regex)
    and particle; the result file is marked failed and holds every step
    before the failure.  Returns (step, time, particle, path, tree)."""
    import re

    path = tmp_path / "failing.toml"
    path.write_text(text)
    out = tmp_path / "failing.nc"
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err
    m = re.search(r"numerical blow-up at step (\d+), t = ([0-9.e+-]+) s: " + variable
                  + r" = \S+ at real particle (\d+)", err)
    assert m, err
    step, t, particle = int(m.group(1)), float(m.group(2)), int(m.group(3))
    assert not out.exists()  # nothing at the output: the run did not complete
    tree = tsph.open_result(tsph.partial_path(out))
    assert tree.attrs["status"] == "failed"
    hist = tree["history"].ds
    # everything up to the step before the failure is in the file
    assert hist.sizes["time"] == step
    assert float(hist["time"][-1]) < t
    return step, t, particle, path, tree


def test_blow_up_exits_3_naming_step_time_particle_variable(tmp_path, capsys):
    text = (ROOT / "examples" / "soil_elastic.toml").read_text()
    text = text.replace('model = "linear_elastic"', 'model = "unstable_model:Unstable"')
    *_, tree = _failed_run(tmp_path, capsys, text, r"stress_\w+")
    assert np.isfinite(tree["fields"].ds["stress_yy"].values).all()


def test_open_result_leaves_out_a_record_without_time(tmp_path):
    """What a kill inside a snapshot write leaves: data at a new index, no time."""
    case = tsph.load_case(ROOT / "examples" / "bar_pulse.toml")
    out = tmp_path / "bar.nc"
    tsph.Simulation(case).run(out).close()
    with tsph.open_result(out) as tree:
        complete = tree["fields"].ds.sizes["time"]
    with netCDF4.Dataset(out, "a") as nc:
        g = nc["fields"]
        k = len(g.dimensions["time"])
        g["velocity_x"][k, :] = 1.0  # the data of an interrupted record
    with xr.open_dataset(out, group="fields") as raw:
        assert raw.sizes["time"] == complete + 1
    ds = tsph.open_result(out)["fields"].ds
    assert ds.sizes["time"] == complete
    assert np.isfinite(ds["velocity_x"].values).all() and np.isfinite(ds["time"].values).all()


def test_source_that_cannot_be_integrated_exits_3_naming_the_particle(tmp_path, capsys,
                                                                     monkeypatch):
    """The implicit source integration gives up (here after 0 substeps, with
    every yielding particle sent to it): exit 3, no traceback, the particle
    named, the file readable (it used to be a RuntimeError traceback)."""
    from tsph_core import source

    monkeypatch.setattr(source, "IMPLICIT_ABOVE", 0.0)
    monkeypatch.setattr(source, "MAX_IMPLICIT_SUBSTEPS", 0)
    text = (ROOT / "examples" / "soil_half.toml").read_text()
    text = text.replace("nx = 21", "nx = 11").replace("ny = 41", "ny = 21")
    text += ("\n[numerics]\nbackend = \"reference\"  # the NumPy source integration\n"
             "source_coupling = \"split\"  # of the relaxation\n")

    step, _, particle, path, _ = _failed_run(
        tmp_path, capsys, text,
        r"stress_xx \(viscoplastic source not integrated in 0 implicit substeps\)")
    # the particle named is one the source was integrating: with the same
    # run through the API, it is above its yield surface in the state it
    # failed from
    sim = tsph.Simulation(tsph.load_case(path))
    with pytest.raises(tsph.NumericalFailure) as info:
        sim.advance()
    assert info.value.step == step and info.value.particle == particle
    i = [particle]
    assert sim.model.active(sim.parameters, sim.real.stress[i], sim.real.state[i])[0]


def test_point_whose_source_cannot_be_integrated_exits_3(capsys, monkeypatch):
    from tsph_core import point

    monkeypatch.setattr(point, "MAX_STEPS", 1)
    # the cut-off at ratio 1e-3, where it is stiffest, entered in the first step
    params = dict(density=2000, E=8e7, nu=0.3, gamma=20, N=1, pc0=6e5, e0=1, kappa=0.08, M=1.2,
                  p_min_ratio=1e-3, **{"lambda": 1})
    argv = ["point", "perzyna_cam_clay", "--strain-rate", "0.6", "0.4", "0.8", "--t-end", "0.05",
            "--steps", "100"] + [a for k, v in params.items() for a in ("--param", f"{k}={v}")]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert ("needed more than 1 ROS3P steps in one step (model perzyna_cam_clay) at step 1, "
            "t = 0.0005 s") in err
