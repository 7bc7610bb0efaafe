"""Export and MLflow: the artifacts and their verification errors land in the model's run when it is
reachable; without the run (no run id, or no store) the export still succeeds and says it did not log.
An export that exits non-zero leaves nothing behind, over every format asked for."""

from __future__ import annotations

from test_export_text import tiny_mlp
from typer.testing import CliRunner

from ikpipe.cli import app


def export(*args):
    return CliRunner().invoke(app, ["export", *map(str, args)])


def test_export_logs_to_the_models_mlflow_run(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from ikpipe.dataset import sample
    from ikpipe.kinematics import load_robot
    from ikpipe.mlflow_runs import read_run_id
    from ikpipe.stages.train import train_and_save

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    robot = load_robot("planar3r")
    sample(robot, tmp_path / "d.h5", n=120, seed=1)
    train_and_save(robot, "mlp", tmp_path / "d.h5", tmp_path / "run", {"hidden": [3], "epochs": 2})
    result = export("planar3r", "mlp", "--model", tmp_path / "run" / "model", "--format", "c", "--out", tmp_path / "exp")
    assert result.exit_code == 0, result.output
    assert "not logged" not in result.output
    client = MlflowClient(uri)
    run_id = read_run_id(tmp_path / "run" / "model")
    names = [a.path for a in client.list_artifacts(run_id, "export/c")]
    assert {"export/c/ikpipe.c", "export/c/ikpipe.h", "export/c/verification.json"} <= set(names)
    assert client.get_run(run_id).data.metrics["export_c_max_rel_err"] <= 1e-12

    # the same model folder in a checkout without the training's store: exported, not logged
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'elsewhere' / 'mlflow.db'}")
    result = export("planar3r", "mlp", "--model", tmp_path / "run" / "model", "--format", "text", "--out",
                    tmp_path / "exp")
    assert result.exit_code == 0, result.output
    assert "not logged to MLflow: the MLflow store" in " ".join(result.output.split())
    assert (tmp_path / "exp" / "text" / "weights.txt").is_file() and (tmp_path / "exp" / "c" / "ikpipe.c").is_file()
    assert not (tmp_path / "elsewhere").exists()


def test_export_without_a_run_id_succeeds_and_says_it_did_not_log(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    robot, model = tiny_mlp("planar3r")
    model.save(tmp_path / "model")
    result = export("planar3r", "mlp", "--model", tmp_path / "model", "--format", "c", "--out", tmp_path / "out")
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())       # rich wraps long lines
    assert text.count("not logged to MLflow") == 1 and "not logged to MLflow: no " in text
    assert "mlflow_run.jsonbesidethemodelfolder" in text.replace(" ", "")   # a long path may be folded anywhere
    assert (tmp_path / "out" / "c" / "ikpipe.c").is_file()
    assert not (tmp_path / "mlflow.db").exists()


def test_a_failure_over_several_formats_leaves_the_previous_export_as_it_was(tmp_path, monkeypatch):
    from ikpipe.errors import IkpipeError
    from ikpipe.export import onnx as onnx_export

    robot, model = tiny_mlp("planar3r")
    model.save(tmp_path / "model")
    args = ["planar3r", "mlp", "--model", tmp_path / "model", "--out", tmp_path / "out"]
    assert export(*args, "--format", "text").exit_code == 0
    before = {p.relative_to(tmp_path): p.read_bytes() for p in (tmp_path / "out").rglob("*") if p.is_file()}

    def fail(*_args, **_kwargs):
        raise IkpipeError("onnx export not supported for this model yet")

    monkeypatch.setattr(onnx_export, "build", fail)
    result = export(*args, "--format", "c,text,onnx", "--seed", 1)   # c and text pass, then onnx fails
    assert result.exit_code == 2 and "not supported" in result.output
    after = {p.relative_to(tmp_path): p.read_bytes() for p in (tmp_path / "out").rglob("*") if p.is_file()}
    assert after == before                                          # no c/, the old text/ untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model", "out"]   # no staging folder left
