"""Presets run as DVC experiments: `ikpipe preset` prints the `dvc exp run --set-param` arguments
that turn params.yaml into a preset file, checked by applying them with DVC's own override code."""

import json

import pytest
import yaml
from dvc.utils.hydra import apply_overrides
from typer.testing import CliRunner

from conftest import REPO
from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.params import preset_overrides, read_params


def applied(tmp_path, current: dict, overrides: list[str]) -> dict:
    """``current`` written to a params.yaml, ``overrides`` applied as `dvc exp run -S` applies them."""
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(current, sort_keys=False))
    apply_overrides(path, overrides)
    return read_params(path)


def strict(doc) -> str:
    """Comparable text in which 1 and 1.0, or 0 and false, differ (key order ignored: DVC keeps
    params.yaml's)."""
    return json.dumps(doc, sort_keys=True)


@pytest.mark.parametrize("preset", ["params/smoke.yaml", "params/thesis.yaml"])
def test_the_printed_arguments_turn_params_yaml_into_the_preset(preset, tmp_path):
    result = CliRunner().invoke(app, ["preset", str(REPO / preset), "--params", str(REPO / "params.yaml")])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines and all(line.startswith("--set-param=") and " " not in line for line in lines)
    current = yaml.safe_load((REPO / "params.yaml").read_text())
    got = applied(tmp_path, current, [line.removeprefix("--set-param=") for line in lines])
    assert strict(got) == strict(yaml.safe_load((REPO / preset).read_text()))


def test_params_yaml_as_its_own_preset_needs_no_override():
    current = yaml.safe_load((REPO / "params.yaml").read_text())
    assert preset_overrides(current, current) == []


def test_values_keep_their_types_and_mappings_are_replaced_where_needed(tmp_path):
    current = {"a": {"x": 1, "y": [1, 2], "gone": True}, "b": 1.0, "c": {"deep": 1}, "d": 3, "s": "x"}
    preset = {"a": {"x": 1.0, "y": [1, 2, 3], "new": None}, "b": 1.0e-6, "c": [1], "d": {"e": "it's, y"},
              "s": "0.7,0.15", "t": False, "u": float("inf")}
    overrides = preset_overrides(current, preset)
    assert "a.x=1.0" in overrides and "b=1.0e-06" in overrides and "+t=false" in overrides
    assert strict(applied(tmp_path, current, overrides)) == strict(preset)


def test_exponent_floats_as_dvc_writes_them_are_read_as_numbers(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("a: 1e-06\nb: -2E+3\nc: 1.0e-3\nd: '1e-06'\ne: 1e6x\n")
    assert read_params(path) == {"a": 1e-06, "b": -2000.0, "c": 1.0e-3, "d": "1e-06", "e": "1e6x"}


def test_a_value_the_override_grammar_cannot_hold_is_refused():
    with pytest.raises(IkpipeError, match=r"preset: a holds \{1: 'x'\}, which a --set-param override cannot"):
        preset_overrides({}, {"a": {1: "x"}})


def test_a_missing_preset_file_exits_2_naming_it(tmp_path):
    result = CliRunner().invoke(app, ["preset", str(tmp_path / "nope.yaml"), "--params", str(REPO / "params.yaml")])
    assert result.exit_code == 2
    assert "nope.yaml does not exist" in " ".join(result.output.split())


def preset_run(tmp_path, text: str):
    """`ikpipe preset` of a preset file holding ``text`` over the repository's params.yaml."""
    path = tmp_path / "preset.yaml"
    path.write_text(text)
    return CliRunner().invoke(app, ["preset", str(path), "--params", str(REPO / "params.yaml")])


def thesis_with(change) -> str:
    """params/thesis.yaml with ``change`` (a function editing the parsed document) applied, as YAML."""
    doc = yaml.safe_load((REPO / "params/thesis.yaml").read_text())
    change(doc)
    return yaml.safe_dump(doc, sort_keys=False)


@pytest.mark.parametrize("text, message", [
    ("", "PRESET {path} is empty: a preset is a params file with the sections families, sample, train, eval, export"),
    ("# nothing\n", "is empty: a preset is a params file"),
    ("[1, 2]\n", "is not a YAML mapping: a preset is a params file"),
    ((REPO / "ikpipe/robots/planar3r.yaml").read_text(), "has unknown section(s) name"),
    (thesis_with(lambda d: d.update(extra={"a": 1})), "has unknown section(s) extra"),
    (thesis_with(lambda d: d.pop("export")), "has no section export"),
    (thesis_with(lambda d: d.update(families=["mlp", "svm"])), "families must be a non-empty list of model families"),
    (thesis_with(lambda d: d["train"].update(svm={"c": 1})), "train has unknown model family svm; known: anfis,"),
    (thesis_with(lambda d: d["export"].update(svm={"formats": "c"})), "export has unknown model family svm"),
    (thesis_with(lambda d: d.update(train=[1])), "train must map model families to their settings"),
    (thesis_with(lambda d: d["sample"]["planar3r"].update(n="a lot")),
     "sample.planar3r.n is a string ('a lot') where {params} has a number (10002); give a number"),
    (thesis_with(lambda d: d["eval"].update(modes={"open": 1})), "eval.modes is a mapping"),
    (thesis_with(lambda d: d["train"]["mlp"].update(hidden=30)), "train.mlp.hidden is a number (30) where"),
    (thesis_with(lambda d: d["train"]["rbf"].update(design=True)), "train.rbf.design is a boolean (True)"),
])
def test_a_preset_that_is_not_a_params_file_exits_2_and_prints_no_override(tmp_path, text, message):
    result = preset_run(tmp_path, text)
    assert result.exit_code == 2, result.output
    output = " ".join(result.output.split())
    assert message.format(path=tmp_path / "preset.yaml", params=REPO / "params.yaml") in output
    assert "--set-param" not in output and len(result.output.strip().splitlines()) == 1


def test_null_and_int_for_float_are_accepted_in_a_preset(tmp_path):
    def change(doc):
        doc["eval"]["closed_loop_gain"] = 10     # params.yaml: 10.0, the same kind
        doc["eval"]["suite"] = None              # null disables the suite
    result = preset_run(tmp_path, thesis_with(change))
    assert result.exit_code == 0, result.output
    assert "--set-param=eval.closed_loop_gain=10" in result.output.splitlines()


def test_a_preset_without_urdf_robots_declares_none(tmp_path):
    # left out: no robot from a URDF, so a declared one is dropped (dvc.yaml still finds the section)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["urdf_robots"] = {"myarm": {"urdf": "robots/myarm.urdf", "base": "b", "tip": "t", "task": "x,y,z",
                                       "length_unit": "m"}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    preset = tmp_path / "preset.yaml"
    preset.write_text(thesis_with(lambda d: d.pop("urdf_robots")))
    result = CliRunner().invoke(app, ["preset", str(preset), "--params", str(tmp_path / "params.yaml")])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert "--set-param=~urdf_robots.myarm" in lines and "--set-param=~urdf_robots" not in lines
    got = applied(tmp_path, params, [line.removeprefix("--set-param=") for line in lines])
    assert got["urdf_robots"] == {}


def test_a_missing_preset_file_is_named_as_the_preset_argument(tmp_path):
    result = CliRunner().invoke(app, ["preset", str(tmp_path / "nope.yaml"), "--params", str(REPO / "params.yaml")])
    assert result.exit_code == 2
    output = " ".join(result.output.split())
    assert "PRESET" in output and "give an existing preset file" in output and "--params" not in output
