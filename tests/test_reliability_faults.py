"""Faults survived with nothing lost or left behind: SIGTERM/SIGHUP and kill -9 during sample and
train, a misconfigured or unreachable MLflow, a full disk during sample, requests larger than the
disk or the memory (the machine's, or the room under an address-space limit). Each case checks the
exit code, the message and what is on disk afterwards (the old output intact, no temporary file or
staging folder, no MLflow run left RUNNING)."""

import errno
import json
import os
import re
import resource
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from typer.testing import CliRunner

import ikpipe
from ikpipe import resources
from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.fileio import atomic_output
from ikpipe.kinematics import load_robot
from ikpipe.mlflow_runs import serve_artifacts_locally

runner = CliRunner()
ENV = {**os.environ, "PYTHONPATH": str(Path(ikpipe.__file__).parent.parent)}
LONG_TRAIN = ["--set", "hidden=[40,40]", "--set", "epochs=100000", "--set", "max_fail=100000",
              "--set", "min_grad=0"]


def ikpipe_cli(*args):
    return runner.invoke(app, [str(a) for a in args])


def start(*args, cwd, env=None, **kwargs) -> subprocess.Popen:
    """`python -m ikpipe ARGS` in a subprocess, stderr captured."""
    return subprocess.Popen([sys.executable, "-m", "ikpipe", *map(str, args)], cwd=cwd, env=env or ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **kwargs)


def wait_for(condition, proc: subprocess.Popen, timeout: float = 60.0):
    """Poll ``condition()`` until it is truthy (returned), failing if ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the command never reached the state to interrupt")


def hidden_entries(folder: Path, name: str) -> list[str]:
    """Temporary files and staging folders of ``folder/name`` (``.name.*``, ``.old.name.*``)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith((f".{name}.", f".old.{name}.")))


def tree_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def runs(uri: str) -> dict[str, str]:
    """run id → status of every run in the SQLite store ``uri`` (read with sqlite3: fast to poll)."""
    with sqlite3.connect(uri[len("sqlite:///"):]) as db:
        return dict(db.execute("SELECT run_uuid, status FROM runs"))


def new_running(uri: str, before) -> list[str]:
    return [run_id for run_id, status in runs(uri).items() if status == "RUNNING" and run_id not in before]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with a planar3r dataset, an SQLite store and a model trained into ``old/``."""
    folder = tmp_path_factory.mktemp("faults")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        mp.chdir(folder)
        assert ikpipe_cli("sample", "planar3r", "--n", 2000, "--out", folder / "d.h5").exit_code == 0
        result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "old",
                            "--set", "hidden=[4]", "--set", "epochs=2")
        assert result.exit_code == 0, result.output
    return folder, uri


# -- signals -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_a_signal_during_sample_removes_the_temporary_file_and_keeps_the_old_dataset(tmp_path, sig):
    out = tmp_path / "d.h5"
    assert ikpipe_cli("sample", "titan2", "--n", 100, "--out", out).exit_code == 0
    old = out.read_bytes()
    proc = start("sample", "titan2", "--n", 1_000_000, "--out", out, cwd=tmp_path)
    wait_for(lambda: hidden_entries(tmp_path, "d.h5"), proc)
    time.sleep(0.5)                                    # inside the HDF5 writing
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig
    assert err.splitlines() == [f"interrupted by {signal.Signals(sig).name}: removing partial outputs, "
                                f"exit code {128 + sig}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"] and out.read_bytes() == old


def test_sigterm_during_train_ends_the_run_killed_and_removes_the_staging_folder(work):
    folder, uri = work
    old = tree_bytes(folder / "old")
    before = runs(uri)
    proc = start("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "old", *LONG_TRAIN,
                 cwd=folder, env={**ENV, "MLFLOW_TRACKING_URI": uri})
    wait_for(lambda: new_running(uri, before), proc)
    time.sleep(0.5)                                    # inside the fit
    assert hidden_entries(folder, "old")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143
    lines = err.splitlines()
    assert lines[-1] == "interrupted by SIGTERM: removing partial outputs, exit code 143"
    assert sum("interrupted" in line for line in lines) == 1 and "Traceback" not in err
    assert hidden_entries(folder, "old") == [] and tree_bytes(folder / "old") == old
    assert [status for run_id, status in runs(uri).items() if run_id not in before] == ["KILLED"]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _pool_workers(pid: int) -> list[int]:
    """The live multiprocessing workers ``pid`` spawned (from /proc; not its resource tracker)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if parent == pid and b"spawn_main" in command and _alive(int(stat.parent.name)):
            found.append(int(stat.parent.name))
    return found


