"""``ikpipe ui``: MLflow's UI started over a study's store, each robot's runs-table link in the
model-training workflow, the server stopped with the command; bad input refused before anything starts."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request

import pytest
import yaml
from typer.testing import CliRunner

from conftest import STUDY_TRAJECTORIES, trajectories
from ikpipe.cli import app


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def refused(args, monkeypatch, uri):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    result = CliRunner().invoke(app, ["ui", "--no-browser", *map(str, args)])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    return " ".join(result.output.split())


def test_a_port_out_of_range_is_refused_before_the_store_is_read(tmp_path, monkeypatch):
    out = refused(["--port", 70000], monkeypatch, f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert "--port must be a TCP port from 1 to 65535, got 70000" in out
    assert not (tmp_path / "mlflow.db").exists()


def test_a_missing_store_is_refused_with_what_to_run(tmp_path, monkeypatch):
    out = refused(["--port", free_port()], monkeypatch, f"sqlite:///{tmp_path / 'none' / 'mlflow.db'}")
    assert f"no MLflow store at {tmp_path / 'none' / 'mlflow.db'}" in out and "dvc repro" in out


def test_a_store_without_an_evaluated_robot_is_refused(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    MlflowClient(tracking_uri=uri).create_experiment("someone-else")
    out = refused(["--port", free_port()], monkeypatch, uri)
    assert "holds no evaluated robot" in out and "ikpipe eval" in out


def test_the_installed_package_gives_mlflow_server_its_ui_app():
    import importlib.metadata

    (app_point,) = importlib.metadata.entry_points(group="mlflow.app", name="ikpipe")
    assert app_point.value == "ikpipe.mlflow_runs.ui_app:app"


def test_an_install_without_the_ui_app_is_told_to_reinstall_before_a_server_starts(tmp_path, monkeypatch):
    import importlib.metadata

    from mlflow.tracking import MlflowClient

    real = importlib.metadata.entry_points
    monkeypatch.setattr(importlib.metadata, "entry_points",   # an install made before the app existed
                        lambda **kw: () if kw.get("group") == "mlflow.app" else real(**kw))
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    MlflowClient(tracking_uri=uri).create_experiment("planar3r")
    out = refused(["--port", free_port()], monkeypatch, uri)
    assert "cannot find ikpipe's UI app" in out and "pip install -e ." in out


@pytest.mark.slow
def test_ui_serves_the_store_prints_ranked_model_training_links_and_stops_the_server_on_ctrl_c(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    env = {**os.environ, "MLFLOW_TRACKING_URI": uri}
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"eval": {
        "trajectories": trajectories({"planar3r": {name: {"duration": 0.25} for name in STUDY_TRAJECTORIES["planar3r"]}}),
        "timing_repeats": 1, "timing_steps": 5, "suite": {"count": 2, "duration": 0.5}}}))
    for args in (["sample", "planar3r", "--n", "150", "--out", str(tmp_path / "ds.h5")],
                 ["eval-dls", "planar3r", "--data", str(tmp_path / "ds.h5"), "--out", str(tmp_path / "dls"),
                  "--params", str(params), "--no-plots"]):
        done = subprocess.run([sys.executable, "-m", "ikpipe", *args], env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
    port = free_port()
    # Ctrl-C as a terminal delivers it, also when this test runs where SIGINT is ignored (a background job)
    proc = subprocess.Popen([sys.executable, "-m", "ikpipe", "ui", "--no-browser", "--port", str(port)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        lines = []
        deadline = time.monotonic() + 180
        while not any(line.startswith("planar3r: ") for line in lines):
            assert time.monotonic() < deadline and proc.poll() is None, (lines, proc.poll())
            lines.append(proc.stdout.readline().strip())
        base = f"http://127.0.0.1:{port}"
        experiment = json.loads(urllib.request.urlopen(
            f"{base}/api/2.0/mlflow/experiments/get-by-name?experiment_name=planar3r", timeout=30).read())["experiment"]
        link = next(line for line in lines if line.startswith("planar3r: ")).removeprefix("planar3r: ")
        path, _, query = link.partition("?")
        assert path == f"{base}/#/experiments/{experiment['experiment_id']}/runs"
        assert urllib.parse.parse_qs(query) == {"workflowType": ["machine_learning"], "viewStateShareKey": ["ikpipe"]}
        tags = {t["key"]: t["value"] for t in experiment["tags"]}
        saved = json.loads(tags["mlflow.sharedViewState.ikpipe"])   # the view the link opens, as the Views menu lists it
        assert saved["name"] and isinstance(saved["createdAt"], int)
        view = json.loads(saved["state"])                           # sorted best first
        assert view["orderByKey"] == "metrics.`suite_open_pos_err_max_p95_m`" and view["orderByAsc"] is True
        assert lines[0] == f"experiments: {base}/#/experiments?workflowType=machine_learning"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
        assert "interrupted" in proc.stderr.read()
        with pytest.raises(OSError):   # the server went with the command
            urllib.request.urlopen(f"{base}/health", timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
