"""`ikpipe train`: model folder, train metrics and an MLflow run from an empty folder; bad input →
one message, exit 2, nothing written and no MLflow run."""

import json
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.dataset import read_split
from ikpipe.fileio import file_sha256
from ikpipe.kinematics import load_robot
from ikpipe.models import FAMILIES, load_model

runner = CliRunner()
TINY_MLP = ["--set", "hidden=[4]", "--set", "epochs=3"]
# small settings for whichever of these keys a family declares (keeps every family's run short)
QUICK = {"hidden": "[4]", "epochs": "2", "n_mfs": "2", "n_rules": "3", "generations": "2",
         "num_generations": "2", "population": "4", "parents": "2", "population_size": "4", "sol_per_pop": "4",
         "max_neurons": "20"}


def mlflow_model_files(uri: str, folder: Path) -> set[str]:
    """The files of the MLflow Model at ``uri`` (MLFLOW_TRACKING_URI's store), downloaded into ``folder``,
    relative to it."""
    import mlflow.artifacts

    local = Path(mlflow.artifacts.download_artifacts(uri, dst_path=str(folder)))
    return {p.relative_to(folder).as_posix() for p in local.rglob("*") if p.is_file()}


def ikpipe(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    for robot, n in (("planar3r", 120), ("titan2", 40)):
        result = ikpipe("sample", robot, "--n", n, "--seed", 1, "--out", folder / f"{robot}.h5")
        assert result.exit_code == 0, result.output
    return folder


@pytest.fixture(scope="module")
def empty_folder_run(datasets, tmp_path_factory):
    """`ikpipe train` started in an empty folder with no MLFLOW_TRACKING_URI: (folder, result)."""
    folder = tmp_path_factory.mktemp("empty")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MLFLOW_TRACKING_URI", raising=False)
        mp.chdir(folder)
        result = ikpipe("train", "planar3r", "mlp", "--data", datasets / "planar3r.h5", "--out", "run", *TINY_MLP)
    return folder, result


@pytest.fixture(scope="module")
def shared_store(empty_folder_run):
    """The first run's SQLite store, reused by later tests (creating its tables takes seconds)."""
    return f"sqlite:///{empty_folder_run[0] / 'mlflow.db'}"


def test_train_from_an_empty_folder_writes_model_metrics_and_an_mlflow_run(datasets, empty_folder_run, monkeypatch):
    tmp_path, result = empty_folder_run
    data = datasets / "planar3r.h5"
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mlartifacts", "mlflow.db", "run"]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["mlflow_run.json", "model", "train_metrics.json"]
    assert sorted(p.name for p in (tmp_path / "run" / "model").iterdir()) == ["arrays.npz", "model.json"]
    metrics = json.loads((tmp_path / "run" / "train_metrics.json").read_text())
    assert metrics["epochs"] == 3 and metrics["stop_reason"] == "epochs" and metrics["wall_time_s"] > 0
    # test metrics recomputed from the saved model and the dataset's test split
    test = read_split(data, "test")
    err = load_model(tmp_path / "run" / "model").predict(test["q"]) - test["pinv"].reshape(len(test["q"]), -1)
    assert metrics["test_mse"] == pytest.approx(np.mean(err ** 2), rel=1e-12)
    assert metrics["test_max_abs"] == pytest.approx(np.abs(err).max(), rel=1e-12)

    run_id = json.loads((tmp_path / "run" / "mlflow_run.json").read_text())["run_id"]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    run = client.get_run(run_id)
    assert client.get_experiment(run.info.experiment_id).name == "planar3r"
    assert run.data.params["hidden"] == "[4]" and run.data.params["trainer"] == "lm"
    assert run.data.params["epochs"] == "3" and run.data.params["family"] == "mlp"
    assert run.data.tags["kinematics_hash"] == load_robot("planar3r").kinematics_hash
    process = json.loads(Path(client.download_artifacts(run_id, "ikpipe/process.json", str(tmp_path))).read_text())
    assert process["dataset_hash"] == file_sha256(data)
    assert [m.step for m in client.get_metric_history(run_id, "fit.train_mse_normalised")] == [1, 2, 3]
    assert run.data.metrics["test_mse_label_units"] == pytest.approx(metrics["test_mse"])
    assert "train/train_metrics.json" in [a.path for a in client.list_artifacts(run_id, "train")]
    files = mlflow_model_files(f"runs:/{run_id}/planar3r-mlp", tmp_path / "dl")
    assert "planar3r-mlp/artifacts/model/model.json" in files, files
    assert not (tmp_path / "mlruns").exists()


def test_params_yaml_section_is_used_and_set_overrides_it(datasets, tmp_path, monkeypatch, shared_store):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", shared_store)
    (tmp_path / "params.yaml").write_text("train:\n  mlp:\n    hidden: [3, 2]\n    epochs: 5\n    trainer: br\n")
    result = ikpipe("train", "planar3r", "mlp", "--data", datasets / "planar3r.h5", "--out", tmp_path / "o",
                    "--params", tmp_path / "params.yaml", "--set", "epochs=2")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "o" / "model" / "model.json").read_text())
    assert doc["hyper"]["hidden"] == [3, 2] and doc["hyper"]["trainer"] == "br" and doc["hyper"]["epochs"] == 2
    assert doc["fit_info"][0]["epochs"] == 2 and 0 < doc["fit_info"][0]["gamma"] <= 3 * 3 + 4 * 2 + 3 * 6


