"""Invalid input: exit status 2, a message naming the problem, never a traceback."""
import subprocess
import sys
from pathlib import Path

import pytest

from tsph_core.cli import main

ROOT = Path(__file__).parents[1]
GOOD = (ROOT / "examples" / "soil_elastic.toml").read_text()


def edit(old, new):
    assert old in GOOD
    return GOOD.replace(old, new, 1)


CASES = {
    "missing section": (GOOD.split("[time]")[0] + "[[boundary]]" + GOOD.split("[[boundary]]", 1)[1],
                        "time: Field required"),
    "unknown model": (edit('model = "linear_elastic"', 'model = "granite"'),
                      "unknown model 'granite'; installed models: linear_elastic"),
    "unknown model parameter": (edit("nu = 0.3", "nu = 0.3\nYoung = 1.0"),
                                "material.Young: Extra inputs are not permitted"),
    "missing model parameter": (edit("E = 8.0e7", ""), "material.E: Field required"),
    "negative density": (edit("density = 2000.0", "density = -2000.0"),
                         "material.density: Input should be greater than 0"),
    "nu = 0.5": (edit("nu = 0.3", "nu = 0.5"), "material.nu: Input should be less than 0.5"),
    "zero particles": (edit("nx = 21", "nx = 0"), "geometry.rectangle.nx: Input should be greater than or equal to 3"),
    "unknown side": (edit('side = "bottom"', 'side = "floor"'), "boundary side 'floor' is unknown"),
    "probe outside the body": (edit("at = [0.0, 0.5]", "at = [0.7, 0.5]"),
                               "probe 'centre' at [0.7, 0.5] lies outside the body"),
    "non-numeric value": (edit("E = 8.0e7", 'E = "stiff"'), "material.E: Input should be a valid number"),
    "malformed TOML": (GOOD + "\n[time\n", "cannot parse"),
    "module:Class that does not import": (edit('model = "linear_elastic"', 'model = "no_pkg.mod:Model"'),
                                          "cannot import model 'no_pkg.mod:Model'"),
    "unknown geometry kind": (edit('kind = "rectangle"', 'kind = "circle"'), "geometry"),
    "negative end time": (edit("end = 0.2 ", "end = -1.0 "), "time.end: Input should be greater than 0"),
    "cfl too large": (edit("cfl = 0.75", "cfl = 2.0"), "time.cfl = 2 is above the stable limit 0.9"),
    "unequal spacing": (edit("width = 0.5", "width = 0.6"), "lattice spacing must be equal"),
    "unknown component": (edit("velocity = { x = 0.0 }\ntraction", "velocity = { z = 0.0 }\ntraction"),
                          'boundary[1] (side "left").velocity.z'),
    "velocity and traction on one component": (edit("traction = { y = 0.0 }", "traction = { x = 0.0 }"),
                                               "component 'x' has both a velocity and a traction"),
    "unknown load kind": (edit('kind = "ramp"', 'kind = "sawtooth"'), 'boundary[2] (side "top").velocity.y'),
    "ramp without t0": (edit(", t0 = 0.05", ""), "t0: Field required"),
    "unknown output field": (edit('fields = ["velocity", "stress", "displacement"]', 'fields = ["vorticity"]'),
                             "output.fields: unknown field 'vorticity'"),
    "duplicate probe names": (edit('name = "top_corner"', 'name = "centre"'), "probe names must be unique"),
    "unknown top-level key": (GOOD + "\n[solver]\nfast = true\n", "solver: Extra inputs are not permitted"),
    "bad h_factor": (GOOD + "\n[numerics]\nh_factor = 0.1\n", "numerics.h_factor"),
    "closed predictor with the hourglass control": (
        GOOD + '\n[numerics]\nhourglass = 1.0\npredictor = "closed"\n',
        "numerics.predictor: 'closed' is unstable with the hourglass control"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_case_exits_2_with_a_message(name, tmp_path, capsys):
    text, expected = CASES[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"tsph: error: {path}"), err
    assert expected in err, err
    assert "Traceback" not in err
    assert err.count("\n") == 1, "one paragraph"


def test_nonexistent_file(capsys):
    assert main(["run", "/no/such/case.toml"]) == 2
    assert "/no/such/case.toml: no such file" in capsys.readouterr().err


def test_exit_status_and_no_traceback_from_a_real_process(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(CASES["negative density"][0])
    proc = subprocess.run([sys.executable, "-m", "tsph_core.cli", "run", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "material.density" in proc.stderr and "Traceback" not in proc.stderr
