"""The MLflow store and the sweep under faults: a full disk at any MLflow call (SQLite's "database or
disk is full", an artifact write with no space left), tracking URIs that cannot work (a relative SQLite
path, a pseudo file system, a database driver that is not installed), SIGTERM and SIGINT during a
sweep, and the temporary files of the MLflow Model logging after kill -9. Each case checks the exit
code, the one-line message, the outputs on disk and the status of every run."""

import errno
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from sqlalchemy import event
from sqlalchemy.engine import Engine
from typer.testing import CliRunner

from conftest import process_record
from ikpipe.cli import app
from test_reliability_faults import ENV, SHORT_EVAL, _alive, hidden_entries, stage_args, start, tree_bytes, wait_for

runner = CliRunner()
TINY = ["--set", "hidden=[4]", "--set", "epochs=2"]


def ikpipe_cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def one_line(result) -> str:
    """The error of a failed command: one line, the last (after the fit's progress lines), no traceback."""
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert "Traceback" not in result.output, result.output
    assert [line for line in lines if line.startswith("error:")] == lines[-1:], result.output
    return lines[-1]


def store_runs(uri: str) -> dict[str, tuple[str, str]]:
    """run id → (status, lifecycle stage) of every run in the SQLite store ``uri``."""
    with sqlite3.connect(uri[len("sqlite:///"):]) as db:
        return {row[0]: row[1:] for row in db.execute("SELECT run_uuid, status, lifecycle_stage FROM runs")}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with a planar3r dataset, an SQLite store, a model in ``old/``, its evaluation in ``ev/``
    and its text export in ``exp/``."""
    folder = tmp_path_factory.mktemp("mlflow_faults")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    (folder / "short.yaml").write_text(SHORT_EVAL)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        mp.chdir(folder)
        for args in (["sample", "planar3r", "--n", 600, "--out", folder / "d.h5"],
                     ["train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "old", *TINY],
                     ["eval", "planar3r", "mlp", "--model", folder / "old" / "model", "--data", folder / "d.h5",
                      "--out", folder / "ev", "--params", folder / "short.yaml", "--no-plots"],
                     ["export", "planar3r", "mlp", "--model", folder / "old" / "model", "--out", folder / "exp",
                      "--format", "text"]):
            result = ikpipe_cli(*args)
            assert result.exit_code == 0, result.output
    return folder, uri


# -- a full disk at any MLflow call --------------------------------------------------------------------

@pytest.fixture()
def full_disk(monkeypatch):
    """``full_disk(kind, table)`` makes the store's disk full for the next write: ``"sqlite"``, the next
    INSERT or UPDATE of ``table`` fails as SQLite fails it (sqlite3's OperationalError "database or disk
    is full", which SQLAlchemy and MLflow wrap as they do a real one); ``"artifact"``, the next artifact
    upload fails with ENOSPC. The disk is free again after that one write (space was freed), so the
    store can record the cleanup. Returns the list of what failed."""
    from mlflow.store.artifact.local_artifact_repo import LocalArtifactRepository

    failed, armed = [], {}

    def on_execute(conn, cursor, statement, parameters, context, executemany):
        words = statement.split()
        if armed.get("table") and words[0] in ("INSERT", "UPDATE") and armed["table"] in words[:3]:
            failed.append(statement)
            armed.clear()
            raise sqlite3.OperationalError("database or disk is full")

    def no_space(real):
        def upload(self, local, artifact_path=None):
            if armed.pop("artifact", None):
                failed.append(local)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.path.join(self.artifact_dir, "x"))
            return real(self, local, artifact_path)
        return upload

    event.listen(Engine, "before_cursor_execute", on_execute)
    for name in ("log_artifact", "log_artifacts"):
        monkeypatch.setattr(LocalArtifactRepository, name, no_space(getattr(LocalArtifactRepository, name)))

    def arm(kind: str, table: str | None = None):
        armed.update({"table": table} if kind == "sqlite" else {"artifact": True})
        return failed

    yield arm
    event.remove(Engine, "before_cursor_execute", on_execute)


def assert_store_full(result, failed, uri):
    assert failed, "the fault was never met"
    assert result.exit_code == 2, result.output
    line = " ".join(one_line(result).split())
    assert line.startswith("error: the disk of the MLflow store is full (")
    assert f"free space on the disk of {Path(uri[len('sqlite:///'):]).parent} (MLFLOW_TRACKING_URI {uri})" in line
    assert "the command's outputs were left as they were" in line


# the writes of a train: a fit curve's metrics, its params, the artifacts, the logged model, the end status
TRAIN_FAULTS = [("sqlite", "metrics"), ("sqlite", "params"), ("sqlite", "tags"), ("artifact", None),
                ("sqlite", "logged_models"), ("sqlite", "runs")]


@pytest.mark.parametrize("kind, table", TRAIN_FAULTS)
def test_a_full_store_disk_during_train_exits_2_writes_nothing_and_leaves_no_run(work, monkeypatch, full_disk,
                                                                                   kind, table):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    before = store_runs(uri)
    failed = []

    def arm_late(*args, **kwargs):   # runs and logged_models are written before the fit too: arm after those
        failed.append(full_disk(kind, table))
        return real_fit(*args, **kwargs)

    from ikpipe.models.base import Model
    real_fit = Model.fit
    if table in ("runs", "logged_models"):
        monkeypatch.setattr(Model, "fit", arm_late)
    else:
        failed.append(full_disk(kind, table))
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "new", *TINY)
    assert_store_full(result, failed[0], uri)
    assert not (folder / "new").exists() and hidden_entries(folder, "new") == []
    new = {run_id: state for run_id, state in store_runs(uri).items() if run_id not in before}
    assert all(state == ("FAILED", "deleted") for state in new.values()), new   # the store could record that
    assert "RUNNING" not in {status for status, _ in store_runs(uri).values()}


@pytest.mark.parametrize("kind, table", [("sqlite", "metrics"), ("sqlite", "tags"), ("artifact", None),
                                         ("sqlite", "experiment_tags")])
def test_a_full_store_disk_during_eval_exits_2_and_keeps_the_old_evaluation(work, monkeypatch, full_disk,
                                                                             kind, table):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    client = MlflowClient(tracking_uri=uri)
    run = client.get_run(json.loads((folder / "old" / "mlflow_run.json").read_text())["run_id"])
    # values the eval must change (the store writes no unchanged tag): its description, its runs view
    client.set_tag(run.info.run_id, "mlflow.note.content", "stale")
    client.set_experiment_tag(run.info.experiment_id, "mlflow.sharedViewState.ikpipe", "stale")
    old, before = tree_bytes(folder / "ev"), store_runs(uri)
    failed = full_disk(kind, table)
    result = ikpipe_cli("eval", "planar3r", "mlp", "--model", folder / "old" / "model", "--data", folder / "d.h5",
                        "--out", folder / "ev", "--params", folder / "short.yaml", "--no-plots")
    assert_store_full(result, failed, uri)
    assert tree_bytes(folder / "ev") == old and hidden_entries(folder, "ev") == []
    assert store_runs(uri) == before


@pytest.mark.parametrize("kind, table", [("sqlite", "metrics"), ("artifact", None)])
def test_a_full_store_disk_during_export_exits_2_and_keeps_the_old_export(work, monkeypatch, full_disk, kind, table):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    old, before = tree_bytes(folder / "exp"), store_runs(uri)
    failed = full_disk(kind, table)
    result = ikpipe_cli("export", "planar3r", "mlp", "--model", folder / "old" / "model", "--out", folder / "exp",
                        "--format", "text", "--n-verify", 1000)
    assert_store_full(result, failed, uri)
    assert tree_bytes(folder / "exp") == old and hidden_entries(folder, "exp") == []
    assert store_runs(uri) == before


@pytest.fixture()
def small_disk(tmp_path):
    """A 4 MiB tmpfs mounted at ``tmp_path/disk`` (root only: skipped elsewhere), unmounted after the test."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if shutil.which("mount") is None or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(disk)],
                                                        capture_output=True).returncode != 0:
        pytest.skip("mounting a tmpfs needs root")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=True)


