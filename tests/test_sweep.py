"""`ikpipe sweep`: the search space file (each kind, each error), the best params file, bad input
(exit 2, one line) and a sweep on a local two-node Ray cluster whose best params reproduce the
best trial when retrained."""

import math
import re
from pathlib import Path

import pytest
import yaml
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

from conftest import process_record
from ikpipe.cli import app
from ikpipe.dataset import sample
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot
from ikpipe.search_space import Dimension, best_params, check_space, grid_size, parse_space, trial_values, tune_space

runner = CliRunner()
PLANAR = load_robot("planar3r")


def test_each_kind_is_parsed_and_given_to_tune():
    space = parse_space({"spread": {"kind": "loguniform", "low": 0.05, "high": 0.5},
                         "regularization": {"kind": "uniform", "low": 0.0, "high": 1e-3},
                         "max_neurons": {"kind": "int", "low": 5, "high": 40},
                         "design": {"kind": "choice", "values": ["exact", "incremental"]},
                         "spread_search": False}, "rbf")
    assert space["spread"] == Dimension("spread", "loguniform", low=0.05, high=0.5)
    assert space["spread_search"] is False
    tuned = tune_space(space)
    assert set(tuned) == {"spread", "regularization", "max_neurons", "design"}   # the fixed value is no dimension
    assert (tuned["spread"].lower, tuned["spread"].upper) == (0.05, 0.5)
    assert (tuned["regularization"].lower, tuned["regularization"].upper) == (0.0, 1e-3)
    assert (tuned["max_neurons"].lower, tuned["max_neurons"].upper) == (5, 41)   # Tune's upper end is exclusive
    assert tuned["design"].categories == [0, 1]
    values = trial_values(space, {"spread": 0.125, "regularization": 2e-4, "max_neurons": 40, "design": 1})
    assert values == {"spread": 0.125, "regularization": 2e-4, "max_neurons": 40, "design": "incremental",
                      "spread_search": False}
    assert grid_size(space) is None


def test_a_grid_space_runs_its_whole_grid_and_choices_may_be_lists():
    space = parse_space({"hidden": {"kind": "grid", "values": [[4], [8], [4, 4]]},
                         "epochs": {"kind": "grid", "values": [2, 3]}}, "mlp")
    assert grid_size(space) == 6
    assert tune_space(space)["hidden"] == {"grid_search": [0, 1, 2]}
    assert trial_values(space, {"hidden": 2, "epochs": 0}) == {"hidden": [4, 4], "epochs": 2}


@pytest.mark.parametrize("doc, match", [
    ({"spread": {"kind": "normal", "low": 0, "high": 1}}, r"spread: unknown kind 'normal'; give one of choice"),
    ({"spread": {"kind": "uniform", "low": 0.5, "high": 0.5}}, r"spread: a uniform dimension needs finite numbers low < high"),
    ({"spread": {"kind": "uniform", "low": 0.1, "high": float("inf")}}, r"needs finite numbers low < high"),
    ({"spread": {"kind": "loguniform", "low": 0.0, "high": 1.0}}, r"a loguniform dimension needs 0 < low < high"),
    ({"spread": {"kind": "int", "low": 1.5, "high": 4}}, r"an int dimension needs integers low < high"),
    ({"spread": {"kind": "uniform", "low": 0.1}}, r"a uniform dimension takes high and low; high missing"),
    ({"spread": {"kind": "choice", "values": [0.1], "low": 0}}, r"a choice dimension takes values, not low"),
    ({"spread": {"kind": "choice", "values": []}}, r"spread: values must be a non-empty list"),
    ({"spread": {"kind": "grid", "values": [0.1, 0.1]}}, r"spread: values repeat"),
    ({"sprad": {"kind": "uniform", "low": 0.1, "high": 0.2}}, r"grnn has no hyper-parameter sprad; known: .*spread"),
    ({"spread": {"kind": "grid", "values": [0.1, 0.2]}, "seed": {"kind": "int", "low": 0, "high": 3}},
     r"grid dimensions cannot be mixed with int"),
    ({"spread": 0.1}, r"fixes every value and sweeps none"),
    ([], r"must be a YAML mapping of grnn hyper-parameters"),
])
def test_a_bad_space_is_refused_with_what_to_fix(doc, match):
    with pytest.raises(IkpipeError, match=match):
        parse_space(doc, "grnn")