def test_sigterm_during_parallel_anfis_training_stops_the_workers_at_once(work):
    # every system would train for hours: the command ends promptly only if the interrupt stops the
    # worker processes instead of waiting for the running and queued systems
    folder, uri = work
    before = runs(uri)
    proc = start("train", "planar3r", "anfis", "--data", folder / "d.h5", "--out", folder / "fis",
                 "--set", "partition=cluster", "--set", "n_rules=4", "--set", "epochs=10000000",
                 "--set", "workers=2", cwd=folder, env={**ENV, "MLFLOW_TRACKING_URI": uri})
    workers = wait_for(lambda: len(_pool_workers(proc.pid)) == 2 and _pool_workers(proc.pid), proc)
    time.sleep(1.0)                                    # the workers are inside their systems
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=60)
    finally:   # a failing run must not leave its hours of work running
        for pid in [proc.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 143, err
    assert err.splitlines()[-1] == "interrupted by SIGTERM: removing partial outputs, exit code 143"
    assert "Traceback" not in err
    assert not [pid for pid in workers if _alive(pid)]
    assert hidden_entries(folder, "fis") == [] and not (folder / "fis").exists()
    assert [status for run_id, status in runs(uri).items() if run_id not in before] == ["KILLED"]


def test_kill_9_leftovers_are_removed_by_the_next_run_at_that_path(tmp_path):
    out = tmp_path / "d.h5"
    proc = start("sample", "titan2", "--n", 1_000_000, "--out", out, cwd=tmp_path)
    left = wait_for(lambda: hidden_entries(tmp_path, "d.h5"), proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert hidden_entries(tmp_path, "d.h5") == left and f".ikpipe-{proc.pid}@" in left[0]
    result = runner.invoke(app, ["sample", "planar3r", "--n", "50", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"removed 1 leftover(s) of interrupted ikpipe runs (process {proc.pid} gone)" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"]


def test_what_kill_9_leaves_of_a_train_is_cleaned_by_the_next_train(work, monkeypatch):
    # the state a SIGKILLed train leaves (sample's test above kills one for real): its staging folder,
    # named after its pid, and its run RUNNING with that pid
    folder, uri = work
    ended = subprocess.Popen(["true"])
    ended.wait()
    gone = ended.pid                      # a pid whose process has ended
    owner = f"ikpipe-{gone}@{os.uname().nodename.split('.')[0]}"
    staging = folder / f".k9.{owner}.abc123"
    (staging / "model").mkdir(parents=True)
    trash = folder / "k9" / f".old.model.{owner}.def456"     # a killed move of the old model aside
    (trash / "model").mkdir(parents=True)
    client = MlflowClient(tracking_uri=uri)
    orphan = client.create_run(client.get_experiment_by_name("planar3r").experiment_id,
                               tags={"family": "mlp"}).info.run_id
    serve_artifacts_locally()   # the record ikpipe's runs keep of their process, in the store's artifacts
    client.log_text(orphan, json.dumps({"pid": gone, "host": os.uname().nodename.split(".")[0]}),
                    "ikpipe/process.json")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "k9",
                        "--set", "hidden=[4]", "--set", "epochs=2")
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert f"marked FAILED 1 MLflow run(s) of planar3r-mlp left RUNNING by a process that no longer runs: " \
           f"{orphan}" in text
    assert f"removed 1 leftover(s) of interrupted ikpipe runs (process {gone} gone): {staging}" in text
    assert f"removed 1 leftover(s) of interrupted ikpipe runs (process {gone} gone): {trash}" in text
    assert hidden_entries(folder, "k9") == [] and runs(uri)[orphan] == "FAILED"
    assert sorted(p.name for p in (folder / "k9").iterdir()) == ["mlflow_run.json", "model", "train_metrics.json"]
    assert "RUNNING" not in runs(uri).values()


# -- MLflow misconfigured ----------------------------------------------------------------------------

def stage_args(folder: Path, stage: str) -> list:
    model = folder / "old" / "model"
    return {"train": ["train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "new",
                      "--set", "hidden=[4]"],
            "eval": ["eval", "planar3r", "mlp", "--model", model, "--out", folder / "new"],
            "eval-dls": ["eval-dls", "planar3r", "--data", folder / "d.h5", "--out", folder / "new"],
            "export": ["export", "planar3r", "mlp", "--model", model, "--out", folder / "new"]}[stage]


@pytest.mark.parametrize("stage", ["train", "eval", "eval-dls", "export"])
def test_a_malformed_tracking_uri_is_refused_before_any_work(work, monkeypatch, stage):
    folder, _ = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "nonsense://x")
    result = ikpipe_cli(*stage_args(folder, stage))
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert "MLFLOW_TRACKING_URI='nonsense://x' is not a tracking store" in text
    assert "sqlite:///ABSOLUTE/PATH/mlflow.db, http(s)://HOST:PORT" in text and "Traceback" not in text
    assert not (folder / "new").exists() and hidden_entries(folder, "new") == []


@pytest.mark.parametrize("stage", ["train", "eval", "eval-dls"])
def test_an_unreachable_tracking_server_is_reported_within_seconds(work, monkeypatch, stage):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:9")
    before = runs(uri)
    start_time = time.monotonic()
    result = ikpipe_cli(*stage_args(folder, stage))
    assert time.monotonic() - start_time < 15
    assert result.exit_code == 2
    assert "the MLflow tracking server http://127.0.0.1:9 (MLFLOW_TRACKING_URI) did not answer within 5 s" \
           in " ".join(result.output.split())
    assert not (folder / "new").exists() and runs(uri) == before


def test_export_without_its_tracking_server_is_written_and_says_it_was_not_logged(work, monkeypatch):
    folder, _ = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:9")
    start_time = time.monotonic()
    result = ikpipe_cli("export", "planar3r", "mlp", "--model", folder / "old" / "model", "--out",
                        folder / "exp", "--format", "text")
    assert time.monotonic() - start_time < 15
    assert result.exit_code == 0, result.output
    assert "not logged to MLflow: the MLflow tracking server http://127.0.0.1:9" in " ".join(result.output.split())
    assert (folder / "exp" / "text" / "verification.json").is_file()


# -- disk full -----------------------------------------------------------------------------------------

def _file_size_limit():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)       # writes past the limit then fail with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (2_000_000, 2_000_000))


def test_a_full_disk_during_sample_exits_2_and_keeps_the_old_dataset(tmp_path):
    out = tmp_path / "d.h5"
    assert ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out).exit_code == 0
    old = out.read_bytes()
    proc = start("sample", "planar3r", "--n", 200_000, "--out", out, cwd=tmp_path, preexec_fn=_file_size_limit)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert len(err.splitlines()) == 1 and err.startswith(f"error: not enough space to write {out} (File too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"] and out.read_bytes() == old


