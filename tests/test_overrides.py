"""Command-line overrides of a case file: ``--set KEY=VALUE`` (issue 13, item 3)."""
import json
from pathlib import Path

import pytest

import tsph_core as tsph
from tsph_core.case import OverrideError, apply_overrides
from tsph_core.cli import main

ROOT = Path(__file__).parents[1]
HALF = ROOT / "examples" / "soil_half.toml"
BAR = ROOT / "examples" / "bar_pulse.toml"


def test_a_valid_override_is_validated_applied_and_recorded(tmp_path):
    out = tmp_path / "bar.nc"
    assert main(["run", str(BAR), "-o", str(out), "--quiet", "--set", "time.end=0.001",
                 "--set", "boundary[0].velocity.x.value=2.0",
                 "--set", "output.fields=['velocity']"]) == 0
    with tsph.open_result(out) as tree:
        case = json.loads(tree.attrs["case"])
        assert case["time"]["end"] == 0.001
        assert case["boundary"][0]["velocity"]["x"]["value"] == 2.0
        assert float(tree["fields"].ds["time"][-1]) == pytest.approx(0.001)
        assert set(tree["fields"].ds.data_vars) == {"velocity_x"}
        # the pulse's peak is now 2 m/s: its velocity reaches above 1
        assert float(tree["fields"].ds["velocity_x"].max()) > 1.5


@pytest.mark.parametrize("item, message", [
    ("time.ende=0.02", "--set time.ende: unknown key 'ende'; valid keys of time: end, cfl, dt, "
                       "max_steps"),
    ("material.gama=2", "unknown key 'gama'; valid keys of material: model, density, E, nu, "
                        "gamma, N, pc0"),
    ("solver.fast=true", "unknown key 'solver'; valid keys of the case: geometry, material"),
    ("boundary[7].side=top", "--set boundary[7].side: boundary has 3 entries, [0] to [2]"),
    ("boundary[2].sid=top", "unknown key 'sid'; valid keys of boundary[2]: side, velocity, traction"),
    ("time.end", "expected KEY=VALUE"),
    ("time.end=abc", "time.end: Input should be a valid number (from --set time.end=abc)"),
    ("material.gamma=-1", "material.gamma: Input should be greater than 0"),
    ("boundary[2].velocity.y.t0=nan", 'boundary[2] (side "top").velocity.y.ramp.t0: Input should be a finite'),
])
def test_a_bad_override_exits_2_naming_the_key(item, message, capsys):
    assert main(["check", str(HALF), "--set", item]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert err.count("\n") == 1


def test_values_are_toml_and_a_bare_word_is_a_string():
    data = {"material": {"model": "linear_elastic"}, "time": {"end": 1.0}}
    apply_overrides(data, ["time.dt=1e-3", "material.model=perzyna_von_mises",
                           "numerics.backend='reference'"])
    assert data["time"]["dt"] == 1e-3
    assert data["material"]["model"] == "perzyna_von_mises"
    assert data["numerics"] == {"backend": "reference"}  # a missing table is created
    with pytest.raises(OverrideError, match="an index is written"):
        apply_overrides(data, ["boundary[x].side=top"])


def test_load_case_takes_a_string_path_too():
    case = tsph.load_case(str(BAR), overrides=["time.end=0.001"])
    assert case.time.end == 0.001 and case.output.file == "bar_pulse.nc"
