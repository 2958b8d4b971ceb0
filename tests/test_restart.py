"""Restart (issue 13, item 4): a run stopped after a snapshot and restarted
from its partial file gives the file of an uninterrupted run, bit for bit."""
from pathlib import Path

import netCDF4
import numpy as np
import pytest

import tsph_core as tsph
from tsph_core.cli import main

ROOT = Path(__file__).parents[1]
HALF = ROOT / "examples" / "soil_half.toml"
SETTINGS = ["time.end=0.06", "numerics.threads=2", "output.field_interval=0.01"]


def _case(extra=()):
    return tsph.load_case(HALF, overrides=SETTINGS + list(extra))


def _groups(path):
    """Every variable of every group, as arrays."""
    out = {}
    with netCDF4.Dataset(path) as nc:
        for name, g in nc.groups.items():
            for v in g.variables:
                out[f"{name}/{v}"] = np.ma.filled(g[v][:], np.nan)
    return out


@pytest.mark.parametrize("extra", [
    ("geometry.nx=11", "geometry.ny=21"),
    ("numerics.hourglass=1", "geometry.nx=11", "geometry.ny=21"),
    ("numerics.hourglass_strain=0.3", "geometry.nx=11", "geometry.ny=21"),
], ids=["default", "hourglass", "hourglass_strain"])
def test_a_restarted_run_is_bit_identical_to_an_uninterrupted_one(tmp_path, capsys, extra):
    """With the hourglass control the displacement is part of the state, and
    with the hourglass-strain control the strain too: the restart must bring
    them back."""
    whole = tmp_path / "whole.nc"
    tsph.Simulation(_case(extra)).run(whole).close()

    # the same case stopped 40 steps after its snapshot at 0.03 s: its
    # partial file holds history rows past the snapshot, which the restart drops
    stopped = tmp_path / "stopped.nc"
    snapshot_step = []

    def stop(sim):
        if not snapshot_step and sim.time >= 0.03 - 0.5 * sim.dt:
            snapshot_step.append(sim.step_count)
        if snapshot_step and sim.step_count == snapshot_step[0] + 40:
            raise tsph.Interrupted(15)

    with pytest.raises(tsph.Interrupted):
        tsph.Simulation(_case(extra)).run(stopped, callback=stop)
    partial = tsph.partial_path(stopped)
    with tsph.open_result(partial) as tree:
        assert tree.attrs["status"] == "interrupted"
        assert float(tree["history"].ds["time"][-1]) > 0.0301
        assert float(tree["fields"].ds["time"][-1]) == pytest.approx(0.03, abs=1e-4)

    argv = ["run", str(HALF), "-o", str(stopped), "--quiet", "--restart", str(partial)]
    assert main(argv + [a for s in SETTINGS + list(extra) for a in ("--set", s)]) == 0
    a, b = _groups(whole), _groups(stopped)
    assert a.keys() == b.keys() and "restart/stress" in a
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    with tsph.open_result(stopped) as tree:
        assert tree["fields"].ds["ebar_vp"].max() > 0  # it yields: the model state counts


def test_a_restart_from_another_case_exits_2(tmp_path, capsys):
    out = tmp_path / "short.nc"
    assert main(["run", str(HALF), "-o", str(out), "--quiet", "--set", "time.end=0.002"]) == 0
    assert main(["run", str(HALF), "-o", str(tmp_path / "other.nc"), "--quiet", "--restart",
                 str(out), "--set", "time.end=0.002", "--set", "material.gamma=2"]) == 2
    err = capsys.readouterr().err
    assert "it is the result of another case (material.gamma differ)" in err, err
    assert main(["run", str(HALF), "--restart", str(tmp_path / "none.nc")]) == 2
    assert "--restart" in capsys.readouterr().err


def _short_result_with(tmp_path, attribute, recorded, value, case=HALF):
    """A short result of ``case`` (soil_half) whose root ``attribute``,
    checked to be ``recorded``, is then set to ``value``; its path."""
    out = tmp_path / "short.nc"
    assert main(["run", str(case), "-o", str(out), "--quiet", "--set", "time.end=0.002"]) == 0
    with netCDF4.Dataset(out, "a") as nc:
        assert nc.getncattr(attribute) == recorded
        nc.setncattr(attribute, value)
    return out


def test_a_restart_written_by_another_model_version_exits_2(tmp_path, capsys):
    """The same case under another version of its model (Cam-Clay 2.0 changed
    the tension cut-off) is other physics: refused, naming both versions."""
    out = _short_result_with(tmp_path, "model_version", "2.0", "1.0")
    capsys.readouterr()
    # not --quiet: the refusal comes before the run's header and progress bar
    assert main(["run", str(HALF), "-o", str(tmp_path / "other.nc"), "--restart",
                 str(out), "--set", "time.end=0.002"]) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert "written by version 1.0 of model 'perzyna_cam_clay', and this is version 2.0" in err
    assert "Traceback" not in err
    assert captured.out == "" and "step" not in err.replace("step_count", ""), captured
    assert not (tmp_path / "other.nc").exists()


@pytest.mark.parametrize("example, key, ours, theirs, words", [
    # a result stepped with the seed's step-1 predictor is another scheme than
    # this run's closed one (the same case file, "auto")
    ("soil_half.toml", "predictor", "closed", "seed", "step-1 predictor"),
    # a result stepped with the linear tangential fit (the default until
    # 2026-12-25, or an explicit "linear") is another scheme than this elastic
    # run's quadratic fit on the free side ("auto" resolved to "free")
    ("soil_elastic.toml", "tangential_gradient", "free", "linear", "tangential fit"),
], ids=["predictor", "tangential_fit"])
def test_a_restart_stepped_by_another_scheme_exits_2(tmp_path, capsys, example, key, ours,
                                                     theirs, words):
    """A restart from a result stepped with another scheme than this run's is
    refused, naming both and the case key."""
    case = HALF.with_name(example)
    out = _short_result_with(tmp_path, key, ours, theirs, case)
    capsys.readouterr()
    assert main(["run", str(case), "-o", str(tmp_path / "other.nc"), "--quiet", "--restart",
                 str(out), "--set", "time.end=0.002"]) == 2
    err = capsys.readouterr().err
    assert (f"stepped with the {theirs!r} {words}, and this run would use {ours!r} "
            f"(numerics.{key})") in err, err
    assert not (tmp_path / "other.nc").exists()


def test_a_restart_without_a_complete_snapshot_exits_2(tmp_path, capsys):
    """A kill inside the restart group's write leaves it without its
    step_count marker: refused, not read half-written."""
    out = tmp_path / "short.nc"
    assert main(["run", str(HALF), "-o", str(out), "--quiet", "--set", "time.end=0.002"]) == 0
    with netCDF4.Dataset(out, "a") as nc:
        nc["restart"].delncattr("step_count")
    assert main(["run", str(HALF), "-o", str(tmp_path / "again.nc"), "--quiet", "--restart",
                 str(out), "--set", "time.end=0.002"]) == 2
    assert "holds no complete snapshot to restart from" in capsys.readouterr().err