def fill(disk: Path) -> Path:
    """Fill the file system of ``disk`` to the last block with one file; returns it."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as file:
        for block in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    file.write(b"\0" * block)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    return filler


def test_a_store_on_a_really_full_disk_fails_train_eval_and_export_in_one_line_and_changes_nothing(
        work, small_disk, tmp_path, monkeypatch):
    folder, _ = work
    uri = f"sqlite:///{small_disk / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    model = tmp_path / "old" / "model"
    commands = {"train": ["train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", tmp_path / "old", *TINY],
                "eval": ["eval", "planar3r", "mlp", "--model", model, "--data", folder / "d.h5", "--out",
                         tmp_path / "ev", "--params", folder / "short.yaml", "--no-plots"],
                "export": ["export", "planar3r", "mlp", "--model", model, "--out", tmp_path / "exp",
                           "--format", "text"]}
    for args in commands.values():
        result = ikpipe_cli(*args)
        assert result.exit_code == 0, result.output
    before, outputs = store_runs(uri), {name: tree_bytes(tmp_path / name) for name in ("old", "ev", "exp")}
    filler = fill(small_disk)
    for stage, args in commands.items():
        result = ikpipe_cli(*args)
        assert result.exit_code == 2, (stage, result.output)
        line = " ".join(one_line(result).split())
        assert line.startswith("error: the disk of the MLflow store is full (database or disk is full), so the run "
                               f"could not be recorded: free space on the disk of {small_disk}"), line
        assert {name: tree_bytes(tmp_path / name) for name in ("old", "ev", "exp")} == outputs, stage
        assert sorted(p.name for p in tmp_path.iterdir()) == ["disk", "ev", "exp", "old"]
        assert store_runs(uri) == before, stage
    filler.unlink()                                     # room again: the store took no harm
    result = ikpipe_cli(*commands["eval"])
    assert result.exit_code == 0, result.output
    assert store_runs(uri) == before


# -- tracking URIs that cannot work, found before any work ---------------------------------------------

def test_a_relative_sqlite_store_is_the_one_in_the_working_folder_for_train_eval_and_export(work, tmp_path,
                                                                                            monkeypatch):
    folder, _ = work
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:///relative.db")
    for args in (["train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", "m", *TINY],
                 ["eval", "planar3r", "mlp", "--model", "m/model", "--data", folder / "d.h5", "--out", "ev",
                  "--params", folder / "short.yaml", "--no-plots"],
                 ["export", "planar3r", "mlp", "--model", "m/model", "--out", "exp", "--format", "text"]):
        result = ikpipe_cli(*args)
        assert result.exit_code == 0, result.output
        assert "not logged" not in result.output
    run_id = json.loads((tmp_path / "m" / "mlflow_run.json").read_text())["run_id"]
    uri = f"sqlite:///{tmp_path / 'relative.db'}"
    assert store_runs(uri) == {run_id: ("FINISHED", "active")}
    metrics = MlflowClient(tracking_uri=uri).get_run(run_id).data.metrics
    assert {"test_mse_label_units", "suite_open_pos_err_max_p95_m", "export_text_max_rel_err"} <= set(metrics)
    artifacts = tmp_path / "mlartifacts"                 # beside the database, as for the default store
    assert list(artifacts.rglob("MLmodel")) and list(artifacts.rglob("metrics.json"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ev", "exp", "m", "mlartifacts", "relative.db"]


@pytest.mark.parametrize("stage", ["train", "eval-dls", "sweep"])
def test_a_store_on_a_pseudo_file_system_is_refused_in_seconds(work, monkeypatch, stage):
    # root may "write" to /proc, where nothing can be created: MLflow retried opening it for minutes
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:////proc/mlflow.db")
    args = ["sweep", "planar3r", "grnn", "--space", folder / "space.yaml", "--trials", 2, "--data", folder / "d.h5",
            "--out", folder / "new.yaml"] if stage == "sweep" else stage_args(folder, stage)
    (folder / "space.yaml").write_text("spread: {kind: loguniform, low: 0.05, high: 0.5}\nspread_search: false\n")
    started = time.monotonic()
    result = ikpipe_cli(*args)
    assert time.monotonic() - started < 15
    assert result.exit_code == 2, result.output
    assert " ".join(one_line(result).split()) == (
        "error: the folder /proc of the MLflow store sqlite:////proc/mlflow.db (MLFLOW_TRACKING_URI) is no folder "
        "where files can be created (No such file or directory); create it or set MLFLOW_TRACKING_URI to a store "
        "in a writable folder")
    assert not (folder / "new").exists() and not (folder / "new.yaml").exists() and hidden_entries(folder, "new") == []


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_store_path_that_is_no_regular_file_is_refused_before_any_work(work, tmp_path, monkeypatch, kind):
    # a device there made train exit 1 with "disk I/O error" and SQLite create <device>-journal beside it
    folder, _ = work
    store = tmp_path / "mlflow.db"
    os.mkfifo(store) if kind == "fifo" else store.mkdir()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{store}")
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", tmp_path / "m", *TINY)
    assert result.exit_code == 2
    assert one_line(result) == (f"error: the MLflow store {store} (MLFLOW_TRACKING_URI) is not a regular file; point "
                                "MLFLOW_TRACKING_URI at a new or existing mlflow.db")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mlflow.db"]


# `python -m ikpipe ARGS` that sends itself SIGTERM in the middle of the table migrations of a new
# store: as the first statement on one of alembic's temporary batch tables runs
TERM_IN_MIGRATIONS = """
import os, signal, sys
from sqlalchemy import event
from sqlalchemy.engine import Engine
from ikpipe.cli import run
sent = []
@event.listens_for(Engine, "before_cursor_execute")
def term(conn, cursor, statement, parameters, context, executemany):
    if "_alembic_tmp_" in statement and not sent:
        sent.append(statement)
        os.kill(os.getpid(), signal.SIGTERM)