@pytest.mark.parametrize("storage", [["--chunk-rows", 64], ["--compression", "gzip"], ["--compression", "lzf"]])
def test_the_file_size_limit_during_a_chunked_sample_exits_2_without_a_crash(tmp_path, storage):
    # HDF5 used to crash (SIGSEGV, exit 139) freeing the datasets whose flush had failed
    out = tmp_path / "d.h5"
    assert ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out).exit_code == 0
    old = out.read_bytes()
    proc = start("sample", "planar3r", "--n", 20_000, *storage, "--out", out, cwd=tmp_path,
                 preexec_fn=_file_size_limit)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert len(err.splitlines()) == 1 and err.startswith(f"error: not enough space to write {out} (File too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.h5"] and out.read_bytes() == old


@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"),
                                 OSError("Can't write data (file write failed: errno = 28, error message = ...)"),
                                 OSError(errno.EDQUOT, "Disk quota exceeded")])
def test_every_lack_of_space_becomes_one_user_error_and_removes_the_temporary_file(tmp_path, exc):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(IkpipeError, match=rf"not enough space to write .*out.bin \({os.strerror(exc.errno or 28)}"):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"partial")
            raise exc
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"] and target.read_bytes() == b"old"


# -- resource bounds -------------------------------------------------------------------------------------

