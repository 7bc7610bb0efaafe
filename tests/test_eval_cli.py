"""`ikpipe eval`: outputs, stable metric names, byte-identical reruns, bad input → exit 2."""

import csv
import json

import pytest
import yaml
from typer.testing import CliRunner

from conftest import STUDY_TRAJECTORIES, trajectories
from ikpipe.cli import app
from ikpipe.dataset import read_split, sample
from ikpipe.evaluation.rollout import dls_predictor, track
from ikpipe.evaluation.trajectories import build
from ikpipe.kinematics import load_robot
from ikpipe.models import get_family
from ikpipe.region import region_from_spec

PLANAR = load_robot("planar3r")
SHORT = {"trajectories": trajectories({"planar3r": {"circle": {"duration": 1.0}, "rectangle": {"duration": 1.0}}}),
         "timing_repeats": 1, "timing_steps": 10, "suite": {"count": 3, "duration": 1.0}}
REGION = region_from_spec(PLANAR, {"joints_deg": [None, [0, 130], [0, 130]], "radius": 0.2})
"""Smaller than the circle (up to 0.6 m from the home TCP): the circle leaves it."""
runner = CliRunner()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    sample(PLANAR, root / "ds.h5", n=300, seed=0, damping=0.01)
    (root / "params.yaml").write_text(yaml.safe_dump({"eval": SHORT}))
    train = read_split(root / "ds.h5", "train")
    model = get_family("mlp")(hidden=[4], epochs=2)
    model.fit(train["q"], train["pinv"].reshape(len(train["q"]), -1), robot=PLANAR)
    model.save(root / "model")
    sample(PLANAR, root / "region.h5", n=300, seed=0, damping=0.01, region=REGION)
    train = read_split(root / "region.h5", "train")
    model = get_family("mlp")(hidden=[4], epochs=2)
    model.fit(train["q"], train["pinv"].reshape(len(train["q"]), -1), robot=PLANAR, region=REGION)
    model.save(root / "region_model")
    return root


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def params_file(root, name, section):
    path = root / name
    path.write_text(yaml.safe_dump({"eval": section}))
    return path