def test_values_the_family_refuses_and_a_spread_the_search_would_override_are_refused_before_any_trial():
    space = parse_space({"spread": {"kind": "choice", "values": [0.1, -0.2]}}, "grnn")
    with pytest.raises(IkpipeError, match=r"space: spread = -0.2 is refused by grnn: .*spread"):
        check_space(space, "grnn", {}, PLANAR)
    searched = parse_space({"spread": {"kind": "uniform", "low": 0.1, "high": 0.2}}, "grnn")
    with pytest.raises(IkpipeError, match=r"spread_search: true, which picks the spread itself; add `spread_search: false`"):
        check_space(searched, "grnn", {"spread_search": True}, PLANAR)
    check_space(parse_space({"spread": {"kind": "uniform", "low": 0.1, "high": 0.2}, "spread_search": False},
                            "grnn"), "grnn", {"spread_search": True}, PLANAR)


def test_the_best_values_go_to_the_robots_entry_of_the_family():
    doc = {"families": ["grnn"], "train": {"grnn": {"spread": 0.2, "by_robot": {"titan2": {"spread": 0.05},
                                                                              "planar3r": {"seed": 3}}}}}
    out = best_params(doc, "grnn", "planar3r", {"spread": 0.11})
    assert out == {"families": ["grnn"], "train": {"grnn": {"spread": 0.2, "by_robot": {
        "titan2": {"spread": 0.05}, "planar3r": {"seed": 3, "spread": 0.11}}}}}
    assert doc["train"]["grnn"]["by_robot"]["planar3r"] == {"seed": 3}   # the sweep's params are not changed
    assert best_params({}, "rbf", "titan2", {"spread": 0.3}) == {"train": {"rbf": {"by_robot": {"titan2": {"spread": 0.3}}}}}


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "space.yaml").write_text("spread: {kind: loguniform, low: 0.05, high: 0.5}\n", encoding="utf-8")
    return tmp_path


@pytest.mark.parametrize("args, match", [
    (["--trials", "4"], r"dataset data/planar3r/dataset.h5 does not exist; make it with `dvc repro sample@planar3r`"),
    (["--trials", "0", "--data", "x.h5"], r"--trials must be a positive number of trials, got 0"),
    (["--trials", "4", "--objective", "p99"], r"--objective 'p99' is not available; choose val_mse .* suite_p95"),
    (["--trials", "4", "--space", "nowhere.yaml"], r"space file nowhere.yaml"),
])
def test_bad_input_is_one_line_and_exit_2(folder, args, match):
    result = runner.invoke(app, ["sweep", "planar3r", "grnn", *(["--space", "space.yaml"] if "--space" not in args
                                                                 else []), *args])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output
    assert re.search(match, " ".join(result.output.split())), result.output


def test_an_address_where_no_cluster_answers_is_refused_in_seconds(folder):
    sample(PLANAR, folder / "data.h5", n=60, seed=0, damping=0.01)
    result = runner.invoke(app, ["sweep", "planar3r", "grnn", "--space", "space.yaml", "--trials", "2",
                                 "--address", "127.0.0.1:9", "--data", "data.h5"])
    assert result.exit_code == 2, result.output
    assert "the Ray cluster at 127.0.0.1:9 does not answer" in " ".join(result.output.split())


