"""What ikpipe may replace, and how a command ends: an existing output is replaced only when it is a
regular file (or folder) that ikpipe wrote, unless ``--force`` (never a device, FIFO or socket); a
signal once the outputs are committed no longer fails the command; ``promote`` ranks only the models
of the robot file it is given."""

from __future__ import annotations

import json
import math
import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from ikpipe.kinematics import load_robot
from test_reliability_faults import ENV, SHORT_EVAL, ikpipe_cli, runs, tree_bytes

TINY_MLP = ["--set", "hidden=[4]", "--set", "epochs=2"]


def one_line(result) -> str:
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    return lines[0]


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A folder with a planar3r dataset ``d.h5``, an SQLite store and a tiny MLP trained into ``m/``."""
    folder = tmp_path_factory.mktemp("outputs")
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        assert ikpipe_cli("sample", "planar3r", "--n", 300, "--out", folder / "d.h5").exit_code == 0
        result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", folder / "m", *TINY_MLP)
        assert result.exit_code == 0, result.output
    return folder, uri


# -- only regular files, only what ikpipe wrote ------------------------------------------------------

def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _socket(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(path))
    return sock


def _device_link(path: Path) -> None:
    path.symlink_to(os.devnull)   # a link to a character device (on main its link would be replaced, not the device)


@pytest.mark.parametrize("force", [[], ["--force"]], ids=["plain", "force"])
@pytest.mark.parametrize("make, kind", [(_fifo, "a FIFO"), (_socket, "a socket"), (_device_link, "a character device")],
                         ids=["fifo", "socket", "device"])
def test_a_device_fifo_or_socket_at_out_is_never_replaced(tmp_path, make, kind, force):
    out = tmp_path / "d.h5"
    keep = make(out)
    before = os.lstat(out)
    result = ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out, *force)
    assert result.exit_code == 2
    assert one_line(result) == (f"error: output path {out} exists and is {kind}; ikpipe replaces only a regular file "
                                "it wrote: give another path")
    after = os.lstat(out)
    assert (stat.S_IFMT(after.st_mode), after.st_ino) == (stat.S_IFMT(before.st_mode), before.st_ino)
    assert listing(tmp_path) == ["d.h5"]   # no temporary file left
    if keep is not None:
        keep.close()


def test_a_file_ikpipe_did_not_write_is_refused_and_replaced_only_with_force(tmp_path):
    out = tmp_path / "params.yaml"
    out.write_text("sample: {planar3r: {n: 100}}\n")
    result = ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out)
    assert result.exit_code == 2
    assert one_line(result) == (f"error: output path {out} exists and is not an ikpipe dataset (HDF5 attribute "
                                "format=ikpipe-dataset); ikpipe replaces only what it wrote: give another path, "
                                "remove it, or pass --force to overwrite it")
    assert out.read_text() == "sample: {planar3r: {n: 100}}\n" and listing(tmp_path) == ["params.yaml"]
    assert ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out, "--force").exit_code == 0
    assert out.read_bytes().startswith(b"\x89HDF\r\n\x1a\n")
    # now it is ikpipe's: replaced without --force
    assert ikpipe_cli("sample", "planar3r", "--n", 120, "--out", out).exit_code == 0
    assert listing(tmp_path) == ["params.yaml"]


def test_an_empty_file_such_as_mktemp_makes_is_replaced_without_force(tmp_path):
    out = tmp_path / "tmp.h5"
    out.touch()
    result = ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes().startswith(b"\x89HDF\r\n\x1a\n") and listing(tmp_path) == ["tmp.h5"]
    out.write_bytes(b"x")   # one byte someone wrote: kept
    assert ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out).exit_code == 2 and out.read_bytes() == b"x"


def test_robot_files_ikpipe_wrote_are_replaced_and_hand_written_ones_are_not(tmp_path):
    out = tmp_path / "arm.yaml"
    for _ in range(2):   # the second run replaces the first's file: it bears the mark
        result = ikpipe_cli("robot", "planar3r", "--out", out)
        assert result.exit_code == 0, result.output
    assert out.read_text().startswith("# written by ikpipe robot from 'planar3r'\n")
    assert load_robot(str(out)).kinematics_hash == load_robot("planar3r").kinematics_hash
    mine = tmp_path / "mine.yaml"
    mine.write_text(out.read_text().split("\n", 1)[1])   # the same robot, hand-kept: no mark
    result = ikpipe_cli("robot", "titan2", "--out", mine)
    assert result.exit_code == 2 and "is not a robot file ikpipe wrote" in one_line(result)
    assert mine.read_text() == out.read_text().split("\n", 1)[1]


def test_train_replaces_only_a_model_folder_and_records_that_ikpipe_wrote(trained, tmp_path, monkeypatch):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    out = tmp_path / "m"
    (out / "model").mkdir(parents=True)
    (out / "model" / "notes.txt").write_text("my notes")
    before, kept = runs(uri), tree_bytes(out)
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", out, *TINY_MLP)
    assert result.exit_code == 2
    assert one_line(result) == (f"error: output path {out / 'model'} exists and is not a model folder ikpipe wrote "
                                "(model.json of format ikpipe-model); ikpipe replaces only what it wrote: give "
                                "another path, remove it, or pass --force to overwrite it")
    assert tree_bytes(out) == kept and listing(tmp_path) == ["m"] and runs(uri) == before   # no run at all
    (out / "model" / "notes.txt").unlink()
    (out / "model").rmdir()
    (out / "train_metrics.json").write_text('{"mine": 1}\n')
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", out, *TINY_MLP)
    assert result.exit_code == 2 and "is not train metrics ikpipe wrote" in one_line(result)
    assert (out / "train_metrics.json").read_text() == '{"mine": 1}\n' and runs(uri) == before
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", out, *TINY_MLP, "--force")
    assert result.exit_code == 0, result.output
    assert json.loads((out / "train_metrics.json").read_text())["family"] == "mlp"
    # what train wrote is replaced by the next train without --force
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", out, *TINY_MLP)
    assert result.exit_code == 0, result.output


def test_export_eval_and_report_refuse_folders_and_files_they_did_not_write(trained, tmp_path, monkeypatch):
    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    model = folder / "m" / "model"
    export = tmp_path / "x"
    (export / "text").mkdir(parents=True)
    (export / "text" / "weights.txt").write_text("kept")
    args = ["export", "planar3r", "mlp", "--model", model, "--format", "text", "--out", export]
    result = ikpipe_cli(*args)
    assert result.exit_code == 2 and f"output path {export / 'text'} exists and is not an export folder" in one_line(result)
    assert tree_bytes(export) == {"text/weights.txt": b"kept"}
    assert ikpipe_cli(*args, "--force").exit_code == 0
    assert ikpipe_cli(*args).exit_code == 0   # its own export folder: replaced
    evaluation = tmp_path / "data" / "planar3r" / "mlp" / "eval"   # the layout report reads
    evaluation.mkdir(parents=True)
    (evaluation / "metrics.json").write_text("{}")   # an evaluation's name, not an evaluation (no eval.json)
    (tmp_path / "short.yaml").write_text(SHORT_EVAL)
    result = ikpipe_cli("eval", "planar3r", "mlp", "--model", model, "--data", folder / "d.h5", "--out", evaluation,
                        "--params", tmp_path / "short.yaml", "--no-plots", "--no-mlflow")
    assert result.exit_code == 2 and "is not an evaluation folder ikpipe wrote (eval.json)" in one_line(result)
    assert tree_bytes(evaluation) == {"metrics.json": b"{}"}
    result = ikpipe_cli("eval", "planar3r", "mlp", "--model", model, "--data", folder / "d.h5", "--out", evaluation,
                        "--params", tmp_path / "short.yaml", "--no-plots", "--no-mlflow", "--force")
    assert result.exit_code == 0, result.output
    assert "eval.json" in listing(evaluation)
    report = tmp_path / "r"
    report.mkdir()
    (report / "report.md").write_text("# my report\n")
    result = ikpipe_cli("report", "--data-root", tmp_path / "data", "--out", report)
    assert result.exit_code == 2 and f"output path {report / 'report.md'} exists and is not an ikpipe report" \
        in one_line(result)
    assert tree_bytes(report) == {"report.md": b"# my report\n"}
    assert ikpipe_cli("report", "--data-root", tmp_path / "data", "--out", report, "--force").exit_code == 0
    assert ikpipe_cli("report", "--data-root", tmp_path / "data", "--out", report).exit_code == 0   # its own
    assert listing(report) == ["families.png", "report.md", "summary.json"]
    foreign = tmp_path / "f"   # another tool's summary.json, a JSON object too
    foreign.mkdir()
    (foreign / "summary.json").write_text('{"accuracy": 0.93, "epochs": 12}')
    result = ikpipe_cli("report", "--data-root", tmp_path / "data", "--out", foreign)
    assert result.exit_code == 2 and f"output path {foreign / 'summary.json'} exists and is not an ikpipe report " \
        "summary (JSON mapping each robot/family to its metrics)" in one_line(result)
    assert tree_bytes(foreign) == {"summary.json": b'{"accuracy": 0.93, "epochs": 12}'}


# -- a signal after the outputs are committed -----------------------------------------------------

# `python -m ikpipe ARGS`, sending itself SIGTERM right after the call named by argv[1] (os.replace of a
# file named argv[2], or the MLflow run's end FINISHED): the last instants of the command
TERM_AFTER = """
import os, signal, sys
from mlflow.tracking import MlflowClient
from ikpipe.cli import run
where, name = sys.argv[1], sys.argv[2]
if where == "replace":
    real_replace = os.replace
    def replace(src, dst, **kw):
        real_replace(src, dst, **kw)
        if os.path.basename(dst) == name:
            os.kill(os.getpid(), signal.SIGTERM)
    os.replace = replace