def test_a_dataset_larger_than_the_free_disk_is_refused_with_both_sizes(tmp_path):
    arm = load_robot("planar3r")
    n = 10**12
    floats = arm.dof + 16 + 2 * arm.task_dim * arm.dof + min(arm.task_dim, arm.dof)   # q, pose, J, J†, σ
    result = ikpipe_cli("sample", "planar3r", "--n", n, "--out", tmp_path / "d.h5")
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert f"a dataset of {n:,} configurations of planar3r needs about {8 * n * floats / 1e12:.3g} TB of disk" in text
    assert "GB free" in text and "IKPIPE_IGNORE_RESOURCE_LIMITS=1" in text
    assert list(tmp_path.iterdir()) == []


def test_the_override_skips_the_bounds(tmp_path, monkeypatch):
    with pytest.raises(IkpipeError, match="^x needs about 1e\\+03 PB of disk, but .* free; y \\(or set"):
        resources.check_disk(tmp_path, 1e18, "x", "y")
    monkeypatch.setattr(resources, "available_memory", lambda: 2_500_000)
    with pytest.raises(IkpipeError, match="^x needs about 3.5 MB of memory, but 2.5 MB is available; y"):
        resources.check_memory(3.5e6, "x", "y")
    monkeypatch.setenv(resources.OVERRIDE, "1")
    resources.check_disk(tmp_path, 1e18, "x", "y")
    resources.check_memory(1e18, "x", "y")


def refused_train(work, monkeypatch, family: str, out: str, *settings: str):
    """``ikpipe train planar3r FAMILY --set SETTING …`` into ``work``'s folder / ``out``: the result
    (exit 2 asserted, nothing at ``out``, no hidden leftovers) and the store's runs before it."""
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    before = runs(uri)
    result = ikpipe_cli("train", "planar3r", family, "--data", folder / "d.h5", "--out", folder / out,
                        *(a for setting in settings for a in ("--set", setting)))
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert not (folder / out).exists() and hidden_entries(folder, out) == []
    return result, before


def test_a_network_that_would_not_fit_in_memory_is_refused_before_any_run(work, monkeypatch):
    result, before = refused_train(work, monkeypatch, "mlp", "huge", "hidden=[1000000000]")
    assert "training mlp on 1,400 samples needs about" in result.output and "of memory, but" in result.output
    assert runs(work[1]) == before


def test_a_gaussian_matrix_that_would_not_fit_in_memory_is_refused_before_any_run(work, monkeypatch):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setattr(resources, "available_memory", lambda: 10**6)
    before = runs(uri)
    result = ikpipe_cli("train", "planar3r", "rbf", "--data", folder / "d.h5", "--out", folder / "gram")
    assert result.exit_code == 2
    n_train = 1400                                      # 70 % of 2,000
    assert f"needs about {8 * n_train**2 / 1e6:.3g} MB of memory, but 1 MB is available" in result.output
    assert not (folder / "gram").exists() and runs(uri) == before