def test_titan_groups_train_one_network_per_column_group(datasets, tmp_path, monkeypatch, shared_store):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", shared_store)
    result = ikpipe("train", "titan2", "mlp", "--data", datasets / "titan2.h5", "--out", tmp_path / "o",
                    "--set", "hidden=[3]", "--set", "epochs=2", "--set", "group_columns=[[1,2,3],[4],[5],[6]]")
    assert result.exit_code == 0, result.output
    model = load_model(tmp_path / "o" / "model")
    assert [len(net["outputs"]) for net in model.networks_] == [18, 6, 6, 6]
    run_id = json.loads((tmp_path / "o" / "mlflow_run.json").read_text())["run_id"]
    client = MlflowClient(tracking_uri=shared_store)
    history = json.loads(Path(client.download_artifacts(run_id, "train/fit_history.json", str(tmp_path))).read_text())
    assert [h["step"] for h in history if h["group"] == 3] == [1, 2]
    assert not [m for m in client.get_run(run_id).data.metrics if m.startswith("fit.")]   # one curve per network: none


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_registered_family_trains_and_receives_its_hyper_parameters(family, datasets, tmp_path, monkeypatch,
                                                                         shared_store):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", shared_store)
    declared = FAMILIES[family].Hyper.model_fields
    extra = [a for key, value in QUICK.items() if key in declared for a in ("--set", f"{key}={value}")]
    result = ikpipe("train", "planar3r", family, "--data", datasets / "planar3r.h5", "--out", tmp_path / "o",
                    "--set", "seed=7", *extra)
    assert result.exit_code == 0, result.output
    model = load_model(tmp_path / "o" / "model")
    assert model.family == family and model.hyper.seed == 7
    assert np.isfinite(json.loads((tmp_path / "o" / "train_metrics.json").read_text())["test_mse"])


@pytest.mark.parametrize("family, sets", [("grnn", []), ("fuzzy_ga", ["population=4", "parents=2", "generations=2"])])
def test_a_retrain_with_identical_inputs_writes_a_byte_identical_model_folder(family, sets, datasets, tmp_path,
                                                                            monkeypatch, shared_store):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", shared_store)
    for out in ("first", "second"):
        result = ikpipe("train", "planar3r", family, "--data", datasets / "planar3r.h5", "--out", tmp_path / out,
                        *(a for s in sets for a in ("--set", s)))
        assert result.exit_code == 0, result.output
    first, second = (sorted((tmp_path / out / "model").iterdir()) for out in ("first", "second"))
    assert [p.name for p in first] == [p.name for p in second] == ["arrays.npz", "model.json"]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(first, second))
    runs = [json.loads((tmp_path / out / "mlflow_run.json").read_text())["run_id"] for out in ("first", "second")]
    assert runs[0] != runs[1]                      # a new run each time, kept outside the model folder
    if family == "fuzzy_ga":                       # the wall-clock figures stay in train_metrics.json
        groups = json.loads((tmp_path / "first" / "train_metrics.json").read_text())["groups"]
        assert groups[0]["seconds_per_generation"] > 0        # the shared partition's GA
        assert "seconds_per_generation" not in (tmp_path / "first" / "model" / "model.json").read_text()


def corrupt(path):
    path.write_bytes(b"\x89HDF\r\n\x1a\n garbage")
    return path


@pytest.mark.parametrize("case", ["other_robot", "missing", "corrupt", "unknown_family", "empty_layers",
                                  "zero_layer", "zero_epochs", "bad_groups", "unknown_param", "bad_set",
                                  "missing_params", "per_group_layers", "base_rotation_on_xz_task"])
def test_bad_input_exits_2_and_writes_nothing(case, datasets, tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    data, family, sets = datasets / "planar3r.h5", "mlp", []
    robot = "planar3r"
    if case == "other_robot":
        robot = "titan2"
    elif case == "missing":
        data = tmp_path / "nope.h5"
    elif case == "corrupt":
        data = corrupt(tmp_path / "bad.h5")
    elif case == "unknown_family":
        family = "svm"
    else:
        sets = {"empty_layers": ["hidden=[]"], "zero_layer": ["hidden=[30,0]"], "zero_epochs": ["epochs=0"],
                "bad_groups": ["groups=[[0,1,2],[2,3,4,5]]"], "unknown_param": ["hiden=[3]"],
                "bad_set": ["hidden"], "missing_params": [], "per_group_layers": ["hidden=[[3],[3]]"],
                "base_rotation_on_xz_task": ["base_rotation=true"]}[case]
    args = ["train", robot, family, "--data", data, "--out", tmp_path / "out"]
    if case == "missing_params":
        args += ["--params", tmp_path / "params.yaml"]
    if case == "base_rotation_on_xz_task":
        joint = "{type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -90, max_deg: 90}"
        tipped = joint.replace("alpha_deg: 0", "alpha_deg: 90")   # the second axis horizontal: z moves
        (tmp_path / "xz.yaml").write_text(f"name: xz\ntask: [x, z]\njoints:\n  - {tipped}\n  - {joint}\n")
        assert ikpipe("sample", tmp_path / "xz.yaml", "--n", 20, "--out", tmp_path / "xz.h5").exit_code == 0
        args[1], args[4] = tmp_path / "xz.yaml", tmp_path / "xz.h5"
    for s in sets:
        args += ["--set", s]
    result = ikpipe(*args)
    assert result.exit_code == 2, result.output
    assert "error" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    assert not (tmp_path / "mlflow.db").exists()     # validated before any MLflow run is created