else:
    real_end = MlflowClient.set_terminated
    def set_terminated(self, run_id, status=None, **kw):
        real_end(self, run_id, status=status, **kw)
        if status == "FINISHED":
            os.kill(os.getpid(), signal.SIGTERM)
    MlflowClient.set_terminated = set_terminated
sys.argv = ["ikpipe", *sys.argv[3:]]
run()
"""


def term_after(where: str, name: str, *args, cwd, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", TERM_AFTER, where, name, *map(str, args)], cwd=cwd,
                          env=env or ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=300)


def test_a_signal_as_sample_commits_its_dataset_does_not_fail_it(tmp_path):
    out = tmp_path / "d.h5"
    assert ikpipe_cli("sample", "planar3r", "--n", 100, "--out", out).exit_code == 0
    old = out.read_bytes()
    proc = term_after("replace", "d.h5", "sample", "planar3r", "--n", 100, "--seed", 1, "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "interrupted by" not in proc.stderr and " ".join(proc.stderr.split()).startswith(f"wrote {out} ")
    assert out.read_bytes() != old and listing(tmp_path) == ["d.h5"]


def test_a_signal_as_train_ends_its_run_finishes_the_run_and_commits_the_model(trained, tmp_path):
    folder, uri = trained
    out = tmp_path / "m"
    before = runs(uri)
    proc = term_after("end", "", "train", "planar3r", "mlp", "--data", folder / "d.h5", "--out", out, *TINY_MLP,
                      cwd=tmp_path, env={**ENV, "MLFLOW_TRACKING_URI": uri})
    assert proc.returncode == 0, proc.stderr
    assert "interrupted by" not in proc.stderr and "Traceback" not in proc.stderr
    new = {run_id: status for run_id, status in runs(uri).items() if run_id not in before}
    assert list(new.values()) == ["FINISHED"]
    assert listing(out) == ["mlflow_run.json", "model", "train_metrics.json"] and listing(tmp_path) == ["m"]
    assert json.loads((out / "mlflow_run.json").read_text())["run_id"] == next(iter(new))


# a signal during the interpreter's shutdown, after every atexit handler: the default action (death
# by the signal) is back in place of Python's handlers then, unless the signal is ignored
LATE_IN_SHUTDOWN = """
import atexit, os, subprocess, sys, time
from ikpipe.cli import run