def test_export_verification_and_eval_trajectories_have_bounds(work, monkeypatch, tmp_path):
    folder, _ = work
    result = ikpipe_cli("export", "planar3r", "mlp", "--model", folder / "old" / "model", "--out", tmp_path / "e",
                        "--n-verify", 100_000_000_000)
    assert result.exit_code == 2
    assert "--n-verify must be between 1,000 and 1,000,000, got 100,000,000,000" in result.output
    params = tmp_path / "params.yaml"

    def evaluate_with(text: str):
        params.write_text(text)
        return ikpipe_cli("eval-dls", "planar3r", "--data", folder / "d.h5", "--out", tmp_path / "ev",
                          "--params", params, "--no-mlflow")

    result = evaluate_with("eval:\n  trajectories:\n    planar3r:\n      rectangle: null\n"
                           "      circle: {radius: 0.3, center_angle_deg: 0, yaw_deg: 0, tilt_deg: 0,\n"
                           "               duration: 1.0e+9, dt: 0.01}\n")
    assert result.exit_code == 2
    assert "trajectory circle (100,000,000,000 steps) needs about 80 TB of memory" in result.output
    assert not (tmp_path / "e").exists() and not (tmp_path / "ev").exists()
    result = evaluate_with("eval:\n  suite: {count: 24, duration: 1.0e+7, by_robot: {planar3r: {dt: 0.01}}}\n"
                           "  trajectories:\n    planar3r:\n      circle: {radius: 0.3, center_angle_deg: 0, yaw_deg: 0,\n"
                           "               tilt_deg: 0, duration: 1.0, dt: 0.01}\n")
    assert result.exit_code == 2
    suite_steps = 24 * 1_000_000_001 + 101                # the suite's paths and the circle, with t = 0
    assert (f"tracking 1 named and 24 suite path(s) in 2 mode(s) ({suite_steps:,} steps per mode) needs about "
            f"{800 * 2 * suite_steps / 1e12:.3g} TB of memory") in " ".join(result.output.split())
    assert not (tmp_path / "ev").exists()


def test_bad_input_found_during_the_fit_leaves_no_run_and_no_model(work, monkeypatch):
    result, before = refused_train(work, monkeypatch, "anfis", "grid", "partition=grid", "n_mfs=1000")
    assert "rules exceeds max_rules 20000" in result.output
    with sqlite3.connect(work[1][len("sqlite:///"):]) as db:
        active = dict(db.execute("SELECT run_uuid, status FROM runs WHERE lifecycle_stage = 'active'"))
    assert active == {k: v for k, v in before.items() if k in active} and set(before) >= set(active)


def test_a_signal_whose_exception_python_discarded_still_commits_nothing(tmp_path, monkeypatch):
    # e.g. a SIGTERM handled inside a weakref callback during h5py's garbage collection: Python
    # prints "Exception ignored" and goes on, so the recorded signal must stop the commit
    from ikpipe import interrupts
    from ikpipe.fileio import atomic_output, staged_outputs

    monkeypatch.setattr(interrupts, "_received", [signal.SIGTERM])
    with pytest.raises(interrupts.Interrupted) as caught:
        with atomic_output(tmp_path / "f.txt") as tmp:
            tmp.write_text("partial")
    assert caught.value.code == 128 + signal.SIGTERM
    with pytest.raises(interrupts.Interrupted):
        with staged_outputs(tmp_path / "out") as staging:
            (staging / "model.json").write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


SHORT_EVAL = ("eval:\n  timing_repeats: 1\n  timing_steps: 20\n  suite: {count: 2, duration: 1.0}\n"
              "  trajectories:\n    planar3r:\n"
              "      circle: {radius: 0.3, center_angle_deg: 0, yaw_deg: 0, tilt_deg: 0, duration: 1.0, dt: 0.01}\n"
              "      rectangle: {width: 0.4, height: 0.3, yaw_deg: 0, tilt_deg: 0, duration: 1.0, dt: 0.01}\n")

# `python -m ikpipe ARGS` whose evaluation sends itself SIGTERM once it has written its metrics and
# two of its curves: a real signal, at a point inside the writing of the output folder
TERM_INSIDE_EVAL_WRITING = """
import os, signal, sys
import ikpipe.evaluation as evaluation
from ikpipe.cli import run
real, curves = evaluation.write_text_atomic, []
def write_then_term(path, text):
    real(path, text)
    curves.append(path)
    if len(curves) == 2:
        os.kill(os.getpid(), signal.SIGTERM)
evaluation.write_text_atomic = write_then_term
sys.argv = ["ikpipe", *sys.argv[1:]]
run()
"""


