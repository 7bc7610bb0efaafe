"""Bad inputs through the command line: each refused with its exit code and one line naming the
problem, nothing new or partial on disk and the old outputs intact. Covers the robot identity (the
kinematics hash), the validation of every dataset split, empty val/test splits, the one error path
of the CLI (user error 2, bug 1, Ctrl-C 130), the limits of the YAML loader and robot schema, the
size limit of every file read (devices, pipes, oversized JSON, HDF5 attributes, npz headers), the
arguments `ikpipe preset` prints and the folder names `report --mlflow` makes experiments of."""

import io
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

import ikpipe as package   # (the name ikpipe is the helper below)
from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.export import text as text_export
from ikpipe.kinematics import load_robot
from ikpipe.models import FAMILIES

runner = CliRunner()
PLANAR_TEXT = load_robot("planar3r").source_text
LONG_TEXT = PLANAR_TEXT.replace("a: 1.0,", "a: 2.5,")   # the same name, 2.5 m links
TINY_MLP = ["--set", "hidden=[4]", "--set", "epochs=2"]
QUICK = {"hidden": "[4]", "epochs": "2", "n_mfs": "2", "generations": "2", "population": "4", "parents": "2",
         "max_neurons": "20"}


def ikpipe(*args):
    return runner.invoke(app, [str(a) for a in args])


def error_lines(result) -> list[str]:
    return [line for line in result.output.splitlines() if line.strip()]


def snapshot(folder):
    """Every file under ``folder`` with its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A fresh MLflow store for this module (MLFLOW_TRACKING_URI set for every test)."""
    uri = f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        yield uri


def run_count(uri: str) -> int:
    client = MlflowClient(tracking_uri=uri)
    return sum(len(client.search_runs([e.experiment_id])) for e in client.search_experiments())


@pytest.fixture(scope="module")
def made(tmp_path_factory, store):
    """Datasets and MLP models of planar3r and of its 2.5 m variant (also named planar3r)."""
    folder = tmp_path_factory.mktemp("made")
    (folder / "long.yaml").write_text(LONG_TEXT)
    for key, robot in (("planar", "planar3r"), ("long", folder / "long.yaml")):
        result = ikpipe("sample", robot, "--n", 60, "--seed", 1, "--out", folder / f"{key}.h5")
        assert result.exit_code == 0, result.output
        result = ikpipe("train", robot, "mlp", "--data", folder / f"{key}.h5", "--out", folder / key, *TINY_MLP)
        assert result.exit_code == 0, result.output
    return folder


def assert_refused(result, code: int, *needles: str) -> str:
    assert result.exit_code == code, result.output
    lines = error_lines(result)
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# -- the robot identity ----------------------------------------------------------------------------

SAME_KINEMATICS = {
    "renamed": ("name: planar3r", "name: other_arm"),
    "new description": ("3-DOF planar arm", "Another text about a 3-DOF planar arm"),
    "comment added": ("task: [x, y]", "task: [x, y]   # the planar position"),
    "layout": ("a: 1.0, alpha_deg: 0,", "a: 1,   alpha_deg: 0.0,"),
    "task order": ("task: [x, y]", "task: [y, x]"),
}
OTHER_KINEMATICS = {
    "link length": ("a: 1.0,", "a: 1.5,"),
    "twist": ("alpha_deg: 0,", "alpha_deg: 10,"),
    "offset along z": ("d: 0,", "d: 0.1,"),
    "angle offset": ("offset_deg: 0,", "offset_deg: 5,"),
    "lower limit": ("min_deg: -130,", "min_deg: -120,"),
    "upper limit": ("max_deg: 130}", "max_deg: 120}"),
    "home": ("home_deg: [18, 70, 70]", "home_deg: [18, 70, 71]"),
    "length unit": ("length_unit: m", "length_unit: mm"),
    "task rows": ("task: [x, y]", "task: [x, y, wz]"),
    "continuous": ("min_deg: -130, max_deg: 130}", "continuous: true}"),
    "smallest change": ("a: 1.0,", "a: 1.0000000000000002,"),
}


