"""MLflow tracking (ikpipe.tracking): embedded SQLite by default, run per robot × family,
run id in the model folder, resumed by later stages. Read back through MlflowClient."""

import json
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ikpipe import __version__, tracking


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """One SQLite store for the module (creating its tables takes seconds)."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


@pytest.fixture
def uri(store, monkeypatch, tmp_path):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)
    monkeypatch.chdir(tmp_path)
    return store


def test_default_uri_is_sqlite_in_the_working_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    assert tracking.tracking_uri() == f"sqlite:///{tmp_path.resolve() / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://example:5000")
    assert tracking.tracking_uri() == "http://example:5000"


def test_run_records_params_tags_metrics_and_artifacts_and_is_resumed(uri, tmp_path):
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    (model_dir / "model.json").write_text("{}")
    with tracking.start_model_run(model_dir, "robotA", "mlp", {"hidden": [30, 30], "trainer": "lm",
                                                               "nested": {"k": 1}},
                                  {"dataset_hash": "abc123"}) as run:
        for step in (1, 2, 3):
            run.log_metrics({"train_mse": 1.0 / step, "note": "skipped"}, step=step)
    run_id = json.loads((model_dir / "mlflow_run.json").read_text())["run_id"]
    assert run_id == run.run_id
    tracking.log_to_model_run(model_dir, metrics={"eval_rms": 0.5}, artifacts=[model_dir],
                              step_metrics=[(0, {"err": 2.0}), (1, {"err": 1.0})])

    client = MlflowClient(tracking_uri=uri)
    got = client.get_run(run_id)
    assert client.get_experiment(got.info.experiment_id).name == "robotA"
    assert got.info.status == "FINISHED" and got.info.run_name == "robotA-mlp"
    assert got.data.params["hidden"] == "[30, 30]" and got.data.params["nested.k"] == "1"
    assert got.data.tags["dataset_hash"] == "abc123" and got.data.tags["ikpipe_version"] == __version__
    assert "git_commit" in got.data.tags
    assert [m.value for m in client.get_metric_history(run_id, "train_mse")] == [1.0, 0.5, 1.0 / 3]
    assert [m.step for m in client.get_metric_history(run_id, "err")] == [0, 1]
    assert got.data.metrics["eval_rms"] == 0.5 and "note" not in got.data.metrics
    assert [a.path for a in client.list_artifacts(run_id, "model")] == ["model/mlflow_run.json", "model/model.json"]
    assert not (tmp_path / "mlruns").exists()


def test_a_failing_run_is_marked_failed_and_leaves_no_run_file(uri, tmp_path):
    with pytest.raises(RuntimeError):
        with tracking.start_model_run(tmp_path, "robotB", "rbf", {"spread": 1.0}) as run:
            raise RuntimeError("boom")
    assert not (tmp_path / "mlflow_run.json").exists()
    assert MlflowClient(tracking_uri=uri).get_run(run.run_id).info.status == "FAILED"


def test_log_to_a_folder_without_run_id_warns_and_does_nothing(uri, tmp_path, capsys):
    tracking.log_to_model_run(tmp_path, metrics={"x": 1.0})
    assert "no mlflow_run.json" in capsys.readouterr().err


def test_flatten_params_truncates_long_values():
    flat = tracking.flatten_params({"a": {"b": "x" * 10000}, "c": None, "d": True})
    assert len(flat["a.b"]) == tracking.MAX_PARAM_CHARS and flat["c"] == "null" and flat["d"] == "true"


def test_tracking_is_the_only_module_importing_mlflow():
    root = Path(tracking.__file__).parent
    importers = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                       if "import mlflow" in p.read_text() or "from mlflow" in p.read_text())
    assert importers == ["tracking.py"]