def test_sigterm_while_eval_writes_leaves_the_old_evaluation_byte_for_byte(work, monkeypatch):
    folder, uri = work
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    (folder / "short.yaml").write_text(SHORT_EVAL)
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "b",
                        "--set", "hidden=[3]", "--set", "epochs=3")
    assert result.exit_code == 0, result.output
    result = ikpipe_cli("eval", "planar3r", "mlp", "--model", folder / "b" / "model", "--data", folder / "d.h5",
                        "--out", folder / "ev", "--params", folder / "short.yaml")
    assert result.exit_code == 0, result.output
    old = tree_bytes(folder / "ev")                    # model b's evaluation
    assert "metrics.json" in old and sum(name.startswith("curves/") for name in old) == 4
    before = runs(uri)
    args = ["eval", "planar3r", "mlp", "--model", folder / "old" / "model", "--data", folder / "d.h5",
            "--out", folder / "ev", "--params", folder / "short.yaml"]
    proc = subprocess.run([sys.executable, "-c", TERM_INSIDE_EVAL_WRITING, *map(str, args)], cwd=folder,
                          env={**ENV, "MLFLOW_TRACKING_URI": uri}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.splitlines()[-1] == "interrupted by SIGTERM: removing partial outputs, exit code 143"
    assert "Traceback" not in proc.stderr
    assert tree_bytes(folder / "ev") == old            # every file still b's, none added or removed
    assert hidden_entries(folder, "ev") == [] and hidden_entries(folder / "ev", "metrics.json") == []
    assert runs(uri) == before                         # no run created, none left RUNNING or FAILED


def test_a_ga_population_that_would_not_fit_in_memory_is_refused_before_any_run(work, monkeypatch):
    from ikpipe.models.fuzzy_ga import n_bits

    monkeypatch.setattr(resources, "available_memory", lambda: 10**9)
    monkeypatch.chdir(work[0])                          # no params.yaml: the default mf_bits
    result, before = refused_train(work, monkeypatch, "fuzzy_ga", "ga", "population=100000000")
    # pygad's population and its copy, int64 genes, for the fit's 3 inputs: the planar arm's joint angles
    # (none is invariant, no base_rotation by default)
    population_bytes = 2 * 8 * 10**8 * n_bits(3)
    assert (f"training fuzzy_ga on 1,400 samples needs about {population_bytes / 1e9:.3g} GB of memory, but 1 GB "
            "is available; use a smaller population") in " ".join(result.output.split())
    assert runs(work[1]) == before


def _address_space_limit():
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, resource.getrlimit(resource.RLIMIT_AS)[1]))


def test_the_memory_bound_respects_an_address_space_limit(work, monkeypatch):
    # 5.4 GB needed: below most machines' free memory, above what `ulimit -v 3 GiB` lets the process map
    folder, uri = work
    before = runs(uri)
    proc = subprocess.run([sys.executable, "-m", "ikpipe", "train", "planar3r", "mlp", "--data", folder / "d.h5",
                           "--out", folder / "limited", "--set", "hidden=[1500]"], cwd=folder, capture_output=True,
                          text=True, timeout=120, preexec_fn=_address_space_limit,
                          env={**ENV, "MLFLOW_TRACKING_URI": uri})
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in proc.stderr, proc.stderr
    assert re.fullmatch(r"error: training mlp on 1,400 samples needs about 5\.4 GB of memory, but [0-9.]+ [GM]B is "
                        r"available under this process's address-space limit \(ulimit -v\) of 3\.22 GB; .*", line), line
    assert not (folder / "limited").exists() and hidden_entries(folder, "limited") == [] and runs(uri) == before


# `python -m ikpipe ARGS` that sends itself SIGTERM as MLflow's artifact pool starts its first worker
# thread: the exception leaves Thread.start before ThreadPoolExecutor registers the worker, so
# nothing ever gives it its stop message (a random SIGTERM near train's end hit this ~1 in 90)
TERM_IN_THREAD_START = """
import os, signal, sys, threading
from ikpipe.cli import run
real_start = threading.Thread.start
def start(self):
    real_start(self)
    if self.name.startswith("MlflowLocalArtifactRepository"):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):   # the handler runs here, in the main thread
            pass
threading.Thread.start = start
sys.argv = ["ikpipe", *sys.argv[1:]]
run()
"""