def hash_of(text, tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return load_robot(path).kinematics_hash


@pytest.mark.parametrize("case", sorted(SAME_KINEMATICS))
def test_the_kinematics_hash_ignores_names_comments_and_layout(case, tmp_path):
    old, new = SAME_KINEMATICS[case]
    assert old in PLANAR_TEXT
    assert hash_of(PLANAR_TEXT.replace(old, new, 1), tmp_path) == load_robot("planar3r").kinematics_hash


@pytest.mark.parametrize("case", sorted(OTHER_KINEMATICS))
def test_the_kinematics_hash_changes_with_any_number(case, tmp_path):
    old, new = OTHER_KINEMATICS[case]
    assert old in PLANAR_TEXT
    digest = hash_of(PLANAR_TEXT.replace(old, new, 1), tmp_path)
    assert len(digest) == 64 and digest != load_robot("planar3r").kinematics_hash


def test_datasets_and_models_record_the_kinematics_hash(made):
    planar, long = load_robot("planar3r").kinematics_hash, load_robot(made / "long.yaml").kinematics_hash
    assert planar != long
    with h5py.File(made / "long.h5", "r") as h5:
        assert h5.attrs["kinematics_hash"] == long
    assert json.loads((made / "long" / "model" / "model.json").read_text())["kinematics_hash"] == long


@pytest.mark.parametrize("command", ["eval", "export", "train"])
def test_a_model_or_dataset_of_a_same_named_variant_is_refused(command, made, tmp_path, store):
    planar, long = load_robot("planar3r").kinematics_hash, load_robot(made / "long.yaml").kinematics_hash
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old output")
    runs = run_count(store)
    args = {"eval": ["--model", made / "long" / "model", "--data", made / "planar.h5", "--no-mlflow", "--no-plots"],
            "export": ["--model", made / "long" / "model", "--format", "text"],
            "train": ["--data", made / "long.h5", *TINY_MLP]}[command]
    result = ikpipe(command, "planar3r", "mlp", "--out", out, *args)
    made_as = "sampled" if command == "train" else "trained"
    assert_refused(result, 2, f"was {made_as} for a different planar3r (kinematics hash {long[:12]}…, "
                              f"this robot {planar[:12]}…)", f"pass the robot file it was {made_as} for")
    assert snapshot(out) == {"old.txt": b"old output"}
    assert run_count(store) == runs


def test_the_variant_model_is_accepted_with_its_own_robot_file(made, tmp_path):
    result = ikpipe("export", made / "long.yaml", "mlp", "--model", made / "long" / "model", "--format", "text",
                    "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "out" / "text" / "verification.json").is_file()


def test_a_dataset_without_the_hash_is_refused_once(made, tmp_path, store):
    data = tmp_path / "old.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        del h5.attrs["kinematics_hash"]
    runs = run_count(store)
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    line = assert_refused(result, 2, "records no kinematics hash", "resample it with `ikpipe sample`")
    assert line.count("kinematics hash") == 1
    assert not (tmp_path / "out").exists() and run_count(store) == runs


@pytest.mark.parametrize("command", ["eval", "export"])
def test_a_model_without_the_hash_is_refused_once(command, made, tmp_path):
    model = tmp_path / "model"
    model.mkdir()
    doc = json.loads((made / "planar" / "model" / "model.json").read_text())
    del doc["kinematics_hash"]
    (model / "model.json").write_text(json.dumps(doc))
    (model / "arrays.npz").write_bytes((made / "planar" / "model" / "arrays.npz").read_bytes())
    extra = (["--data", made / "planar.h5", "--no-mlflow", "--no-plots"] if command == "eval"
             else ["--format", "text"])
    result = ikpipe(command, "planar3r", "mlp", "--model", model, "--out", tmp_path / "out", *extra)
    line = assert_refused(result, 2, "records no kinematics hash", "retrain it with `ikpipe train`")
    assert line.count("kinematics hash") == 1
    assert not (tmp_path / "out").exists()


# -- every split validated --------------------------------------------------------------------------

def tampered(made, tmp_path, split, field, value):
    data = tmp_path / "bad.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        h5[split][field][0] = value
    return data


@pytest.mark.parametrize("split, field, value", [
    ("train", "q", np.nan), ("val", "pinv", np.nan), ("val", "q", np.inf), ("test", "pinv", -np.inf),
    ("test", "pinv", 1e300), ("test", "q", 1e300),
    ("train", "pose", np.nan), ("val", "jacobian", np.nan), ("test", "jacobian", np.inf)])   # stored, not trained on
def test_a_non_finite_or_huge_value_in_any_split_is_refused_naming_it(split, field, value, made, tmp_path, store):
    data = tampered(made, tmp_path, split, field, value)
    runs = run_count(store)
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    assert_refused(result, 2, f"{split}/{field}", "not finite or larger than", "resample it")
    assert not (tmp_path / "out").exists() and run_count(store) == runs


@pytest.mark.parametrize("case", ["dtype", "shape"])
def test_a_split_of_the_wrong_dtype_or_shape_is_refused(case, made, tmp_path):
    data = tmp_path / "bad.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        values = h5["val/pinv"][()]
        del h5["val/pinv"]
        h5["val/pinv"] = values.astype(np.float32) if case == "dtype" else values[:, :, :1]
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    assert_refused(result, 2, "val/pinv", "float32" if case == "dtype" else "shape")
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def train_only(tmp_path_factory, store):
    data = tmp_path_factory.mktemp("split") / "train_only.h5"
    result = ikpipe("sample", "planar3r", "--n", 60, "--split", "1,0,0", "--out", data)
    assert result.exit_code == 0, result.output
    return data


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_trains_on_a_dataset_without_val_and_test(family, train_only, tmp_path):
    declared = FAMILIES[family].Hyper.model_fields
    extra = [a for key, value in QUICK.items() if key in declared for a in ("--set", f"{key}={value}")]
    if "spread_search" in declared:
        extra += ["--set", "spread_search=true"]
    result = ikpipe("train", "planar3r", family, "--data", train_only, "--out", tmp_path / "out", *extra)
    assert result.exit_code == 0, result.output
    assert result.output.count("empty val split: no early stopping") == 1
    assert result.output.count("empty test split: no test metrics") == 1
    assert ("no spread search" in result.output) == ("spread_search" in declared)
    metrics = json.loads((tmp_path / "out" / "train_metrics.json").read_text())
    assert metrics["val_mse"] is None and metrics["test_mse"] is None and metrics["test_max_abs"] is None
    assert math.isfinite(metrics["train_mse"])


# -- the one error path ----------------------------------------------------------------------------

def test_a_user_error_is_one_line_and_exit_2(tmp_path):
    result = ikpipe("export", "planar3r", "mlp", "--out", tmp_path / "out")
    assert_refused(result, 2, "error:", "give --model DIR")
    assert not (tmp_path / "out").exists()


@pytest.fixture
def broken_report(monkeypatch, tmp_path):
    """``ikpipe report`` raising what the test puts in ``raised[0]``; tracebacks go to tmp_path/tb."""
    import tempfile

    from ikpipe.stages import report

    raised = [ZeroDivisionError("boom")]

    def fail(*args, **kwargs):
        raise raised[0]

    monkeypatch.setattr(report, "write_report", fail)
    (tmp_path / "tb").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tb"))
    return raised


def test_an_internal_error_is_one_line_exit_1_with_the_traceback_in_a_file(broken_report, tmp_path):
    result = ikpipe("report", "--out", tmp_path / "reports", "--data-root", tmp_path)
    line = assert_refused(result, 1, "internal error (a bug): ZeroDivisionError: boom; traceback written to ")
    files = list((tmp_path / "tb").iterdir())
    assert len(files) == 1 and files[0].name.startswith("ikpipe-traceback-") and str(files[0]) in line
    text = files[0].read_text()
    assert text.startswith("Traceback (most recent call last)") and "ZeroDivisionError: boom" in text
    assert not (tmp_path / "reports").exists()


def test_debug_shows_the_traceback_instead(broken_report, tmp_path):
    result = ikpipe("--debug", "report", "--out", tmp_path / "reports", "--data-root", tmp_path)
    assert result.exit_code == 1
    assert "Traceback (most recent call last)" in result.output and "ZeroDivisionError: boom" in result.output
    assert "internal error (a bug)" in result.output
    assert list((tmp_path / "tb").iterdir()) == []


def test_ctrl_c_is_one_line_and_exit_130(broken_report, tmp_path):
    broken_report[0] = KeyboardInterrupt()
    result = ikpipe("report", "--out", tmp_path / "reports", "--data-root", tmp_path)
    assert_refused(result, 130, "interrupted")
    assert list((tmp_path / "tb").iterdir()) == []


# -- YAML limits and the robot schema --------------------------------------------------------------

JOINT = "{type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -90, max_deg: 90}"


def alias_bomb(levels: int = 9) -> str:
    """A robot file whose description is a billion-laughs bomb: 9 ** levels strings once expanded."""
    lines = ["  l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"  l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, levels)]
    return "name: planar3r\ndescription:\n" + "\n".join(lines) + f"\ntask: [x]\njoints: [{JOINT}]\n"


BAD_ROBOTS = {
    "alias bomb": (alias_bomb(), "once its aliases are expanded"),
    "deep nesting": ("name: a\ntask: [x]\ndescription: " + "[" * 1000 + "]" * 1000 + f"\njoints: [{JOINT}]\n",
                     "nesting deeper than 64 levels"),
    "too large": ("name: a\ntask: [x]\njoints: [" + JOINT + "]\ndescription: " + "x" * 1_100_000 + "\n",
                  "more than the 1,000,000 allowed"),
    "duplicate key": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1.0, a: 2.0, alpha_deg: 0, d: 0, "
                      "min_deg: -90, max_deg: 90}\n", "duplicate key 'a' (line 4)"),
    "quoted boolean": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, "
                       "continuous: 'false'}\n", "'continuous' must be true or false"),
    "mapping as unit": (f"name: a\nlength_unit: {{m: 1}}\ntask: [x]\njoints: [{JOINT}]\n",
                        "'length_unit' must be one of m, cm, mm, inch, ft"),
    "unknown unit": (f"name: a\nlength_unit: furlong\ntask: [x]\njoints: [{JOINT}]\n", "'length_unit'"),
    "huge link": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1.0e+9, alpha_deg: 0, d: 0, min_deg: -90, "
                  "max_deg: 90}\n", "'a' = 1000000000.0 is implausible (at most 100 m"),
    "huge link in mm": ("name: a\nlength_unit: mm\ntask: [x]\njoints:\n  - {type: revolute, a: 200000, "
                        "alpha_deg: 0, d: 0, min_deg: -90, max_deg: 90}\n", "(at most 100000 mm"),
    "huge limit": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -90, "
                   "max_deg: 1.0e+300}\n", "'max_deg' = 1e+300 is implausible"),
    "huge integer": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: " + "9" * 400 + ", alpha_deg: 0, d: 0, "
                     "min_deg: -90, max_deg: 90}\n", "'a' must be a finite number"),
    "path as name": (f"name: ../../evil\ntask: [x]\njoints: [{JOINT}]\n", "'name' must be a name such as planar3r"),
    "absolute path as name": (f"name: /tmp/x\ntask: [x]\njoints: [{JOINT}]\n", "'name' must be a name"),
    "number as name": (f"name: 123\ntask: [x]\njoints: [{JOINT}]\n", "'name' must be a name"),
    "misspelt field": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, "
                       "min_deg: -90, max_deg: 90, continous: true}\n", "unknown field 'continous'"),
    "mapping as description": (f"name: a\ndescription: {{a: 1}}\ntask: [x]\njoints: [{JOINT}]\n",
                               "'description' must be text"),
}


