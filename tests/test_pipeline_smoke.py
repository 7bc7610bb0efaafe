"""Results of the smoke pipeline, read back as a user would (run by .ci/smoke_pipeline
after `dvc repro` on params/smoke.yaml; deselected from the ordinary suite)."""

import json
import math
import os
import subprocess
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.smoke

ROOT = Path(__file__).resolve().parents[1]
FIRST_TRAJECTORY = {"planar3r": "circle", "titan2": "path3d"}


def study():
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    return list(params["sample"]), params["families"]   # the robots: the keys of `sample`


def test_dvc_exp_show_lists_every_robot_family_metric():
    out = subprocess.run(["dvc", "exp", "show", "--json"], cwd=ROOT, check=True, capture_output=True, text=True)
    rows = json.loads(out.stdout)
    workspace = next(r for r in rows if r.get("rev") == "workspace")
    metrics = workspace["data"]["metrics"]
    robots, families = study()
    for robot in robots:
        for family in [*families, "dls"]:
            path = f"data/{robot}/{family}/eval/metrics.json"
            assert path in metrics, f"{path} missing from dvc exp show"
            values = metrics[path]["data"]
            # DVC reports what the stage wrote, every metric of it, not a stale or partial copy
            assert values == json.loads((ROOT / path).read_text()), f"dvc exp show differs from {path}"
            key = f"{FIRST_TRAJECTORY[robot]}.open.pos_err_max"
            assert 0 < values[key] < math.inf


def test_mlflow_holds_one_run_per_robot_family_with_eval_metrics_and_plots():
    from mlflow.tracking import MlflowClient

    from ikpipe.mlflow_runs import serve_artifacts_locally

    serve_artifacts_locally()   # the SQLite store's artifacts are mlflow-artifacts: locations (README)
    client = MlflowClient(os.environ.get("MLFLOW_TRACKING_URI", f"sqlite:///{ROOT / 'mlflow.db'}"))
    robots, families = study()
    for robot in robots:
        experiment = client.get_experiment_by_name(robot)
        assert experiment is not None, f"no MLflow experiment {robot}"
        runs = client.search_runs([experiment.experiment_id], max_results=1000)
        for family in families:
            matching = [r for r in runs if r.data.tags.get("family") == family]
            # the smoke rerun of grnn adds a second grnn run; every other family has exactly one
            assert len(matching) == (2 if family == "grnn" else 1), (robot, family, len(matching))
            run = max(matching, key=lambda r: r.info.start_time)
            unit = "inch" if robot == "titan2" else "m"
            key = f"{FIRST_TRAJECTORY[robot]}_open_pos_err_max_{unit}"
            assert key in run.data.metrics, f"{robot}×{family}: eval metric {key} not logged"
            assert "train_mse_label_units" in run.data.metrics and len(run.data.metrics) <= 30
            assert run.data.tags.get("kinematics_hash") and run.data.tags.get("region")
            plots = [a.path for a in client.list_artifacts(run.info.run_id, "eval/plots")]
            assert any(p.endswith(".png") for p in plots), f"{robot}×{family}: no plots attached"