class SlowTeardown:
    def __del__(self):
        time.sleep(1.0)

keep = SlowTeardown()
atexit.register(lambda: subprocess.Popen(["sh", "-c", f"sleep 0.3; kill -TERM {os.getpid()}"]))
sys.argv = ["ikpipe", *sys.argv[1:]]
run()
"""


def test_a_signal_in_the_interpreters_shutdown_after_a_commit_does_not_kill_the_command(tmp_path):
    out = tmp_path / "d.h5"
    proc = subprocess.run([sys.executable, "-c", LATE_IN_SHUTDOWN, "sample", "planar3r", "--n", "100", "--out",
                           str(out)], cwd=tmp_path, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stderr)
    assert " ".join(proc.stderr.split()).startswith(f"wrote {out} ") and listing(tmp_path) == ["d.h5"]


@pytest.mark.parametrize("stage, inside", [("train", "model/model.json"), ("train", "train_metrics.json"),
                                           ("eval", "eval.json")])
@pytest.mark.parametrize("content", ["fifo", "nested json"])
def test_a_mark_file_that_is_a_pipe_or_too_deep_to_parse_is_refused_at_once(trained, tmp_path, stage, inside,
                                                                            content):
    """The mark inside an existing output folder is read without blocking and parsed with its depth
    caught: a FIFO there used to hang the command, JSON nested 100,000 deep to exit 1."""
    folder, uri = trained
    out = tmp_path / "o"
    (out / inside).parent.mkdir(parents=True)
    if content == "fifo":
        os.mkfifo(out / inside)
    else:
        (out / inside).write_text("[" * 100_000 + "]" * 100_000)
    (tmp_path / "short.yaml").write_text(SHORT_EVAL)
    args = (["train", "planar3r", "mlp", "--data", folder / "d.h5", *TINY_MLP] if stage == "train" else
            ["eval", "planar3r", "mlp", "--model", folder / "m" / "model", "--data", folder / "d.h5", "--params",
             tmp_path / "short.yaml", "--no-plots"])
    before = runs(uri)
    proc = subprocess.run([sys.executable, "-m", "ikpipe", *map(str, args), "--out", str(out)], cwd=tmp_path,
                          env={**ENV, "MLFLOW_TRACKING_URI": uri}, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and f"output path {out}" in proc.stderr, proc.stderr
    assert runs(uri) == before
    kind = stat.S_ISFIFO if content == "fifo" else stat.S_ISREG
    assert kind((out / inside).lstat().st_mode)


@pytest.mark.parametrize("region", ['{"radius": "x"', "[" * 100_000 + "]" * 100_000])
def test_a_dataset_whose_stored_region_is_no_json_is_refused_without_a_run(trained, tmp_path, monkeypatch, region):
    import h5py

    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    data = tmp_path / "bad.h5"
    data.write_bytes((folder / "d.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        h5.attrs["region"] = region
    before = runs(uri)
    result = ikpipe_cli("train", "planar3r", "grnn", "--data", data, "--out", tmp_path / "o")
    assert result.exit_code == 2 and f"dataset {data}: its stored region is damaged" in one_line(result)
    assert runs(uri) == before and listing(tmp_path) == ["bad.h5"]


STORED_REGION = {"joint_lower": [-1.0, -1.0, -1.0], "joint_upper": [1.0, 1.0, 1.0], "reference_q": [0.0, 0.5, 0.5],
                 "radius": 0.5, "box": None, "cone": 0.5, "min_sigma": None}


@pytest.mark.parametrize("damage, named", [
    ({"radius": math.nan}, "radius nan"),
    ({"cone": -0.1}, "cone -0.1"),
    ({"cone": 4.0}, "cone 4.0"),
    ({"radius": True}, "radius is True"),
    ({"joint_lower": [-1.0, -1.0]}, "joint_lower is not 3 finite numbers"),
    ({"reference_q": [0.0, math.inf, 0.0]}, "reference_q is not 3 finite numbers"),
    ({"joint_upper": [1.0, -2.0, 1.0]}, "joint_lower exceeds joint_upper"),
    ({"box": [[0, 1], [0, 1]]}, "box is not three finite [lower, upper] pairs"),
])
def test_a_stored_region_of_wrong_length_or_values_is_refused_by_train_and_eval(trained, tmp_path, monkeypatch, damage,
                                                                               named):
    # a region read back guards every prediction: NaN there made every status "inside", a short joint
    # box failed deep in numpy's broadcasting
    import h5py

    folder, uri = trained
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    data = tmp_path / "bad.h5"
    data.write_bytes((folder / "d.h5").read_bytes())
    with h5py.File(data, "a") as h5:
        h5.attrs["region"] = json.dumps({**STORED_REGION, **damage})
    before = runs(uri)
    for args in (["train", "planar3r", "grnn"], ["eval", "planar3r", "mlp", "--model", folder / "m" / "model",
                                                 "--no-plots"]):
        result = ikpipe_cli(*args, "--data", data, "--out", tmp_path / "o")
        line = one_line(result)
        assert result.exit_code == 2 and f"dataset {data}: its stored region is damaged ({named}" in line, line
    assert runs(uri) == before and listing(tmp_path) == ["bad.h5"]


# -- promote -------------------------------------------------------------------------------------

def test_promote_never_gives_the_alias_to_a_model_of_another_robot_file_of_that_name(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    head, tail = load_robot("planar3r").source_text.rsplit("a: 1.0", 1)
    variant = tmp_path / "planar3r.yaml"   # the same name, link 3 1.2 m long
    variant.write_text(head + "a: 1.2" + tail)
    assert load_robot(str(variant)).name == "planar3r"
    assert load_robot(str(variant)).kinematics_hash != load_robot("planar3r").kinematics_hash
    (tmp_path / "short.yaml").write_text(SHORT_EVAL)
    assert ikpipe_cli("sample", variant, "--n", 300, "--out", tmp_path / "d.h5").exit_code == 0
    assert ikpipe_cli("train", variant, "mlp", "--data", tmp_path / "d.h5", "--out", tmp_path / "m",
                      *TINY_MLP).exit_code == 0
    result = ikpipe_cli("eval", variant, "mlp", "--model", tmp_path / "m" / "model", "--data", tmp_path / "d.h5",
                        "--out", tmp_path / "e", "--params", tmp_path / "short.yaml", "--no-plots")
    assert result.exit_code == 0, result.output
    run_id = json.loads((tmp_path / "m" / "mlflow_run.json").read_text())["run_id"]
    result = ikpipe_cli("promote", "planar3r")
    assert result.exit_code == 2
    line = one_line(result)
    assert line.startswith(f"error: no evaluated model of this planar3r in {uri}: the best run {run_id} has a model "
                           "trained on another robot file of that name")
    assert "pass the robot file they were trained on" in line
    assert MlflowClient(uri).search_registered_models() == []   # nothing registered, no alias
    result = ikpipe_cli("promote", variant)   # the robot file it was trained on
    assert result.exit_code == 0, result.output
    assert MlflowClient(uri).get_model_version_by_alias("planar3r", "best").run_id == run_id
    # the bundled arm's own model may not join the variant's registered model
    assert ikpipe_cli("sample", "planar3r", "--n", 300, "--out", tmp_path / "b.h5").exit_code == 0
    assert ikpipe_cli("train", "planar3r", "mlp", "--data", tmp_path / "b.h5", "--out", tmp_path / "bm",
                      *TINY_MLP).exit_code == 0
    assert ikpipe_cli("eval", "planar3r", "mlp", "--model", tmp_path / "bm" / "model", "--data", tmp_path / "b.h5",
                      "--out", tmp_path / "be", "--params", tmp_path / "short.yaml", "--no-plots").exit_code == 0
    bundled = load_robot("planar3r").kinematics_hash
    result = ikpipe_cli("promote", "planar3r")
    assert result.exit_code == 2
    line = one_line(result)
    assert "the registered model planar3r holds version 1, a model of another robot file" in line, line
    assert f"give this robot file's models their own with --name, e.g. --name planar3r-{bundled[:8]}" in line
    client = MlflowClient(uri)
    assert client.get_model_version_by_alias("planar3r", "best").run_id == run_id
    assert [int(v.version) for v in client.search_model_versions("name = 'planar3r'")] == [1]
    result = ikpipe_cli("promote", "planar3r", "--name", f"planar3r-{bundled[:8]}")
    assert result.exit_code == 0, result.output
    bundled_run = json.loads((tmp_path / "bm" / "mlflow_run.json").read_text())["run_id"]
    assert client.get_model_version_by_alias(f"planar3r-{bundled[:8]}", "best").run_id == bundled_run
    # nor may train --register add it, refused before the fit
    result = ikpipe_cli("train", "planar3r", "mlp", "--data", tmp_path / "b.h5", "--out", tmp_path / "bm2",
                        "--register", "planar3r", *TINY_MLP)
    assert result.exit_code == 2
    assert "holds version 1, a model of another robot file" in one_line(result) and "with --register, e.g. " \
        f"--register planar3r-{bundled[:8]}" in one_line(result)
    assert not (tmp_path / "bm2").exists()
    assert [int(v.version) for v in client.search_model_versions("name = 'planar3r'")] == [1]