@pytest.mark.parametrize("case", sorted(BAD_ROBOTS))
def test_a_bad_robot_file_is_refused_fast_naming_the_key(case, tmp_path):
    body, message = BAD_ROBOTS[case]
    robot = tmp_path / "robot.yaml"
    robot.write_text(body)
    out = tmp_path / "data" / "x.h5"
    out.parent.mkdir()
    out.write_bytes(b"old dataset")
    tracemalloc.start()
    start = time.perf_counter()
    try:
        result = ikpipe("sample", robot, "--n", 10, "--out", out)
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_refused(result, 2, message)
    assert seconds < 1.0 and peak < 100e6, (seconds, peak)
    assert snapshot(out.parent) == {"x.h5": b"old dataset"}


def test_the_bundled_robots_pass_the_strict_schema():
    for name in ("planar3r", "titan2", "wam7"):
        robot = load_robot(name)
        assert robot.name == name and robot.length_unit in ("m", "inch")


# -- options and paths a probe of the CLI found accepted or crashing ---------------------------------

@pytest.mark.parametrize("args, needles", [
    (["sample", "planar3r", "--n", 60, "--seed", -1], ["seed must be a whole number from 0 to 2**63 - 1, got -1"]),
    (["sample", "planar3r", "--n", 60, "--seed", 2**70], ["seed must be a whole number"]),
    (["sample", "planar3r", "--n", 60, "--damping", 1e300], ["damping λ must be a number from 0 to 1e+06"]),
    (["sample", "planar3r", "--n", 60, "--region", "{radius: 0.8}", "--corners"], ["--corners cannot be used"]),
    (["export-dls", "planar3r", "--damping", 1e300], ["damping λ must be a number from 0 to 1e+06"]),
    (["export-dls", "planar3r", "--n-verify", 10], ["--n-verify must be between 1,000"]),
    (["export", "planar3r", "mlp", "--model", "{made}/planar/model", "--format", ""], ["--format is empty"]),
    (["export", "planar3r", "mlp", "--model", "{made}/planar/model", "--format", "text", "--onnx-dtype", "float16"],
     ["--onnx-dtype must be float32 or float64, got 'float16'"]),
    (["export", "planar3r", "mlp", "--model", "{made}/planar/model", "--seed", -1], ["--seed must be a whole number"]),
    (["export", "planar3r", "mlp", "--model", "{made}/planar/model", "--out-is-model"],
     ["overlaps the model folder"]),
])
def test_bad_options_are_refused_before_any_work(made, tmp_path, args, needles):
    args = [str(a).replace("{made}", str(made)) for a in args]
    out = made / "planar" / "model" if "--out-is-model" in args else tmp_path / "out"
    args = [a for a in args if a != "--out-is-model"] + ["--out", out]
    before = snapshot(made)
    assert_refused(ikpipe(*args), 2, *needles)
    assert snapshot(made) == before and not (tmp_path / "out").exists()


def test_sample_refuses_to_write_over_its_robot_file(tmp_path):
    robot = tmp_path / "arm.yaml"
    robot.write_text(PLANAR_TEXT)
    assert_refused(ikpipe("sample", robot, "--n", 60, "--out", robot), 2, "overlaps the robot file")
    assert robot.read_text() == PLANAR_TEXT


def test_an_output_folder_that_allows_no_new_files_is_a_user_error(made):
    result = ikpipe("train", "planar3r", "grnn", "--data", made / "planar.h5", "--out", "/proc/ikpipe-out")
    assert_refused(result, 2, "cannot create files in /proc", "choose a writable path")