def test_dls_reference_writes_metrics_curves_and_plots_and_reruns_byte_identically(workdir):
    out = workdir / "dls1"
    res = invoke("eval-dls", "planar3r", "--data", workdir / "ds.h5", "--out", out,
                 "--params", workdir / "params.yaml", "--no-mlflow")
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["circle.open.pinv_err_max"] < 1e-12 and metrics["circle.open.pos_err_max"] > 0
    assert metrics["circle.closed.pos_err_max"] < metrics["circle.open.pos_err_max"]
    assert not any(".time." in k for k in metrics)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["circle.time.svd_us"] > 0 and timing["rectangle.time.chol_us"] > 0
    assert json.loads((out / "eval.json").read_text())["damping"] == 0.01
    with open(out / "curves" / "circle_open.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 101 and float(rows[-1]["t"]) == pytest.approx(1.0)
    assert float(max(rows, key=lambda r: float(r["pos_err"]))["pos_err"]) == pytest.approx(
        metrics["circle.open.pos_err_norm_max"], rel=1e-8)
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert len(pngs) == 2 * (2 * 4 + 1) and "circle_path.png" in pngs
    assert (out / "plots" / "circle_open_pos_err.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    again = workdir / "dls2"
    res = invoke("eval-dls", "planar3r", "--data", workdir / "ds.h5", "--out", again,
                 "--params", workdir / "params.yaml", "--no-mlflow", "--no-plots")
    assert res.exit_code == 0, res.output
    for name in ("metrics.json", "curves/circle_open.csv", "curves/rectangle_closed.csv"):
        assert (out / name).read_bytes() == (again / name).read_bytes()


def test_model_metric_names_match_the_reference(workdir):
    ref = workdir / "dls_names"
    assert invoke("eval-dls", "planar3r", "--data", workdir / "ds.h5", "--out", ref,
                  "--params", workdir / "params.yaml", "--no-mlflow", "--no-plots").exit_code == 0
    out = workdir / "mlp"
    res = invoke("eval", "planar3r", "mlp", "--model", workdir / "model", "--data", workdir / "ds.h5",
                 "--out", out, "--params", workdir / "params.yaml", "--no-mlflow", "--no-plots")
    assert res.exit_code == 0, res.output
    model, dls = (json.loads((d / "metrics.json").read_text()) for d in (out, ref))
    assert set(model) == set(dls)
    assert model["circle.open.pinv_err_max"] > 1e-6
    assert model["circle.open.dls_pos_err_max"] == dls["circle.open.pos_err_max"]
    assert model["suite.paths"] == dls["suite.paths"] == 3
    assert model["suite.open.dls_pos_err_max_p95"] == dls["suite.open.pos_err_max_p95"]
    assert model["circle.open.outside_steps"] == dls["circle.open.outside_steps"] == 0   # no region


def test_steps_outside_the_dataset_region_are_counted_for_the_dls_and_the_model(workdir):
    out = {}
    for family, command in (("dls", ["eval-dls", "planar3r"]),
                            ("mlp", ["eval", "planar3r", "mlp", "--model", workdir / "region_model"])):
        res = invoke(*command, "--data", workdir / "region.h5", "--out",
                     workdir / f"region_{family}", "--params", workdir / "params.yaml", "--no-mlflow", "--no-plots")
        assert res.exit_code == 0, res.output
        out[family] = json.loads((workdir / f"region_{family}" / "metrics.json").read_text())
    circle = build(PLANAR, "circle", {**STUDY_TRAJECTORIES["planar3r"]["circle"], "duration": 1.0})
    q = track(PLANAR, dls_predictor(PLANAR, 0.01), circle).q
    expected = int(sum(REGION.status(PLANAR, q) != 0))
    assert out["dls"]["circle.open.outside_steps"] == out["mlp"]["circle.open.dls_outside_steps"] == expected > 0
    assert out["mlp"]["circle.open.outside_steps"] > 0
    for metrics in out.values():                 # kept only where the DLS stays inside the region
        assert metrics["suite.open.dls_pos_err_max_p95"] == out["dls"]["suite.open.pos_err_max_p95"]
    assert out["dls"]["suite.open.outside_steps"] == 0 and out["dls"]["suite.paths"] == 3


@pytest.mark.parametrize("section, message", [
    ({"trajectories": {"planar3r": {"spiral": {"dt": 0.01, "duration": 1.0}}}}, "bad.yaml: eval.trajectories.planar3r.spiral: unknown trajectory kind 'spiral'"),
    ({"trajectories": trajectories({"planar3r": {"circle": {"dt": 0.0}}})}, "'dt' must be a number > 0"),
    ({"trajectories": trajectories({"planar3r": {"circle": {"radius": 1.0, "center_angle_deg": 90.0}}})},
     "leaves the workspace of planar3r at t ="),
    ({"modes": ["sideways"]}, "eval.modes"),
])
def test_bad_params_exit_2_with_a_message(workdir, section, message):
    path = params_file(workdir, "bad.yaml", {**SHORT, **section})
    res = invoke("eval-dls", "planar3r", "--data", workdir / "ds.h5", "--out", workdir / "bad",
                 "--params", path, "--no-mlflow", "--no-plots")
    assert res.exit_code == 2
    assert message in " ".join(res.output.split())
    assert not (workdir / "bad" / "metrics.json").exists()


@pytest.mark.parametrize("family", ["dls", "mlp"])
@pytest.mark.parametrize("section, message", [
    ({"closed_loop_gain": "ten"}, "{path}: eval.closed_loop_gain: Input should be a valid number, got 'ten'"),
    ({"timing_repeats": -3}, "{path}: eval.timing_repeats: Input should be greater than or equal to 1, got -3"),
    ({"timing_steps": -3}, "{path}: eval.timing_steps: Input should be greater than or equal to 1, got -3"),
    ({"modes": ["open", "sideways"]}, "{path}: eval.modes.1: Input should be 'open' or 'closed', got 'sideways'"),
    ({"suite": {"count": 10**9}}, "{path}: eval.suite.count: Input should be less than or equal to 10000"),
    ({"suite": {"count": 3, "duration": 1.0, "by_robot": {"planar3r": {"speed": -1}}}},
     "{path}: eval.suite.by_robot.planar3r.speed: Input should be greater than 0, got -1"),
    ({"trajectories": trajectories({"planar3r": {"circle": {"dt": 0.0}}})},
     "{path}: eval.trajectories.planar3r.circle: 'dt' must be a number > 0"),
])
def test_bad_eval_settings_exit_2_naming_the_given_params_file_before_any_tracking(workdir, family, section,
                                                                                   message):
    path = params_file(workdir, "given.yaml", {**SHORT, **section})
    out = workdir / f"given_{family}"
    command = ["eval", "planar3r", "mlp", "--model", workdir / "model"] if family == "mlp" else ["eval-dls", "planar3r"]
    res = invoke(*command, "--data", workdir / "ds.h5", "--out", out,
                 "--params", path, "--no-mlflow", "--no-plots")
    assert res.exit_code == 2, res.output
    output = " ".join(res.output.split())
    assert message.format(path=path) in output and "params.yaml" not in output
    assert "tracking" not in output and len(res.output.strip().splitlines()) == 1
    assert not out.exists()


def test_model_for_another_robot_and_misuse_exit_2(workdir):
    damped = workdir / "damped.yaml"
    damped.write_text(yaml.safe_dump({"eval": SHORT, "sample": {"titan2": {"damping": 0.01}}}))
    cases = [
        (["eval", "titan2", "mlp", "--model", workdir / "model", "--params", damped], "trained for robot 'planar3r'"),
        (["eval-dls", "titan2", "--data", workdir / "ds.h5"], "sampled for robot 'planar3r', not 'titan2'"),
        (["eval-dls", "planar3r", "--model", workdir / "model", "--data", workdir / "ds.h5"], "No such option: --model"),
        (["eval", "planar3r", "dls", "--data", workdir / "ds.h5"], "unknown model family 'dls'"),
        (["eval", "planar3r", "mlp", "--data", workdir / "ds.h5"], "give --model"),
        (["eval", "planar3r", "rbf", "--model", workdir / "model", "--data", workdir / "ds.h5"], "not 'rbf'"),
    ]
    for args, message in cases:
        params = [] if "--params" in args else ["--params", workdir / "params.yaml"]
        res = invoke(*args, "--out", workdir / "bad2", *params, "--no-mlflow", "--no-plots")
        assert res.exit_code == 2, (args, res.output)
        assert message in " ".join(res.output.split()), (args, res.output)


@pytest.mark.slow
def test_dls_reference_is_logged_to_one_mlflow_run(workdir, monkeypatch):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{workdir / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    for _ in range(2):
        res = invoke("eval-dls", "planar3r", "--data", workdir / "ds.h5", "--out", workdir / "logged",
                     "--params", workdir / "params.yaml", "--no-plots")
        assert res.exit_code == 0, res.output
    client = MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name("planar3r")
    runs = client.search_runs([exp.experiment_id], filter_string="tags.family = 'dls'")
    assert len(runs) == 1
    metrics = json.loads((workdir / "logged" / "metrics.json").read_text())
    assert runs[0].data.metrics["circle_open_pos_err_max_m"] == pytest.approx(metrics["circle.open.pos_err_max"])
    names = {a.path for a in client.list_artifacts(runs[0].info.run_id, "eval")}
    assert "eval/metrics.json" in names


def test_eval_logs_to_the_run_kept_beside_the_model_and_needs_its_store(workdir, tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from ikpipe.mlflow_runs import read_run_id
    from ikpipe.stages.train import train_and_save

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    train_and_save(PLANAR, "grnn", workdir / "ds.h5", tmp_path / "run", {"spread": 0.2})
    args = ["eval", "planar3r", "grnn", "--model", tmp_path / "run" / "model", "--data", workdir / "ds.h5",
            "--params", workdir / "params.yaml", "--no-plots"]
    res = invoke(*args, "--out", tmp_path / "eval")
    assert res.exit_code == 0, res.output
    run = MlflowClient(uri).get_run(read_run_id(tmp_path / "run" / "model"))
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert run.data.metrics["circle_open_pos_err_max_m"] == pytest.approx(metrics["circle.open.pos_err_max"])

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'elsewhere' / 'mlflow.db'}")
    res = invoke(*args, "--out", tmp_path / "eval2")
    assert res.exit_code == 2 and "does not exist" in " ".join(res.output.split())
    assert not (tmp_path / "eval2").exists()           # checked before any tracking


def test_without_a_dataset_the_reference_takes_the_one_damping_of_the_robots_sample_entry(workdir):
    for entries, expected in (({"planar3r": {"damping": 0.05}}, 0.05), ({}, 0.01)):
        params = workdir / "undamped.yaml"
        params.write_text(yaml.safe_dump({"eval": {**SHORT, "suite": None}, "sample": entries}))
        out = workdir / f"nodata_{expected}"
        res = invoke("eval-dls", "planar3r", "--out", out, "--params", params, "--no-mlflow", "--no-plots")
        assert res.exit_code == 0, res.output
        assert json.loads((out / "eval.json").read_text())["damping"] == expected