sys.argv = ["ikpipe", *sys.argv[1:]]
run()
"""


def test_sigterm_while_a_new_store_creates_its_tables_leaves_a_store_the_next_command_uses(work, tmp_path):
    # the migrations stopped half-way left tables no later command could open (exit 1, "duplicate column")
    folder, _ = work
    uri = f"sqlite:///{tmp_path / 'new.db'}"
    env = {**ENV, "MLFLOW_TRACKING_URI": uri}
    args = ["train", "planar3r", "mlp", "--data", folder / "d.h5", *TINY]
    proc = subprocess.run([sys.executable, "-c", TERM_IN_MIGRATIONS, *map(str, args), "--out", tmp_path / "m1"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 143, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "m1").exists()
    proc = subprocess.run([sys.executable, "-m", "ikpipe", *map(str, args), "--out", tmp_path / "m2"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert [status for status, _ in store_runs(uri).values()] == ["FINISHED"]


POSTGRES_PACKAGES = {"psycopg2": "psycopg2-binary", "psycopg": "psycopg[binary]"}
"""The pip package of each PostgreSQL driver SQLAlchemy may choose by default."""


@pytest.mark.parametrize("uri, module, package", [
    ("postgresql://ikpipe:secret@localhost/mlflow", None, None),
    ("postgresql+pg8000://ikpipe:secret@localhost/mlflow", "pg8000", "pg8000"),
    ("mysql+pymysql://ikpipe:secret@localhost/mlflow", "pymysql", "PyMySQL"),
    ("databricks", "databricks.sdk", "databricks-sdk"),
    ("databricks://profile", "databricks.sdk", "databricks-sdk"),
])
@pytest.mark.parametrize("stage", ["train", "eval", "export"])
def test_a_store_whose_driver_is_not_installed_names_the_package_before_any_work(work, monkeypatch, uri, module,
                                                                                  package, stage):
    from sqlalchemy.engine import make_url

    folder, _ = work
    if module is None:   # the database's default driver, as this SQLAlchemy chooses it
        module = make_url(uri).get_dialect().driver
        package = POSTGRES_PACKAGES[module]
    monkeypatch.setitem(sys.modules, module, None)      # not installed (None: its import fails)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    started = time.monotonic()
    result = ikpipe_cli(*stage_args(folder, stage))
    assert time.monotonic() - started < 10
    assert result.exit_code == 2, result.output
    line = " ".join(one_line(result).split())
    scheme = "databricks" if uri.startswith("databricks") else uri.split(":")[0].split("+")[0]
    assert line == (f"error: the {scheme} tracking store of MLFLOW_TRACKING_URI needs the Python module {module}, "
                    f"which is not installed: pip install '{package}', or set MLFLOW_TRACKING_URI to another store "
                    "(unset: sqlite:///<working folder>/mlflow.db)")
    assert "secret" not in result.output                # the URI's password is not shown
    assert not (folder / "new").exists() and hidden_entries(folder, "new") == []


def test_databricks_without_credentials_is_one_line_before_any_work(work, tmp_path):
    # a subprocess: MLflow's warning goes to the stderr its logging was set up with
    pytest.importorskip("databricks.sdk")
    folder, _ = work
    env = {k: v for k, v in ENV.items() if not k.startswith("DATABRICKS_")}
    proc = subprocess.run([sys.executable, "-m", "ikpipe", *map(str, stage_args(folder, "train"))], cwd=tmp_path,
                          env={**env, "MLFLOW_TRACKING_URI": "databricks", "HOME": str(tmp_path)},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("error: the Databricks tracking store databricks (MLFLOW_TRACKING_URI) cannot be "
                                  "used (")
    assert "configure its authentication (e.g. DATABRICKS_HOST and DATABRICKS_TOKEN" in proc.stderr
    assert not (folder / "new").exists()


# -- a sweep interrupted -------------------------------------------------------------------------------

@pytest.mark.slow
def test_sigterm_during_a_sweep_exits_143_and_ends_the_sweep_and_its_trials_killed(work, tmp_path, tmp_path_factory):
    # Ray replaced ikpipe's SIGTERM handler (a stack dump, exit 134, runs left RUNNING) and swallows
    # the exception of a signal met while it waits; the trials fit for hours unless stopped
    folder, _ = work
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    (tmp_path / "space.yaml").write_text("hidden: {kind: choice, values: [[40, 40], [30, 30]]}\nepochs: 100000\n"
                                         "max_fail: 100000\nmin_grad: 0\n")
    proc = start("sweep", "planar3r", "mlp", "--space", "space.yaml", "--trials", 4, "--max-concurrent", 2,
                 "--data", folder / "d.h5", "--out", "best.yaml", cwd=tmp_path, env={**ENV, "MLFLOW_TRACKING_URI": uri})

    def trials_running():
        try:
            return [status for status, _ in store_runs(uri).values()].count("RUNNING") == 3
        except sqlite3.Error:   # the store is still being created
            return False

    try:
        wait_for(trials_running, proc, timeout=240)
        time.sleep(1.0)                                # the trials are inside their fits
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert err.splitlines()[-1] == "interrupted by SIGTERM: removing partial outputs, exit code 143"
    assert "SIGTERM received" not in err and "Traceback" not in err
    client = MlflowClient(tracking_uri=uri)
    found = client.search_runs([client.get_experiment_by_name("planar3r").experiment_id])
    assert sorted(run.info.status for run in found) == ["KILLED"] * 3
    trials = [run for run in found if run.data.tags["ikpipe.kind"] == "sweep-trial"]
    assert [run.data.tags["ikpipe.ended"] for run in trials] == ["the sweep was interrupted (SIGTERM)"] * 2
    records = tmp_path_factory.mktemp("records")   # outside the project folder checked below
    workers = {process_record(client, run.info.run_id, records / run.info.run_id)["pid"] for run in trials}
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)]  # Ray was shut down: no trial goes on fitting
    # no best.yaml and no partial output: the store (its database and the runs' artifacts) and the input only
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mlartifacts", "mlflow.db", "space.yaml"]


# -- kill -9 while MLflow logs a model --------------------------------------------------------------

# `python -m ikpipe ARGS` killed outright (SIGKILL) inside MLflow's logging of the model, once MLflow
# has written the model into its temporary folders
KILL_INSIDE_MODEL_LOGGING = """
import os, signal, sys
import mlflow.pyfunc
from ikpipe.cli import run
real = mlflow.pyfunc.save_model
def save_then_die(*args, **kwargs):
    real(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGKILL)
