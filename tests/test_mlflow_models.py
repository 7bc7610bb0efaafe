"""MLflow Models: `ikpipe train` logs every model as a pyfunc MLflow Model in its training run,
loadable as ``runs:/<run id>/<robot>-<family>`` and giving the same J† as ikpipe's own model folder;
``--register NAME`` makes it a version of a registered model."""

import json
from pathlib import Path

import mlflow.pyfunc
import numpy as np
import pytest
import yaml
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

from ikpipe import mlflow_runs
from ikpipe.cli import app
from ikpipe.dataset import dataset_region
from ikpipe.kinematics import load_robot
from ikpipe.models import FAMILIES, load_model

runner = CliRunner()
PLANAR = load_robot("planar3r")
QUICK = {"hidden": "[4]", "epochs": "2", "n_mfs": "2", "generations": "2", "population": "4", "parents": "2",
         "max_neurons": "20"}
"""Hyper-parameters that keep every family's fit to a fraction of a second (those a family declares)."""


def ikpipe(*args):
    return runner.invoke(app, [str(a) for a in args])


def quick(family: str) -> list[str]:
    declared = FAMILIES[family].Hyper.model_fields
    return [a for key, value in QUICK.items() if key in declared for a in ("--set", f"{key}={value}")]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A planar3r dataset with a working region and one tiny model of each family, logged to a fresh store."""
    folder = tmp_path_factory.mktemp("models")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        result = ikpipe("sample", "planar3r", "--n", 80, "--seed", 3, "--out", folder / "ds.h5",
                        "--region", "{joints_deg: [null, [0, 130], [0, 130]], radius: 0.8}")
        assert result.exit_code == 0, result.output
        for family in sorted(FAMILIES):
            result = ikpipe("train", "planar3r", family, "--data", folder / "ds.h5", "--out", folder / family,
                            *quick(family))
            assert result.exit_code == 0, result.output
        yield folder, uri


def run_id(folder) -> str:
    return json.loads((folder / "mlflow_run.json").read_text())["run_id"]


def configurations(n: int, seed: int) -> np.ndarray:
    """``n`` configurations (n, 3) drawn in the joint limits, none of them from the dataset."""
    return np.random.default_rng(seed).uniform(PLANAR.lower, PLANAR.upper, (n, PLANAR.dof))


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_the_logged_pyfunc_predicts_what_the_model_folder_predicts(family, trained, monkeypatch):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    loaded = mlflow.pyfunc.load_model(f"runs:/{run_id(folder / family)}/planar3r-{family}")
    q = configurations(40, seed=11)
    got = loaded.predict(q)
    want = load_model(folder / family / "model").predict(q)
    assert got.shape == (40, PLANAR.dof * PLANAR.task_dim) and got.dtype == np.float64
    assert np.max(np.abs(got - want)) <= 1e-12


@pytest.mark.parametrize("family", ["mlp", "grnn"])
def test_the_logged_model_carries_signature_example_and_robot_metadata(family, trained, monkeypatch, tmp_path):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    model_uri = f"runs:/{run_id(folder / family)}/planar3r-{family}"
    info = mlflow.models.get_model_info(model_uri)
    assert info.run_id == run_id(folder / family)          # linked to the training run
    meta = info.metadata
    assert meta["robot"] == "planar3r" and meta["family"] == family and meta["length_unit"] == "m"
    assert meta["kinematics_hash"] == PLANAR.kinematics_hash
    assert meta["working_region"] == dataset_region(folder / "ds.h5", PLANAR.dof).to_dict()
    inputs, outputs = info.signature.inputs.inputs[0], info.signature.outputs.inputs[0]
    assert (inputs.type, inputs.shape) == (np.dtype("float64"), (-1, 3))
    assert (outputs.type, outputs.shape) == (np.dtype("float64"), (-1, 6))
    assert info.saved_input_example_info is not None
    local = mlflow.artifacts.download_artifacts(model_uri, dst_path=str(tmp_path))
    files = {p.relative_to(local).as_posix() for p in Path(local).rglob("*") if p.is_file()}
    assert {"artifacts/model/model.json", "artifacts/model/arrays.npz"} <= files
    assert not [f for f in files if f.endswith((".pkl", ".pickle"))], files       # the model is code + arrays
    # the pyfunc's copy of the model folder is byte for byte the one train wrote
    for name in ("model.json", "arrays.npz"):
        assert (Path(local) / "artifacts" / "model" / name).read_bytes() == (folder / family / "model" / name).read_bytes()
    # what it is reads on its page: its name, type and parameters; its code is named from the package
    logged = MlflowClient(tracking_uri=uri).get_logged_model(info.model_id)
    assert logged.name == f"planar3r-{family}" and logged.model_type == f"ikpipe {family}"
    assert logged.params["kinematics_hash"] == PLANAR.kinematics_hash and logged.params["robot"] == "planar3r"
    assert logged.params["input"].startswith("q (N, 3) float64") and "(3, 2)" in logged.params["output"]
    code_path = yaml.safe_load((Path(local) / "MLmodel").read_text())["flavors"]["python_function"]["model_code_path"]
    assert Path(code_path).parent == Path(mlflow_runs.__file__).parent, code_path   # not a temporary file


def test_register_makes_the_model_a_version_of_a_registered_model(trained, monkeypatch, tmp_path):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    for _ in range(2):
        result = ikpipe("train", "planar3r", "mlp", "--data", folder / "ds.h5", "--out", tmp_path / "o",
                        "--register", "planar3r-ik", *quick("mlp"))
        assert result.exit_code == 0, result.output
    versions = MlflowClient(uri).search_model_versions("name = 'planar3r-ik'")
    assert sorted(int(v.version) for v in versions) == [1, 2]
    latest = max(versions, key=lambda v: int(v.version))
    assert latest.run_id == run_id(tmp_path / "o")
    q = configurations(7, seed=5)
    got = mlflow.pyfunc.load_model("models:/planar3r-ik/2").predict(q)
    assert np.array_equal(got, load_model(tmp_path / "o" / "model").predict(q))


@pytest.mark.parametrize("name", ["a/b", "x:y", "  "])
def test_a_name_that_cannot_be_registered_is_refused_before_any_work(name, trained, monkeypatch, tmp_path):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    before = len(MlflowClient(uri).search_runs([MlflowClient(uri).get_experiment_by_name("planar3r").experiment_id]))
    result = ikpipe("train", "planar3r", "mlp", "--data", folder / "ds.h5", "--out", tmp_path / "o",
                    "--register", name, *quick("mlp"))
    assert result.exit_code == 2
    assert "cannot name a registered model" in " ".join(result.output.split())
    assert not (tmp_path / "o").exists()
    after = len(MlflowClient(uri).search_runs([MlflowClient(uri).get_experiment_by_name("planar3r").experiment_id]))
    assert after == before


def test_the_mlp_export_logs_its_onnx_graph_as_an_onnx_flavor_model(trained, monkeypatch):
    # loadable through MLflow's onnx flavor (onnxruntime, no ikpipe code) and equal to ikpipe's predict
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    result = ikpipe("export", "planar3r", "mlp", "--model", folder / "mlp" / "model", "--out", folder / "mlp" / "export",
                    "--format", "onnx", "--onnx-dtype", "float64")
    assert result.exit_code == 0, result.output
    model_uri = f"runs:/{run_id(folder / 'mlp')}/planar3r-mlp-onnx"
    info = mlflow.models.get_model_info(model_uri)
    assert "onnx" in info.flavors and info.metadata["kinematics_hash"] == PLANAR.kinematics_hash
    assert info.metadata["working_region"] == dataset_region(folder / "ds.h5", PLANAR.dof).to_dict()
    inputs, outputs = info.signature.inputs.inputs[0], info.signature.outputs.inputs[0]
    assert (inputs.type, inputs.shape, outputs.shape) == (np.dtype("float64"), (-1, 3), (-1, 6))
    q = configurations(40, seed=12)
    got = mlflow.pyfunc.load_model(model_uri).predict(q)
    got = np.asarray(got["pinv"] if isinstance(got, dict) else got, dtype=np.float64)
    want = load_model(folder / "mlp" / "model").predict(q)
    assert got.shape == want.shape and np.max(np.abs(got - want)) <= 1e-10 * max(1.0, np.max(np.abs(want)))