def test_sigterm_as_a_library_pool_starts_a_worker_exits_143_without_waiting_for_it_for_ever(work):
    folder, uri = work
    before = runs(uri)
    proc = subprocess.run([sys.executable, "-c", TERM_IN_THREAD_START, "train", "planar3r", "mlp", "--data",
                           folder / "d.h5", "--out", folder / "cut", "--set", "hidden=[5]", "--set", "epochs=1"],
                          cwd=folder, capture_output=True,
                          text=True, timeout=120, env={**ENV, "MLFLOW_TRACKING_URI": uri})
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "interrupted by SIGTERM: removing partial outputs, exit code 143"
    assert not (folder / "cut").exists() and hidden_entries(folder, "cut") == []
    assert [status for run_id, status in runs(uri).items() if run_id not in before] == ["KILLED"]


def test_a_ga_population_beyond_the_address_space_limit_is_one_line_and_no_run(work, monkeypatch):
    # the 3-input systems' population needs 6.7 GB: refused before any run by the estimate, and, with the
    # estimate skipped, where pygad allocates it (it printed 6 tracebacks of its own and exited 1). Its
    # first array alone is beyond the 3 GiB limit, so the refusal comes before gigabytes are filled.
    folder, uri = work
    before = runs(uri)
    command = [sys.executable, "-m", "ikpipe", "train", "planar3r", "fuzzy_ga", "--data", folder / "d.h5",
               "--out", folder / "limited", "--set", "population=4000000"]
    proc = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=120,
                          preexec_fn=_address_space_limit, env={**ENV, "MLFLOW_TRACKING_URI": uri})
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "Traceback" not in proc.stderr and re.fullmatch(
        r"error: training fuzzy_ga on [0-9,]+ samples needs about 6\.72 GB of memory, but .* is available under "
        r"this process's address-space limit .*; use a smaller population \(or set IKPIPE_IGNORE_RESOURCE_LIMITS=1 "
        r"to try anyway\)", line), line
    assert runs(uri) == before and not (folder / "limited").exists()
    proc = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=120,
                          preexec_fn=_address_space_limit,
                          env={**ENV, "MLFLOW_TRACKING_URI": uri, "IKPIPE_IGNORE_RESOURCE_LIMITS": "1"})
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "Traceback" not in proc.stderr and line.startswith(
        "error: fuzzy_ga: a population of 4,000,000 chromosomes of 105 genes does not fit in memory ("), proc.stderr
    assert line.endswith("; lower population")
    assert not (folder / "limited").exists() and hidden_entries(folder, "limited") == []
    with sqlite3.connect(uri[len("sqlite:///"):]) as db:   # the run the fit had started: deleted, as for any user error
        started = [row[1:] for row in db.execute("SELECT run_uuid, status, lifecycle_stage FROM runs")
                   if row[0] not in before]
    assert started == [("FAILED", "deleted")]


def test_check_memory_takes_the_smaller_of_free_memory_and_the_address_space_room():
    code = ("import resource; from ikpipe import resources\n"
            "resources.available_memory = lambda: 10**12\n"
            "resource.setrlimit(resource.RLIMIT_AS, (3 << 30, resource.getrlimit(resource.RLIMIT_AS)[1]))\n"
            "room, limit = resources.address_space_room()\n"
            "used = int(open('/proc/self/statm').read().split()[0]) * resource.getpagesize()\n"
            "print(limit == 3 << 30, abs(limit - used - room) < 64 << 20)\n"
            "resources.check_memory(room // 2, 'half', 'x')\n"
            "try:\n    resources.check_memory(room + (100 << 20), 'more', 'x')\n"
            "except Exception as exc:\n    print(exc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=ENV)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and lines[0] == "True True", proc.stdout + proc.stderr
    assert re.fullmatch(r"more needs about [0-9.]+ [GM]B of memory, but [0-9.]+ [GM]B is available under this "
                        r"process's address-space limit \(ulimit -v\) of 3\.22 GB; x \(or set "
                        r"IKPIPE_IGNORE_RESOURCE_LIMITS=1 to try anyway\)", lines[1]), lines[1]
