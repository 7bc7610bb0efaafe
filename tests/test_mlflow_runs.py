"""MLflow runs (ikpipe.mlflow_runs): embedded SQLite by default, run per robot × family,
run id kept beside the model folder, resumed by later stages. Read back through MlflowClient."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

from conftest import STUDY_TRAJECTORIES, trajectories
from ikpipe import __version__, mlflow_runs
from ikpipe.mlflow_runs.store import check_form
from ikpipe.cli import app
from ikpipe.errors import IkpipeError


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
    assert mlflow_runs.tracking_uri() == f"sqlite:///{tmp_path.resolve() / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://example:5000")
    assert mlflow_runs.tracking_uri() == "http://example:5000"


def test_run_records_params_tags_metrics_and_artifacts_and_is_resumed(uri, tmp_path):
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    (model_dir / "model.json").write_text("{}")
    with mlflow_runs.start_model_run("robotA", "mlp", {"hidden": [30, 30], "trainer": "lm", "nested": {"k": 1}},
                                     {"region": "0123abcd4567"}, {"dataset_hash": "abc123"}) as run:
        for step in (1, 2, 3):
            run.log_metrics({"train_mse": 1.0 / step, "note": "skipped"}, step=step)
        assert run.save_id(tmp_path) == tmp_path / "mlflow_run.json"
    record = json.loads((tmp_path / "mlflow_run.json").read_text())
    assert record["run_id"] == run.run_id and record["experiment"] == "robotA" and record["family"] == "mlp"
    assert mlflow_runs.read_run_id(model_dir) == run.run_id     # kept beside the model folder, not in it
    resumed = mlflow_runs.find_model_run(model_dir)
    resumed.log_metrics({"eval_rms": 0.5})
    resumed.log_artifacts([model_dir])

    client = MlflowClient(tracking_uri=uri)
    got = client.get_run(run.run_id)
    assert client.get_experiment(got.info.experiment_id).name == "robotA"
    assert got.info.status == "FINISHED" and got.info.run_name == "robotA-mlp"
    assert got.data.params["hidden"] == "[30, 30]" and got.data.params["nested.k"] == "1"
    # tags are what a user filters by; what the process was is the run's ikpipe/process.json
    assert {k for k in got.data.tags if not k.startswith("mlflow.")} == {"git_commit", "robot", "family", "region"}
    assert got.data.tags["region"] == "0123abcd4567" and got.data.tags["robot"] == "robotA"
    process = json.loads(Path(client.download_artifacts(run.run_id, "ikpipe/process.json", str(tmp_path))).read_text())
    assert process["dataset_hash"] == "abc123" and process["ikpipe_version"] == __version__
    assert process["pid"] == os.getpid() and process["host"] == os.uname().nodename.split(".")[0]
    assert [m.value for m in client.get_metric_history(run.run_id, "train_mse")] == [1.0, 0.5, 1.0 / 3]
    assert got.data.metrics["eval_rms"] == 0.5 and "note" not in got.data.metrics
    assert [a.path for a in client.list_artifacts(run.run_id, "model")] == ["model/model.json"]
    assert not (tmp_path / "mlruns").exists()


def test_a_failing_run_is_marked_failed(uri, tmp_path):
    with pytest.raises(RuntimeError, match="^boom$"):      # the run's own error goes through unchanged
        with mlflow_runs.start_model_run("robotB", "rbf", {"spread": 1.0}) as run:
            raise RuntimeError("boom")
    assert MlflowClient(tracking_uri=uri).get_run(run.run_id).info.status == "FAILED"


def test_a_model_without_a_reachable_run_says_why(uri, tmp_path, monkeypatch):
    with pytest.raises(mlflow_runs.RunUnavailable, match="no .*mlflow_run.json beside the model folder") as no_id:
        mlflow_runs.find_model_run(tmp_path / "model")
    assert no_id.value.no_run_id
    (tmp_path / "mlflow_run.json").write_text(json.dumps({"run_id": "0123456789abcdef"}))
    with pytest.raises(mlflow_runs.RunUnavailable, match="0123456789abcdef .* is not in") as missing_run:
        mlflow_runs.find_model_run(tmp_path / "model")
    assert not missing_run.value.no_run_id
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'gone' / 'mlflow.db'}")
    with pytest.raises(mlflow_runs.RunUnavailable, match="store .* does not exist"):
        mlflow_runs.find_model_run(tmp_path / "model")
    assert not (tmp_path / "gone").exists()            # a missing store is never created


def test_an_interrupted_run_is_marked_killed_and_records_its_process(uri, tmp_path):
    with pytest.raises(KeyboardInterrupt, match="^$"):
        with mlflow_runs.start_model_run("robotB", "grnn", {"spread": 1.0}) as run:
            raise KeyboardInterrupt
    client = MlflowClient(tracking_uri=uri)
    got = client.get_run(run.run_id)
    process = json.loads(Path(client.download_artifacts(run.run_id, "ikpipe/process.json", str(tmp_path))).read_text())
    assert got.info.status == "KILLED" and process["pid"] == os.getpid()


@pytest.mark.parametrize("good, near_miss", [
    ("sqlite:////abs/mlflow.db", "sqlite://abs/mlflow.db"), ("http://localhost:5000", "http://"),
    ("https://mlflow.example.org", "https:///mlflow"), ("postgresql+psycopg2://u:p@db/mlflow", "postgres://u:p@db/m"),
    ("mysql://db/m", "mysq://db/m"), ("databricks", "databrick")])
def test_the_accepted_tracking_uris_pass_the_form_check_and_their_near_misses_do_not(good, near_miss):
    check_form(good)
    with pytest.raises(IkpipeError, match=f"MLFLOW_TRACKING_URI={re.escape(repr(near_miss))} is not a tracking store"):
        check_form(near_miss)


@pytest.mark.parametrize("bad", ["nonsense://x", "mlflow.db", "sqlite://relative.db", "http://", "file:///tmp/mlruns"])
def test_other_tracking_uris_are_refused_naming_the_variable_and_the_accepted_forms(bad, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", bad)
    with pytest.raises(IkpipeError, match=r"^MLFLOW_TRACKING_URI=.* is not a tracking store ikpipe can use; "
                                          r"give sqlite:///ABSOLUTE/PATH/mlflow.db, http\(s\)://HOST:PORT"):
        mlflow_runs.check_store()


def test_a_store_in_a_missing_folder_is_refused_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'no' / 'mlflow.db'}")
    with pytest.raises(IkpipeError, match=r"the folder .*no of the MLflow store .* does not exist"):
        mlflow_runs.check_store(create=True)
    assert mlflow_runs.check_store() == f"sqlite:///{tmp_path / 'no' / 'mlflow.db'}"   # read-only use: checked later
    assert not (tmp_path / "no").exists()


def test_flatten_params_truncates_long_values():
    flat = mlflow_runs.flatten_params({"a": {"b": "x" * 10000}, "c": None, "d": True})
    assert len(flat["a.b"]) == mlflow_runs.MAX_PARAM_CHARS and flat["c"] == "null" and flat["d"] == "true"


def test_mlflow_runs_is_the_only_package_importing_mlflow_and_only_stages_import_it():
    package = Path(mlflow_runs.__file__).parent
    root = package.parent
    sources = {p.relative_to(root).as_posix(): p.read_text() for p in root.rglob("*.py")}
    importers = sorted(name for name, text in sources.items()
                       if re.search(r"^\s*(import|from) mlflow(\.|\s|$)", text, re.MULTILINE))
    assert importers and all(name.startswith("mlflow_runs/") for name in importers), importers
    users = sorted(name for name, text in sources.items()
                   if "mlflow_runs" in text and not name.startswith("mlflow_runs/"))
    assert users and all(name.startswith("stages/") for name in users), users


# -- the run view: a few headline metrics with units, DLS figures in the DLS's run only -----------------

TITAN_SHORT = {name: {"duration": 0.25} for name in STUDY_TRAJECTORIES["titan2"]}
"""Every study trajectory of titan2 (four: the most any robot has), a quarter second each."""
UNIT_SUFFIX = re.compile(r"(_inch|_us|_s|_ratio_to_dls|_label_units|_normalised|_steps|_max_rel_err)$|^epochs$")
"""How every metric name of a run ends: a unit, or what the number is relative to."""


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory):
    """The smoke path on titan2 (inch): sample, train an MLP, eval the DLS and the MLP, export the MLP,
    all logged to a fresh store; returns the folder, the store and the two runs."""
    folder = tmp_path_factory.mktemp("smoke")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    (folder / "params.yaml").write_text(yaml.safe_dump({"eval": {
        "trajectories": trajectories({"titan2": TITAN_SHORT}), "timing_repeats": 1, "timing_steps": 5,
        "suite": {"count": 2, "duration": 0.5}}}))
    steps = [("sample", "titan2", "--n", 200, "--seed", 0, "--out", folder / "ds.h5", "--region",
              "{joints_deg: [null, null, [-180, 0], null, null, null], reference_deg: [0, 60, -110, 30, 0, 0], "
              "radius: 12.0, cone_deg: 25.0}"),
             ("train", "titan2", "mlp", "--data", folder / "ds.h5", "--out", folder / "mlp", "--set", "hidden=[6]",
              "--set", "epochs=3", "--set", "features=sincos"),
             ("eval-dls", "titan2", "--data", folder / "ds.h5", "--out", folder / "dls", "--params",
              folder / "params.yaml", "--no-plots"),
             ("eval", "titan2", "mlp", "--model", folder / "mlp" / "model", "--data", folder / "ds.h5", "--out",
              folder / "mlp" / "eval", "--reference", folder / "dls" / "reference.h5", "--params",
              folder / "params.yaml", "--no-plots"),
             ("export", "titan2", "mlp", "--model", folder / "mlp" / "model", "--out", folder / "mlp" / "export")]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        for args in steps:
            result = CliRunner().invoke(app, [str(a) for a in args])
            assert result.exit_code == 0, (args[:2], result.output)
    client = MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name("titan2")
    runs = {r.data.tags["family"]: r for r in client.search_runs([exp.experiment_id])}
    return folder, client, exp, runs


def test_a_smoke_run_logs_at_most_30_metrics_each_named_with_its_unit(smoke_runs):
    _, _, _, runs = smoke_runs
    assert sorted(runs) == ["dls", "mlp"]
    for family, run in runs.items():
        names = sorted(run.data.metrics)
        assert 10 <= len(names) <= 30, (family, len(names), names)
        assert [n for n in names if not UNIT_SUFFIX.search(n)] == [], family
    for name in ("path3d", "circle", "rectangle", "teleop"):
        assert {f"{name}_open_pos_err_max_inch", f"{name}_closed_pos_err_max_inch"} <= set(runs["mlp"].data.metrics)


def test_the_dls_figures_are_in_the_dls_run_only(smoke_runs):
    folder, _, _, runs = smoke_runs
    family, dls = runs["mlp"].data.metrics, runs["dls"].data.metrics
    assert not [n for n in family if "dls" in n.replace("_ratio_to_dls", "")]
    # the DLS's run is the yardstick: each ratio 1, so a table sorted or compared by a ratio reads 1 there
    assert {n: v for n, v in dls.items() if "ratio_to_dls" in n} == {n: 1.0 for n in family if "ratio_to_dls" in n}
    assert runs["dls"].data.tags["yardstick"] == "true" and "yardstick" not in runs["mlp"].data.tags
    written = json.loads((folder / "mlp" / "eval" / "metrics.json").read_text())   # the DVC metrics keep it all
    for name in ("path3d", "teleop"):
        for loop in ("open", "closed"):
            key = f"{name}_{loop}_pos_err_max_inch"
            assert family[key] == pytest.approx(written[f"{name}.{loop}.pos_err_max"], rel=1e-12)
            assert dls[key] == pytest.approx(written[f"{name}.{loop}.dls_pos_err_max"], rel=1e-12)
            assert family[key] / dls[key] == pytest.approx(written[f"{name}.{loop}.pos_err_max_ratio"], rel=1e-9)
    assert family["suite_open_pos_err_max_p95_inch"] == pytest.approx(written["suite.open.pos_err_max_p95"])
    assert dls["suite_open_pos_err_max_p95_inch"] == pytest.approx(written["suite.open.dls_pos_err_max_p95"])
    assert family["suite_open_pos_err_max_p95_ratio_to_dls"] == \
        pytest.approx(written["suite.open.pos_err_max_p95_ratio"])


def test_train_errors_are_named_by_their_labels_and_detail_goes_to_json_artifacts(smoke_runs):
    folder, client, _, runs = smoke_runs
    run = runs["mlp"]
    written = json.loads((folder / "mlp" / "train_metrics.json").read_text())
    assert run.data.metrics["test_mse_label_units"] == pytest.approx(written["test_mse"], rel=1e-12)
    assert run.data.metrics["train_mse_normalised"] == pytest.approx(
        np.mean([g["train_mse_normalised"] for g in written["groups"]]), rel=1e-12)
    artifacts = {a.path for path in ("train", "eval") for a in client.list_artifacts(run.info.run_id, path)}
    assert {"train/fit_history.json", "train/train_metrics.json", "eval/timing.json", "eval/metrics.json"} <= artifacts
    history = json.loads(Path(client.download_artifacts(run.info.run_id, "train/fit_history.json",
                                                        str(folder))).read_text())
    assert sorted({h["group"] for h in history}) == list(range(len(written["groups"])))   # every sub-model's steps
    assert [h["step"] for h in history if h["group"] == 0] == [1, 2, 3]


def test_each_run_has_a_one_line_description_and_the_experiment_opens_on_model_training(smoke_runs):
    _, _, exp, runs = smoke_runs
    assert exp.tags["mlflow.experimentKind"] == "custom_model_development"
    mlp, dls = (runs[f].data.tags["mlflow.note.content"] for f in ("mlp", "dls"))
    assert "\n" not in mlp and "\n" not in dls
    assert mlp.startswith("titan2 mlp: ") and "suite p95" in mlp and " inch" in mlp and "x the DLS" in mlp
    assert "test MSE" in mlp and " us per step" in mlp
    assert dls.startswith("titan2 exact DLS reference (the yardstick") and "x the DLS" not in dls
    assert re.search(r"damping \d[\d.e-]* inch", dls)


def test_trial_runs_left_running_end_with_their_reason_as_the_note_unless_they_left_one(uri):
    client = MlflowClient(uri)
    experiment = client.create_experiment("close-trials")
    parent = client.create_run(experiment).info.run_id
    described, silent, lost = (client.create_run(experiment, tags={"mlflow.parentRunId": parent}).info.run_id
                               for _ in range(3))
    client.set_tag(described, "mlflow.note.content", "stopped early by Tune's scheduler (ASHA) after 3 epoch(s)")
    outcomes = {described: ("FINISHED", "stopped early by ASHA after 3 epoch(s)"),
                silent: ("FINISHED", "stopped early by ASHA after 5 epoch(s)")}
    ended = mlflow_runs.close_trial_runs(uri, parent, outcomes)
    assert sorted(ended) == sorted([described, silent, lost])
    runs = {run_id: client.get_run(run_id) for run_id in ended}
    assert runs[described].data.tags["mlflow.note.content"].startswith("stopped early by Tune's scheduler")
    assert runs[silent].data.tags["mlflow.note.content"] == "stopped early by ASHA after 5 epoch(s)"
    assert runs[lost].data.tags["mlflow.note.content"] == "its trial ended without a result (worker lost)"
    assert [runs[r].info.status for r in (described, silent, lost)] == ["FINISHED", "FINISHED", "FAILED"]