def test_a_tracking_uri_at_a_file_that_is_no_database_is_refused(made, monkeypatch, tmp_path):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{made / 'planar.h5'}")
    before = (made / "planar.h5").read_bytes()
    result = ikpipe("train", "planar3r", "grnn", "--data", made / "planar.h5", "--out", tmp_path / "g")
    assert_refused(result, 2, "is not an SQLite database")
    assert (made / "planar.h5").read_bytes() == before and not (tmp_path / "g").exists()


def test_a_folder_given_as_the_dls_reference_is_called_a_folder(made, tmp_path):
    result = ikpipe("eval", "planar3r", "mlp", "--model", made / "planar" / "model", "--data", made / "planar.h5",
                    "--reference", made, "--out", tmp_path / "ev", "--no-mlflow", "--no-plots")
    assert_refused(result, 2, f"--reference {made} is a folder; give the reference.h5")
    assert not (tmp_path / "ev").exists()


def test_onnx_for_a_family_without_a_graph_is_refused_before_any_other_format_is_built(made, tmp_path, monkeypatch):
    result = ikpipe("train", "planar3r", "grnn", "--data", made / "planar.h5", "--out", tmp_path / "grnn")
    assert result.exit_code == 0, result.output
    monkeypatch.setattr(text_export, "build", lambda model: pytest.fail("the text export was built first"))
    result = ikpipe("export", "planar3r", "grnn", "--model", tmp_path / "grnn" / "model", "--format", "text,onnx",
                    "--out", tmp_path / "e")
    assert_refused(result, 2, "ONNX export not supported for grnn yet")
    assert not (tmp_path / "e").exists()


def test_a_dataset_given_as_the_dls_reference_is_refused(made, tmp_path):
    result = ikpipe("eval", "planar3r", "mlp", "--model", made / "planar" / "model", "--data", made / "planar.h5",
                    "--reference", made / "planar.h5", "--out", tmp_path / "ev", "--no-mlflow", "--no-plots")
    assert_refused(result, 2, "is not a DLS reference")
    assert not (tmp_path / "ev").exists()


@pytest.mark.parametrize("metrics, needle", [([1, 2], "is not a JSON object of metrics"),
                                             ({"circle.open.pos_err_max": float("nan")}, "not a finite number")])
def test_report_refuses_malformed_metrics_and_writes_nothing(tmp_path, metrics, needle):
    folder = tmp_path / "data" / "planar3r" / "grnn" / "eval"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(metrics))
    assert_refused(ikpipe("report", "--data-root", tmp_path / "data", "--out", tmp_path / "r"), 2, needle)
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


@pytest.mark.parametrize("args, needle", [(["sample", "planar3r", "--n", "abc"], "Invalid value for '--n'"),
                                          (["sample"], "Missing argument 'robot'"),
                                          (["train", "planar3r", "mlp", "--bogus", "1"], "No such option: --bogus")])
def test_a_usage_error_of_the_program_is_one_line_and_exit_2(args, needle):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "ikpipe", *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0] and "--help" in lines[0], done.stderr


def test_a_folder_or_a_binary_file_where_a_file_is_expected_is_named_as_such(made, tmp_path):
    assert_refused(ikpipe("sample", tmp_path, "--n", 60, "--out", tmp_path / "d.h5"), 2, "is a folder")
    assert_refused(ikpipe("sample", made / "planar.h5", "--n", 60, "--out", tmp_path / "d.h5"), 2,
                   "is not a text (UTF-8) file")
    assert_refused(ikpipe("train", "planar3r", "grnn", "--data", tmp_path, "--out", tmp_path / "g"), 2, "is a folder")
    assert_refused(ikpipe("train", "planar3r", "grnn", "--data", made / "planar.h5", "--params", made / "planar.h5",
                          "--out", tmp_path / "g"), 2, "is not a text (UTF-8) file")


@pytest.mark.parametrize("old, new", [("a: 1.0,", "a: 0,"), ("task: [x, y]", "task: [x, y, z]")])
def test_a_robot_whose_joints_cannot_move_every_task_row_is_refused(tmp_path, old, new):
    assert old in PLANAR_TEXT
    robot = tmp_path / "flat.yaml"
    robot.write_text(PLANAR_TEXT.replace(old, new))
    assert_refused(ikpipe("sample", robot, "--n", 60, "--out", tmp_path / "d.h5"), 2, "rank-deficient",
                   "check the link lengths")
    assert not (tmp_path / "d.h5").exists()


def test_eval_refuses_an_output_over_its_inputs_before_tracking(made, tmp_path):
    model = made / "planar" / "model"
    before = snapshot(made)
    for out, needle in ((model, "overlaps the model folder"), (made / "planar.h5", "overlaps the dataset")):
        result = ikpipe("eval", "planar3r", "mlp", "--model", model, "--data", made / "planar.h5", "--out", out,
                        "--no-mlflow", "--no-plots")
        assert_refused(result, 2, needle)
    (tmp_path / "file").write_text("x")
    result = ikpipe("eval", "planar3r", "mlp", "--model", model, "--data", made / "planar.h5", "--out",
                    tmp_path / "file", "--no-mlflow", "--no-plots")
    assert_refused(result, 2, "output folder", "is a file")
    assert snapshot(made) == before


# -- URDF robots that are no tree ------------------------------------------------------------------

PLANAR_URDF = (Path(package.__file__).parent / "robots" / "planar3r.urdf").read_text()
NOT_A_TREE = {   # the edit of planar3r.urdf, and what the refusal names
    "joint1 under link3": (('<parent link="base_link"/>', '<parent link="link3"/>'),
                           ["link 'link1' is its own ancestor", "'link1' -> 'link2' -> 'link3' -> 'link1'",
                            "joints 'joint2', 'joint3', 'joint1'", "kinematic loop"]),
    "joint3 its own child": (('<parent link="link2"/>', '<parent link="link3"/>'),
                             ["link 'link3' is its own ancestor", "joints 'joint3'", "kinematic loop"]),
    "link2 with two parents": (('<child link="tool"/>', '<child link="link2"/>'),
                               ["link 'link2' is the child of two joints ('joint2' and 'tool_joint')"]),
}


def _memory_limit():
    # a reader that never stops walking the loop must fail the test, not take the machine's memory
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