mlflow.pyfunc.save_model = save_then_die
sys.argv = ["ikpipe", *sys.argv[1:]]
run()
"""


def test_mlflows_temporary_folders_that_kill_9_leaves_are_removed_by_the_next_run(work, tmp_path):
    folder, _ = work
    system_tmp = tmp_path / "tmp"
    system_tmp.mkdir()
    env = {**ENV, "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}", "TMPDIR": str(system_tmp)}
    proc = subprocess.Popen([sys.executable, "-c", KILL_INSIDE_MODEL_LOGGING, "train", "planar3r", "mlp", "--data",
                             str(folder / "d.h5"), "--out", str(tmp_path / "m"), *TINY], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL, err
    left = sorted(system_tmp.iterdir())
    assert [p.name.startswith(f".mlflow.ikpipe-{proc.pid}@") for p in left] == [True], left
    assert list(left[0].rglob("MLmodel"))               # the model MLflow was logging
    nxt = subprocess.run([sys.executable, "-m", "ikpipe", "train", "planar3r", "mlp", "--data", str(folder / "d.h5"),
                          "--out", str(tmp_path / "m"), *TINY], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    assert nxt.returncode == 0, nxt.stderr
    assert f"removed 1 leftover(s) of interrupted ikpipe runs (process {proc.pid} gone): {left[0]}" in nxt.stderr
    assert sorted(system_tmp.iterdir()) == []           # and its own folder went when it ended
