"""Acceptance of [plugins]: broken plugins are refused (exit 2) or stopped
(exit 3) with a message naming the model, never a traceback or a
"completed" run; duplicate names; discovery that does not crash."""
import sys
from pathlib import Path

import pytest

import tsph_core as tsph
from tsph_core import registry
from tsph_core.cli import main

ROOT = Path(__file__).resolve().parents[1]

# A small, correct Perzyna von Mises plugin; each broken variant below is
# this text with one defect put in.
GOOD = '''
import numpy as np
from pydantic import Field

from tsph_core.model import ElasticParameters, StateVariable, engineering_rate, invariants


class Model:
    """A Perzyna von Mises model written for the plugin tests."""

    name = "NAME"
    example = dict(density=2000.0, E=8e7, nu=0.3, gamma=10.0, sy=1e5)

    class Parameters(ElasticParameters):
        gamma: float = Field(gt=0, description="fluidity [1/s]")
        sy: float = Field(gt=0, description="yield stress [Pa]")

    state = (StateVariable("ebar_vp", "1", "accumulated viscoplastic strain", 0.0),)
    has_source = True

    @staticmethod
    def active(prm, stress, state):
        return invariants(stress)[2] > prm.sy

    @staticmethod
    def source(prm, stress, state):
        _, s, q = invariants(stress)
        phi = prm.gamma * np.maximum(q - prm.sy, 0.0) / prm.sy
        rate4 = 1.5 * phi[:, None] * s / np.maximum(q, 1e-300)[:, None]
        ep = engineering_rate(rate4, stress.shape[1])
        ebar = np.sqrt(2 / 3 * (rate4[:, :3] ** 2).sum(1) + 4 / 3 * rate4[:, 3] ** 2)
        # DEFECT
        return ep, ebar[:, None]
'''

DEFECTS = {
    "import error": ("", "raise ImportError('No module named tsph_missing_dependency')\n"),
    "RuntimeError at import": ("", "raise RuntimeError('licence server not reachable')\n"),
    "missing docstring": ('    """A Perzyna von Mises model written for the plugin tests."""\n', ""),
    "wrong signature": ("    def source(prm, stress, state):", "    def source(prm, stress):"),
    "shape (n, 1) in 2D": ("        # DEFECT\n", "        ep = ep[:, :1]\n"),
    "tensor shear": ("        # DEFECT\n",
                     "        if ep.shape[1] == 3:\n            ep[:, 2] *= 0.5\n"),
    "NaN above a stress": ("        # DEFECT\n",
                           "        ep = np.where(q[:, None] > 3e5, np.nan, ep)\n"),
    "exception in source": ("        # DEFECT\n",
                            "        if (q > 3e5).any():\n"
                            "            raise RuntimeError('no table entry above 300 kPa')\n"),
    "another protocol": ('    name = "NAME"\n', '    name = "NAME"\n    protocol = 99\n'),
}
EXPECTED = {
    "import error": "failed to import: ImportError: No module named tsph_missing_dependency",
    "RuntimeError at import": "failed to import: RuntimeError: licence server not reachable",
    "missing docstring": "has no docstring",
    "wrong signature": "`source` must take (parameters, stress, state)",
    "shape (n, 1) in 2D": "eps_dot_vp of shape (",
    "tensor shear": "does not rotate with the stress",
    "NaN above a stress": "non-finite eps_dot_vp",
    "exception in source": "`source` raised RuntimeError: no table entry above 300 kPa",
    "another protocol": "declares model protocol 99",
}


def plugin_source(name, defect=None):
    text = GOOD
    if defect:
        old, new = DEFECTS[defect]
        if old:
            assert old in text
            text = text.replace(old, new)
        else:
            text = new + text
    return text.replace("NAME", name)


@pytest.fixture
def site(tmp_path, monkeypatch):
    """Install temporary distributions: ``site(dist, {entry: "mod:Class"}, {mod: source})``."""
    root = tmp_path / "site"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    installed = []

    def install(dist, entries, modules):
        for mod, text in modules.items():
            (root / f"{mod}.py").write_text(text)
            monkeypatch.delitem(sys.modules, mod, raising=False)  # a fresh import
            installed.append(mod)
        info = root / f"{dist.replace('-', '_')}-1.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
        (info / "entry_points.txt").write_text(
            "[tsph.models]\n" + "".join(f"{k} = {v}\n" for k, v in entries.items()))
        registry.clear_cache()

    yield install
    for mod in installed:
        sys.modules.pop(mod, None)
    registry.clear_cache()


