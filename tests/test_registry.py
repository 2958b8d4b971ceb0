"""Models are found through the tsph.models entry-point group, or as module:Class."""
import pytest

import tsph_core as tsph
from tsph_core import registry


def test_linear_elastic_is_registered_as_an_entry_point():
    assert "linear_elastic" in registry.available()
    cls = registry.load("linear_elastic")
    assert cls.name == "linear_elastic" and cls.has_source is False and cls.state == ()


def test_module_class_form():
    assert registry.load("tsph_models.linear_elastic:LinearElastic").name == "linear_elastic"


def test_unknown_model_lists_installed_ones():
    with pytest.raises(registry.UnknownModelError, match="installed models: .*linear_elastic"):
        registry.load("no_such_model")


def test_model_parameters_are_validated_by_the_model():
    base = dict(geometry={"kind": "bar", "length": 1.0, "n": 5}, time={"end": 1.0})
    with pytest.raises(ValueError, match="nu"):
        tsph.Case(material={"model": "linear_elastic", "density": 1, "E": 1, "nu": 0.5}, **base)
    with pytest.raises(ValueError, match="Extra inputs|extra"):
        tsph.Case(material={"model": "linear_elastic", "density": 1, "E": 1, "nu": 0.2,
                            "Young": 3}, **base)


def test_plugin_example_imports_only_the_model_protocol():
    import ast
    from pathlib import Path

    pkg = Path(__file__).parents[1] / "plugins_example" / "tsph_example_models"
    for src in pkg.glob("*.py"):
        mods = {n.module for n in ast.walk(ast.parse(src.read_text()))
                if isinstance(n, ast.ImportFrom)}
        assert {m for m in mods if m and m.startswith("tsph")} <= {"tsph_core.model"}, src


def test_plugin_example_is_installed_and_listed(capsys):
    """The README's test command installs plugins_example: all five models
    are listed, and tsph models exits 0."""
    from tsph_core.cli import main

    names = {"linear_elastic", "perzyna_von_mises", "perzyna_cam_clay",
             "perzyna_drucker_prager", "maxwell_viscoelastic"}
    assert names <= set(registry.available())
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert all(f"### `{n}`" in out for n in names) and "not usable" not in out