@pytest.mark.parametrize("command", ["robot", "sample"])
@pytest.mark.parametrize("case", sorted(NOT_A_TREE))
def test_a_urdf_that_is_no_tree_is_refused_at_once_naming_the_loop(case, command, tmp_path, store):
    (old, new), needles = NOT_A_TREE[case]
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(PLANAR_URDF.replace(old, new, 1))
    out = tmp_path / ("arm.yaml" if command == "robot" else "d.h5")
    args = ["robot", urdf, "--tip", "tool", "--out", out] if command == "robot" else \
        ["sample", urdf, "--tip", "tool", "--n", 50, "--out", out]
    runs = run_count(store)
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "ikpipe", *map(str, args)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, preexec_fn=_memory_limit,
                          env={**os.environ, "PYTHONPATH": str(Path(package.__file__).parent.parent)})
    assert time.monotonic() - start < 60
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"error: URDF {urdf}: ")
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.urdf"] and run_count(store) == runs


# -- bad input that used to end as a bug (exit 1) ----------------------------------------------------

def run_statuses(uri: str) -> dict[str, str]:
    client = MlflowClient(tracking_uri=uri)
    return {r.info.run_id: r.info.status for e in client.search_experiments()
            for r in client.search_runs([e.experiment_id])}


@pytest.mark.parametrize("family", ["mlp", "anfis", "fuzzy_ga"])
def test_a_dataset_of_one_sample_is_refused_saying_how_many_the_family_needs(family, tmp_path, store):
    data = tmp_path / "d.h5"
    result = ikpipe("sample", "planar3r", "--n", 1, "--no-corners", "--out", data)
    assert result.exit_code == 0, result.output
    before = run_statuses(store)
    result = ikpipe("train", "planar3r", family, "--data", data, "--out", tmp_path / "m")
    assert_refused(result, 2, f"dataset {data} has 1 sample(s) in its train split",
                   f"{family} needs at least 2 training samples", "sample more configurations")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"] and run_statuses(store) == before