def case_text(model, **params):
    text = (ROOT / "examples" / "soil_half.toml").read_text()
    text = text.replace("nx = 21", "nx = 11").replace("ny = 41", "ny = 21")
    start = text.index("[material]")
    end = text.index("[", start + 1)
    values = dict(density=2000.0, E=8.0e7, nu=0.3, gamma=10.0, sy=1.0e5, **params)
    material = "".join(f"{k} = {v!r}\n" for k, v in values.items())
    text = text[:start] + f'[material]\nmodel = "{model}"\n{material}\n' + text[end:]
    return text.replace('"ebar_vp", "pc"', '"ebar_vp"')


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_broken_plugin_is_refused_by_check_with_exit_2(defect, site, tmp_path, capsys):
    site("broken-models", {"broken": "broken_mod:Model"},
         {"broken_mod": plugin_source("broken", defect)})
    path = tmp_path / "case.toml"
    path.write_text(case_text("broken"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "'broken'" in err and "broken-models" in err, err
    assert EXPECTED[defect] in err, err
    # the contract check, as an author would call it, says the same
    if defect != "import error":
        with pytest.raises(registry.ModelError, match="broken"):
            registry.load("broken")


def test_models_lists_a_broken_plugin_in_one_line_and_exits_0(site, capsys):
    site("broken-models", {"broken": "broken_mod:Model"},
         {"broken_mod": plugin_source("broken", "import error")})
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "### `perzyna_cam_clay`" in out and "### `linear_elastic`" in out
    line = [x for x in out.splitlines() if "not usable" in x]
    assert len(line) == 1 and "broken-models 1.0" in line[0] and "ImportError" in line[0]


@pytest.mark.parametrize("failure,message", [
    ("np.nan", "gave a non-finite rate (model late)"),
    ("raise", "made the model's source raise RuntimeError: diverged (model late)"),
])
def test_failure_only_reached_in_the_run_exits_3(failure, message, site, tmp_path, capsys):
    """A source that fails only once ebar_vp has grown (so not at the probe's
    initial state): the run stops with exit 3 naming the model."""
    defect = ("        ep = np.where(state[:, :1] > 1e-4, np.nan, ep)\n" if failure == "np.nan"
              else "        if (state[:, 0] > 1e-4).any():\n"
                   "            raise RuntimeError('diverged')\n")
    text = GOOD.replace("NAME", "late").replace("        # DEFECT\n", defect)
    site("late-models", {"late": "late_mod:Model"}, {"late_mod": text})
    path = tmp_path / "case.toml"
    path.write_text(case_text("late"))
    assert main(["check", str(path)]) == 0
    capsys.readouterr()
    out = tmp_path / "late.nc"
    assert main(["run", str(path), "-o", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err and message in err, err
    assert "at step" in err and "real particle" in err
    with tsph.open_result(tsph.partial_path(out)) as tree:
        assert tree.attrs["status"] == "failed"


def test_debug_shows_the_plugin_traceback(site, tmp_path, capsys):
    text = GOOD.replace("NAME", "late").replace(
        "        # DEFECT\n", "        if (state[:, 0] > 1e-4).any():\n"
                              "            raise RuntimeError('diverged')\n")
    site("late-models", {"late": "late_mod:Model"}, {"late_mod": text})
    path = tmp_path / "case.toml"
    path.write_text(case_text("late"))
    assert main(["--debug", "run", str(path), "-o", str(tmp_path / "x.nc"), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "late_mod.py" in err


def test_duplicate_name_is_an_error_listing_both_and_each_can_be_named(site, tmp_path):
    site("dup-models", {"linear_elastic": "dup_mod:Model"},
         {"dup_mod": plugin_source("linear_elastic")})
    with pytest.raises(registry.DuplicateModelError) as err:
        registry.load("linear_elastic")
    assert "tsph:linear_elastic" in str(err.value) and "dup-models:linear_elastic" in str(err.value)
    assert registry.load("tsph:linear_elastic").has_source is False
    assert registry.load("dup-models:linear_elastic").has_source is True
    assert registry.load("dup_models:linear_elastic").has_source is True  # pip's spelling rules
    # a case naming the bare duplicate is refused with the same message
    path = tmp_path / "case.toml"
    path.write_text(case_text("linear_elastic"))
    with pytest.raises(ValueError, match="registered by 2 distributions"):
        tsph.load_case(path)
    assert main(["models"]) == 0


def test_module_attribute_that_is_not_a_model_is_refused(tmp_path, capsys):
    for name in ("math:pi", "os:path", "json:loads"):
        path = tmp_path / "case.toml"
        path.write_text(case_text(name))
        assert main(["check", str(path)]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and "is not a class" in err, err


def test_check_model_is_public_and_passes_the_shipped_models():
    for name in ("linear_elastic", "perzyna_von_mises", "perzyna_cam_clay"):
        tsph.check_model(registry.load(name))
