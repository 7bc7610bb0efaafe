"""Bad inputs through the command line: each refused with its exit code and one line naming the
problem, nothing new or partial on disk and the old outputs intact. Covers the robot identity (the
kinematics hash), the validation of every dataset split, empty val/test splits, the one error path
of the CLI (user error 2, bug 1, Ctrl-C 130) and the limits of the YAML loader and robot schema."""

import json
import math
import time
import tracemalloc

import h5py
import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

from ikpipe.cli import app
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
    ("test", "pinv", 1e300), ("test", "q", 1e300)])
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
    declared = FAMILIES[family].hyper_defaults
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
    (["export", "planar3r", "dls", "--damping", 1e300], ["damping λ must be a number from 0 to 1e+06"]),
    (["export", "planar3r", "dls", "--format", ""], ["--format is empty"]),
    (["export", "planar3r", "mlp", "--model", "{made}/planar/model", "--damping", 0.1],
     ["--damping applies to the dls family only"]),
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
