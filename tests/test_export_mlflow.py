"""Export resumes the model's MLflow run: the artifacts and their verification errors land in it."""

from __future__ import annotations

from typer.testing import CliRunner

from ikpipe.cli import app


def test_export_logs_to_the_models_mlflow_run(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from ikpipe.dataset import sample
    from ikpipe.kinematics import load_robot
    from ikpipe.models import train_and_save
    from ikpipe.tracking import read_run_id

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    robot = load_robot("planar3r")
    sample(robot, tmp_path / "d.h5", n=120, seed=1)
    train_and_save(robot, "mlp", tmp_path / "d.h5", tmp_path / "run", {"hidden": [3], "epochs": 2})
    result = CliRunner().invoke(app, ["export", "planar3r", "mlp", "--model", str(tmp_path / "run" / "model"),
                                      "--format", "c", "--out", str(tmp_path / "exp")])
    assert result.exit_code == 0, result.output
    client = MlflowClient(uri)
    run_id = read_run_id(tmp_path / "run" / "model")
    names = [a.path for a in client.list_artifacts(run_id, "export/c")]
    assert {"export/c/ikpipe.c", "export/c/ikpipe.h", "export/c/verification.json"} <= set(names)
    assert client.get_run(run_id).data.metrics["export_c_pinv_max_rel_err"] <= 1e-12