@pytest.mark.parametrize("command", ["eval", "export"])
def test_a_model_whose_weight_matrix_has_the_wrong_shape_is_refused_naming_the_array(command, made, tmp_path,
                                                                                     store):
    model = tmp_path / "model"
    model.mkdir()
    for name in ("model.json", "arrays.npz"):
        (model / name).write_bytes((made / "planar" / "model" / name).read_bytes())
    with np.load(model / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    assert arrays["g0.weights.1"].shape == (3, 4)      # hidden=[4]: 4 neurons → J† column 1's 3 elements
    arrays["g0.weights.1"] = np.zeros((3, 3))
    np.savez(model / "arrays.npz", **arrays)
    before = run_statuses(store)
    extra = ["--data", made / "planar.h5"] if command == "eval" else []
    result = ikpipe(command, "planar3r", "mlp", "--model", model, "--out", tmp_path / "out", *extra)
    assert_refused(result, 2, f"model folder {model} is damaged", "array g0.weights.1 of arrays.npz",
                   "(3, 3)", "(3, 4)", "retrain")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"] and run_statuses(store) == before


def test_a_dataset_that_declares_1e11_rows_is_refused_before_reading(made, tmp_path, store):
    data = tmp_path / "huge.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    rows = 10**11
    with h5py.File(data, "a") as h5:   # chunked and never written: a small file that claims 2.4 TB of q
        for key, width in (("q", (3,)), ("pose", (4, 4)), ("jacobian", (2, 3)), ("pinv", (3, 2))):
            del h5["train"][key]
            h5["train"].create_dataset(key, shape=(rows, *width), dtype="f8", chunks=(1024, *width))
    before = run_statuses(store)
    tracemalloc.start()
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    line = assert_refused(result, 2, f"reading dataset {data}: train/q ({rows:,} rows) needs about "
                                     f"{8 * 3 * rows / 1e12:.3g} TB of memory", "it is damaged")
    assert "IKPIPE_IGNORE_RESOURCE_LIMITS=1" in line and peak < 200e6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["huge.h5"] and run_statuses(store) == before


def test_reading_a_split_needs_little_more_memory_than_its_arrays(made, tmp_path):
    # the memory bound counts the arrays read; the finite check's whole-array temporaries (|x| and a
    # mask, about 1.1x more) ran out of memory under a ulimit -v the bound had passed
    from ikpipe.dataset import read_split

    N = 1_000_000
    data = tmp_path / "big.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        for key in ("q", "pose", "jacobian", "pinv"):
            rows = h5["train"][key][()]
            del h5["train"][key]
            h5["train"][key] = np.tile(rows, (N // len(rows) + 1,) + (1,) * (rows.ndim - 1))[:N]
    tracemalloc.start()
    arrays = read_split(data, "train", ("q", "pinv"))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    kept = sum(a.nbytes for a in arrays.values())
    # beyond the arrays: one row block of a field checked and dropped (pose: 2**16 rows of 16 values,
    # its |x| and mask, 18 MB), however many rows the split has
    assert kept == N * 9 * 8 and peak - kept < 24e6, (peak, kept)


@pytest.mark.parametrize("chunks", [True, False])
def test_a_dataset_whose_rows_were_never_written_is_refused_before_reading(chunks, made, tmp_path, store):
    # 3e7 rows fit in memory, so the bound above passes them; HDF5 would read its fill value, zeros
    data = tmp_path / "empty.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    rows = 3 * 10**7
    with h5py.File(data, "a") as h5:
        for key, width in (("q", (3,)), ("pose", (4, 4)), ("jacobian", (2, 3)), ("pinv", (3, 2))):
            del h5["train"][key]
            h5["train"].create_dataset(key, shape=(rows, *width), dtype="f8",
                                       chunks=(1024, *width) if chunks else None)
        if chunks:
            h5["train"]["q"][:1024] = 0.5   # one chunk of 29,297 written
    assert data.stat().st_size < 1e6
    before = run_statuses(store)
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    assert_refused(result, 2, f"dataset {data}: train/q declares {rows:,} rows, part of which were never "
                              "written; it is incomplete or damaged: resample it with `ikpipe sample`")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.h5"] and run_statuses(store) == before


@pytest.mark.parametrize("too_long", ["name", "path"])
@pytest.mark.parametrize("command", ["sample", "robot", "train", "eval", "export", "sweep", "region"])
def test_an_output_name_or_path_too_long_for_the_file_system_is_refused_before_any_work(command, too_long, made,
                                                                                        tmp_path, store):
    # the first write failed with ENAMETOOLONG (exit 1), after the fit or the sampling
    out = tmp_path / ("x" * 300) if too_long == "name" else tmp_path.joinpath(*["y" * 200] * 25)
    (tmp_path / "space.yaml").write_text("spread: {kind: loguniform, low: 0.05, high: 0.5}\nspread_search: false\n")
    args = {"sample": ["sample", "planar3r", "--n", 10, "--out", out],
            "robot": ["robot", "planar3r", "--out", out],
            "train": ["train", "planar3r", "mlp", "--data", made / "planar.h5", "--out", out, *TINY_MLP],
            "eval": ["eval-dls", "planar3r", "--data", made / "planar.h5", "--out", out],
            "export": ["export", "planar3r", "mlp", "--model", made / "planar" / "model", "--out", out],
            "sweep": ["sweep", "planar3r", "grnn", "--space", tmp_path / "space.yaml", "--trials", 2, "--data",
                      made / "planar.h5", "--out", out],
            "region": ["region", "planar3r", "--figure", out]}[command]
    before = run_statuses(store)
    result = ikpipe(*args)
    needle = "has a name of 300 bytes; give names of at most" if too_long == "name" else \
        " bytes long; give one shorter than 3,841 bytes"   # of --out or of the folder or file it holds
    assert_refused(result, 2, "output path ", needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["space.yaml"] and run_statuses(store) == before


@pytest.mark.parametrize("command", ["train", "eval"])
def test_a_dataset_of_a_newer_format_version_is_refused_with_upgrade_ikpipe(command, made, tmp_path, store):
    data = tmp_path / "new.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        h5.attrs["format_version"] = 99
    args = (["--data", data, *TINY_MLP] if command == "train" else
            ["--model", made / "planar" / "model", "--data", data])
    before = run_statuses(store)
    result = ikpipe(command, "planar3r", "mlp", "--out", tmp_path / "out", *args)
    assert_refused(result, 2, f"dataset {data} has format version 99", "this ikpipe's 2", "upgrade ikpipe")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.h5"] and run_statuses(store) == before


@pytest.mark.parametrize("family, setting", [("anfis", "step_increase=.inf"), ("anfis", "ridge=.nan"),
                                             ("mlp", "goal=.inf"), ("rbf", "regularization=.nan")])
def test_a_non_finite_hyper_parameter_is_refused_naming_it(family, setting, made, tmp_path, store):
    before = run_statuses(store)
    result = ikpipe("train", "planar3r", family, "--data", made / "planar.h5", "--out", tmp_path / "out",
                    "--set", setting)
    key = setting.split("=")[0]
    assert_refused(result, 2, f"{family}: {key}: Input should be", f"got {setting.split('=')[1].lstrip('.')}")
    assert not (tmp_path / "out").exists() and run_statuses(store) == before


@pytest.mark.parametrize("setting, needle", [
    ("step_size=.inf", "step_size: Input should be less than or equal to 2, got inf"),
    ("step_size=1e308", "step_size: Input should be less than or equal to 2, got 1e+308"),
    ("step_size=true", "step_size: Input should be a valid number, got True"),
    ("fcm_exponent=true", "fcm_exponent: Input should be a valid number, got True"),
    ("fcm_exponent=1", "fcm_exponent: Input should be greater than 1, got 1"),
    ("step_decrease=1.5", "step_decrease: Input should be less than or equal to 1, got 1.5"),
    ("step_increase=0.5", "step_increase: Input should be greater than or equal to 1, got 0.5"),
])
def test_anfis_step_settings_outside_their_range_are_refused_before_any_run(setting, needle, made, tmp_path, store):
    # a step of 1e308 moved the premise out of every input (a 100 s fit of NaN warnings); true was taken as 1
    before = run_statuses(store)
    result = ikpipe("train", "planar3r", "anfis", "--data", made / "planar.h5", "--out", tmp_path / "out",
                    "--set", setting)
    assert_refused(result, 2, f"anfis: {needle}")
    assert not (tmp_path / "out").exists() and run_statuses(store) == before


@pytest.mark.parametrize("args, needle", [
    (["--trials", "2", "--seed", "-1"], "--seed must be a whole number from 0 to 2**32 - 1, got -1"),
    (["--trials", "2", "--seed", str(2**32)], f"--seed must be a whole number from 0 to 2**32 - 1, got {2**32}"),
    ([], "give --trials N, the number of trials to run"),
])
def test_a_sweep_with_a_bad_seed_or_no_trials_is_refused_before_any_run(args, needle, made, tmp_path, store):
    (tmp_path / "space.yaml").write_text("spread: {kind: loguniform, low: 0.05, high: 0.5}\nspread_search: false\n")
    before = run_statuses(store)
    result = ikpipe("sweep", "planar3r", "grnn", "--space", tmp_path / "space.yaml", "--data", made / "planar.h5",
                    "--out", tmp_path / "best.yaml", *args)
    line = assert_refused(result, 2, needle)
    assert "None" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["space.yaml"] and run_statuses(store) == before


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_familys_arrays_are_checked_on_load_naming_the_damaged_one(family, made, tmp_path):
    from ikpipe.models import load_model
    from ikpipe.fitting import split_arrays

    robot = load_robot("planar3r")
    declared = FAMILIES[family].Hyper.model_fields
    hyper = {key: json.loads(value) for key, value in QUICK.items() if key in declared}
    model = FAMILIES[family](**hyper).fit(*split_arrays(made / "planar.h5", robot)["train"], robot=robot)
    model.save(tmp_path / "model")
    load_model(tmp_path / "model")                     # as saved: every shape fits
    with np.load(tmp_path / "model" / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    key = max((k for k in arrays if not k.endswith(("_min", "_max"))), key=lambda k: arrays[k].size)
    shape = arrays[key].shape
    arrays[key] = arrays[key][..., :-1]               # one column fewer
    np.savez(tmp_path / "model" / "arrays.npz", **arrays)
    with pytest.raises(IkpipeError, match=rf"damaged: array {re.escape(key)} of arrays.npz has shape "
                                          rf"{re.escape(str(arrays[key].shape))}, not the {re.escape(str(shape))}"):
        load_model(tmp_path / "model")


@pytest.mark.parametrize("value", [np.nan, np.inf, "U", "complex", "float16", "bool"])
def test_a_model_folder_whose_weights_hold_nan_is_refused_by_eval_and_export_alike(value, made, tmp_path, store):
    # eval tracked every path with NaN joint rates (a "result") where export refused the same folder;
    # string weights failed in numpy's matmul (exit 1), complex, float16 and bool ones were used
    model = tmp_path / "model"
    shutil.copytree(made / "planar" / "model", model)
    with np.load(model / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    key = max(arrays, key=lambda k: arrays[k].size)
    if isinstance(value, str):
        arrays[key] = arrays[key].astype(value)
        fact = f"holds {arrays[key].dtype} values, not float64"
    else:
        arrays[key] = arrays[key].copy()
        arrays[key].flat[0] = value
        fact = "holds NaN or infinite values"
    np.savez(model / "arrays.npz", **arrays)
    before = run_statuses(store)
    for command, *data in (("eval", "--data", made / "planar.h5"), ("export",)):
        out = tmp_path / command
        result = ikpipe(command, "planar3r", "mlp", "--model", model, *data, "--out", out)
        assert_refused(result, 2, f"model folder {model} is damaged: array {key} of arrays.npz {fact}",
                       "retrain with ikpipe train")
        assert not out.exists()
    assert run_statuses(store) == before


def test_eval_refuses_to_replace_a_folder_that_holds_more_than_an_evaluation(made, tmp_path):
    # eval swaps its whole output folder: `--out .` must not take the user's files with it
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "metrics.json").write_text("{}")
    result = ikpipe("eval-dls", "planar3r", "--data", made / "planar.h5", "--out", tmp_path, "--no-mlflow")
    assert_refused(result, 2, f"--out {tmp_path} holds files that are no evaluation's (notes.txt)",
                   "give a new or empty folder")
    assert snapshot(tmp_path) == {"metrics.json": b"{}", "notes.txt": b"mine"}


# -- every file read has a size limit ----------------------------------------------------------------

def _endless_inputs(made, folder: Path, endless: Path) -> dict:
    """name → (arguments of a command reading ``endless`` as that input, what the message calls it)."""
    model = folder / "model"
    model.mkdir()
    (model / "arrays.npz").write_bytes((made / "planar" / "model" / "arrays.npz").read_bytes())
    (model / "model.json").symlink_to(endless)
    evaluation = folder / "root" / "planar3r" / "mlp" / "eval"
    evaluation.mkdir(parents=True)
    (evaluation / "metrics.json").symlink_to(endless)
    (folder / "arm.yaml").symlink_to(endless)
    (folder / "arm.urdf").symlink_to(endless)
    out = folder / "out"
    return {
        "--params": (["sample", "planar3r", "--n", 10, "--params", endless, "--out", out], f"params file {endless}"),
        "--space": (["sweep", "planar3r", "grnn", "--space", endless, "--trials", 1, "--data", made / "planar.h5",
                     "--out", out], f"space file {endless}"),
        "preset": (["preset", endless, "--params", Path(package.__file__).parent.parent / "params.yaml"],
                   f"PRESET {endless}"),
        "robot yaml": (["sample", folder / "arm.yaml", "--n", 10, "--out", out], f"robot file {folder / 'arm.yaml'}"),
        "urdf": (["robot", folder / "arm.urdf", "--tip", "tool", "--out", out], f"URDF {folder / 'arm.urdf'}"),
        "model.json": (["export", "planar3r", "mlp", "--model", model, "--format", "text", "--out", out],
                       f"model file {model / 'model.json'}"),
        "metrics.json": (["report", "--data-root", folder / "root", "--out", out],
                         f"evaluation {evaluation / 'metrics.json'}"),
    }


ENDLESS = ["--params", "--space", "preset", "robot yaml", "urdf", "model.json", "metrics.json"]


def _run_limited(args, cwd):
    return subprocess.run([sys.executable, "-m", "ikpipe", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=60, preexec_fn=_memory_limit,
                          env={**os.environ, "PYTHONPATH": str(Path(package.__file__).parent.parent)})


@pytest.mark.parametrize("case", ENDLESS)
def test_an_input_that_is_dev_zero_is_refused_naming_it_and_its_limit(case, made, tmp_path, store):
    work = tmp_path / "work"
    work.mkdir()
    args, what = _endless_inputs(made, work, Path("/dev/zero"))[case]
    before, runs = snapshot(work), run_count(store)
    proc = _run_limited(args, tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(f"error: {what} is a character device, not a regular file"), lines[0]
    assert re.search(r"of at most [0-9,]+ bytes$", lines[0]), lines[0]
    assert snapshot(work) == before and not (work / "out").exists() and run_count(store) == runs


def test_a_named_pipe_as_params_is_refused_at_once_not_waited_on(tmp_path, store):
    fifo = tmp_path / "params.yaml"
    os.mkfifo(fifo)
    proc = _run_limited(["sample", "planar3r", "--n", 10, "--params", fifo, "--out", tmp_path / "d.h5"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (f"error: params file {fifo} is a named pipe, not a regular file (its reading "
                                   "might never end); give a regular file of at most 1,000,000 bytes")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_a_file_longer_than_its_stat_says_is_read_only_to_its_limit():
    from ikpipe.fileio import read_bounded

    status = Path("/proc/self/status")
    assert status.stat().st_size == 0 and len(status.read_bytes()) > 100   # the kernel reports no size
    with pytest.raises(IkpipeError, match=r"^status file /proc/self/status: more than 100 bytes, more than the "
                                          r"100 allowed; give a smaller file$"):
        read_bounded(status, "status file", 100, kind="a small file")


def test_a_model_json_above_the_limit_is_refused_before_it_is_parsed(made, tmp_path, store, monkeypatch):
    from ikpipe.fileio import bounded

    model = made / "planar" / "model"
    size = (model / "model.json").stat().st_size
    monkeypatch.setattr(bounded, "MAX_JSON_BYTES", size - 1)
    runs = run_count(store)
    result = ikpipe("export", "planar3r", "mlp", "--model", model, "--format", "text", "--out", tmp_path / "out")
    assert_refused(result, 2, f"model file {model / 'model.json'}: {size:,} bytes, more than the {size - 1:,} "
                              "allowed; give a smaller file")
    assert list(tmp_path.iterdir()) == [] and run_count(store) == runs


def test_a_metrics_json_above_the_limit_is_refused_by_report(tmp_path, monkeypatch):
    from ikpipe.fileio import bounded

    evaluation = tmp_path / "root" / "planar3r" / "mlp" / "eval"
    evaluation.mkdir(parents=True)
    (evaluation / "metrics.json").write_text(json.dumps({"circle.open.pos_err_max": 0.01}) + " " * 5000)
    monkeypatch.setattr(bounded, "MAX_JSON_BYTES", 4096)
    result = ikpipe("report", "--data-root", tmp_path / "root", "--out", tmp_path / "reports")
    size = (evaluation / "metrics.json").stat().st_size
    assert_refused(result, 2, f"evaluation {evaluation / 'metrics.json'}: {size:,} bytes, more than the 4,096 allowed")
    assert not (tmp_path / "reports").exists()


def test_a_dataset_whose_attributes_hold_megabytes_is_refused_before_they_are_read(made, tmp_path, store):
    data = tmp_path / "d.h5"
    data.write_bytes((made / "planar.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        h5.attrs["description"] = "x" * 5_000_000     # a variable-length string: HDF5 reports 16 bytes for it
    before, runs = data.read_bytes(), run_count(store)
    result = ikpipe("train", "planar3r", "mlp", "--data", data, "--out", tmp_path / "out", *TINY_MLP)
    line = assert_refused(result, 2, f"dataset {data}: its attributes may hold", "more than the 4,000,000 allowed",
                          "resample it with `ikpipe sample`")
    held = int(re.search(r"may hold ([0-9,]+) bytes", line).group(1).replace(",", ""))
    assert 5_000_000 <= held < 5_100_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"] and data.read_bytes() == before
    assert run_count(store) == runs


def test_an_npz_member_whose_header_claims_terabytes_is_refused_before_allocating(made, tmp_path, store):
    import zipfile

    model = tmp_path / "model"
    model.mkdir()
    (model / "model.json").write_bytes((made / "planar" / "model" / "model.json").read_bytes())
    with np.load(made / "planar" / "model" / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    np.savez(model / "arrays.npz", **arrays)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)})
    with zipfile.ZipFile(model / "arrays.npz", "a") as archive:    # 8 TB declared in a few hundred bytes
        archive.writestr("huge.npy", header.getvalue() + bytes(64))
    runs = run_count(store)
    result = ikpipe("export", "planar3r", "mlp", "--model", model, "--format", "text", "--out", tmp_path / "out")
    assert_refused(result, 2, f"model arrays {model / 'arrays.npz'}: member huge.npy claims an array of "
                              "8,000,000,000,000 bytes (1000000, 1000000)", "retrain with ikpipe train")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"] and run_count(store) == runs


# -- `ikpipe preset` prints arguments that cannot be split --------------------------------------------

SMOKE_PRESET = (Path(package.__file__).parent.parent / "params" / "smoke.yaml").read_text()


@pytest.mark.parametrize("edit, needle", [
    (("trainer: lm", 'trainer: "lm\\n--temp\\n--set-param=sample.planar3r.n=999"'),
     "preset: train.mlp.trainer holds 'lm\\n--temp\\n--set-param=sample.planar3r.n=999', text with a line break"),
    (("trainer: lm", 'trainer: "lm\\r--temp"'), "preset: train.mlp.trainer holds 'lm\\r--temp', text with a line"),
    (("trainer: lm", 'trainer: "lm\\u2028--temp"'), "preset: train.mlp.trainer holds 'lm\\u2028--temp'"),
    (("hidden: [8]", 'hidden: [8]\n    "x\\n--temp": 1'),
     "preset: key 'x\\n--temp' under train.mlp in the preset is not a name a --set-param override can give"),
    (("hidden: [8]", 'hidden: [8]\n    "a=1,b": 1'), "preset: key 'a=1,b' under train.mlp in the preset is not"),
], ids=["newline", "carriage return", "line separator", "key with a newline", "key with override grammar"])
def test_a_preset_value_or_key_that_would_split_the_printed_arguments_is_refused(edit, needle, tmp_path):
    old, new = edit
    assert old in SMOKE_PRESET
    preset = tmp_path / "p.yaml"
    preset.write_text(SMOKE_PRESET.replace(old, new, 1))
    result = ikpipe("preset", preset, "--params", Path(package.__file__).parent.parent / "params.yaml")
    line = assert_refused(result, 2, needle)
    assert "--set-param=" not in result.output.replace(line, "")      # no argument printed before the refusal
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]


def test_the_injection_repro_hands_xargs_nothing(tmp_path):
    preset = tmp_path / "p.yaml"
    preset.write_text(SMOKE_PRESET.replace("trainer: lm", 'trainer: "lm\\n--temp\\n--set-param=sample.planar3r.n=999"'))
    env = {**os.environ, "PYTHONPATH": str(Path(package.__file__).parent.parent)}
    shell = (f"{sys.executable} -m ikpipe preset {preset} --params {Path(package.__file__).parent.parent}/params.yaml "
             "| xargs -r -d '\\n' printf '<%s>\\n'; echo \"status ${PIPESTATUS[0]}\"")
    proc = subprocess.run(["bash", "-c", shell], capture_output=True, text=True, timeout=60, env=env)
    assert proc.stdout == "status 2\n", proc.stdout          # xargs ran nothing: no argument reached it
    assert proc.stderr.count("\n") == 1 and "train.mlp.trainer holds" in proc.stderr


# -- report folder names as MLflow experiment names ---------------------------------------------------

@pytest.mark.parametrize("folder", ["my arm", "arm'1", "-arm", "ärm", "a" * 65])
def test_report_mlflow_refuses_a_robot_folder_that_is_no_robot_name(folder, tmp_path, store):
    metrics = json.dumps({"circle.open.pos_err_max": 0.01, "circle.closed.pos_err_max": 0.001})
    for robot in ("planar3r", folder):
        evaluation = tmp_path / "data" / robot / "mlp" / "eval"
        evaluation.mkdir(parents=True)
        (evaluation / "metrics.json").write_text(metrics)
    experiments = [e.name for e in MlflowClient(tracking_uri=store).search_experiments()]
    runs = run_count(store)
    result = ikpipe("report", "--data-root", tmp_path / "data", "--out", tmp_path / "reports", "--mlflow")
    assert_refused(result, 2, f"--mlflow: folder {tmp_path / 'data' / folder} would name an MLflow experiment",
                   f"{folder!r} is not a robot name", "rename the folder after its robot, or leave out --mlflow")
    assert not (tmp_path / "reports").exists()
    assert [e.name for e in MlflowClient(tracking_uri=store).search_experiments()] == experiments
    assert run_count(store) == runs
    result = ikpipe("report", "--data-root", tmp_path / "data", "--out", tmp_path / "reports")   # no MLflow: as ever
    assert result.exit_code == 0, result.output