@pytest.mark.slow
def test_a_sweep_on_a_two_node_cluster_finishes_every_trial_and_its_best_params_reproduce_it(folder, monkeypatch):
    import ray
    import ray._private.ray_constants
    from ray.cluster_utils import Cluster

    # loopback only: Ray otherwise turns 127.0.0.1 into the machine's network address when connecting
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    monkeypatch.setattr(ray._private.ray_constants, "ENABLE_RAY_CLUSTER", False)

    from ikpipe.stages.train import run as train
    from ikpipe.stages.sweep import run_sweep

    data = folder / "data.h5"
    sample(PLANAR, data, n=300, seed=2, damping=0.01)
    params = folder / "params.yaml"
    params.write_text(yaml.safe_dump({"train": {"grnn": {"base_rotation": True, "spread": 0.2}}}), encoding="utf-8")
    loopback = {"node_ip_address": "127.0.0.1", "num_cpus": 1}
    cluster = Cluster(initialize_head=True, head_node_args={**loopback, "include_dashboard": False})
    try:
        cluster.add_node(**loopback)
        cluster.wait_for_nodes()
        lines = []
        result = run_sweep(PLANAR, "grnn", data, folder / "space.yaml", trials=8, params_path=params,
                           out=folder / "best.yaml", address=cluster.address, max_concurrent=2, seed=1,
                           progress=lines.append)
        assert not ray.is_initialized()   # the sweep disconnected the driver
    finally:
        cluster.shutdown()
    assert [line.split(":")[0] for line in lines] == [f"trial {i}/8" for i in range(1, 9)]
    client = MlflowClient()
    parent = client.get_run(result["parent_run_id"])
    assert parent.info.status == "FINISHED"
    children = client.search_runs([parent.info.experiment_id],
                                  filter_string=f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert len(children) == 8 and {c.info.status for c in children} == {"FINISHED"}
    scores = {c.info.run_id: c.data.metrics["val_mse_label_units"] for c in children}
    best_id = min(scores, key=scores.get)
    workers = {process_record(client, c.info.run_id, folder / "records" / c.info.run_id)["pid"] for c in children}
    assert len(workers) >= 2   # the trials ran in more than one worker process
    written = yaml.safe_load((folder / "best.yaml").read_text(encoding="utf-8"))
    spread = written["train"]["grnn"]["by_robot"]["planar3r"]["spread"]
    assert spread == float(client.get_run(best_id).data.params["spread"])
    assert written["train"]["grnn"]["spread"] == 0.2 and 0.05 <= spread <= 0.5
    retrained = train(PLANAR, "grnn", data, folder / "retrained", params_path=folder / "best.yaml")
    assert math.isclose(retrained["val_mse"], scores[best_id], rel_tol=1e-12, abs_tol=0)
    assert Path(folder / "retrained" / "model" / "model.json").is_file()


@pytest.mark.slow
def test_asha_stops_mlp_trials_early_and_their_runs_end_finished(folder):
    from ikpipe.stages.sweep import run_sweep

    data = folder / "data.h5"
    sample(PLANAR, data, n=300, seed=0, damping=0.01)
    params = folder / "params.yaml"
    params.write_text(yaml.safe_dump({"train": {"mlp": {"trainer": "lm", "epochs": 30, "seed": 0}}}), encoding="utf-8")
    (folder / "space.yaml").write_text("hidden: {kind: choice, values: [[2], [12]]}\nmax_fail: 30\n", encoding="utf-8")
    lines = []
    result = run_sweep(PLANAR, "mlp", data, folder / "space.yaml", trials=6, params_path=params,
                       out=folder / "best.yaml", max_concurrent=2, seed=0, progress=lines.append)
    stopped = [o for o in result["trials"].values() if o["score"] is None]
    assert stopped and all(o["status"] == "FINISHED" and "stopped early by ASHA" in o["reason"] for o in stopped)
    client = MlflowClient()
    parent = client.get_run(result["parent_run_id"])
    children = client.search_runs([parent.info.experiment_id],
                                  filter_string=f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert len(children) == 6 and {c.info.status for c in children} == {"FINISHED"}
    early = [c for c in children if "val_mse_label_units" not in c.data.metrics]
    assert len(early) == len(stopped)
    assert all("stopped early" in c.data.tags["mlflow.note.content"] for c in early)
    assert sum("stopped early after" in line for line in lines) == len(stopped)


@pytest.mark.slow
def test_the_suite_objective_is_the_p95_that_ikpipe_eval_reports_for_the_best_values(folder):
    # the sweep scores each trial on the generalisation suite (open loop) and the best trial's score
    # is what the eval stage reports for a model trained with the written values
    from ikpipe.stages.evaluate import run as evaluate_stage
    from ikpipe.stages.sweep import run_sweep
    from ikpipe.stages.train import run as train

    data = folder / "data.h5"
    region = {"joints_deg": [None, [0, 130], [0, 130]], "radius": 0.8}
    from ikpipe.region import region_from_spec
    sample(PLANAR, data, n=400, seed=0, damping=0.01, region=region_from_spec(PLANAR, region, "test"))
    params = folder / "params.yaml"
    params.write_text(yaml.safe_dump({
        "train": {"grnn": {"base_rotation": True, "spread": 0.2}},
        "eval": {"modes": ["open"], "trajectories": {"planar3r": {"circle": {
            "radius": 0.1, "center_angle_deg": 0.0, "yaw_deg": 0.0, "tilt_deg": 0.0, "duration": 1.0, "dt": 0.01}}},
            "suite": {"count": 3, "duration": 2.0}}}), encoding="utf-8")
    (folder / "space.yaml").write_text("spread: {kind: grid, values: [0.05, 0.3]}\nspread_search: false\n",
                                       encoding="utf-8")
    result = run_sweep(PLANAR, "grnn", data, folder / "space.yaml", trials=None, params_path=params,
                       out=folder / "best.yaml", objective="suite_p95", progress=lambda line: None)
    scores = [o["score"] for o in result["trials"].values()]
    assert len(scores) == 2 and scores[0] != scores[1] and result["score"] == min(scores)
    train(PLANAR, "grnn", data, folder / "best", params_path=folder / "best.yaml")
    metrics = evaluate_stage(PLANAR, "grnn", folder / "best" / "eval", model_dir=folder / "best" / "model",
                             data=data, params_path=folder / "best.yaml", plot=False, progress=lambda line: None)
    assert math.isclose(metrics["suite.open.pos_err_max_p95"], result["score"], rel_tol=1e-12, abs_tol=0)
