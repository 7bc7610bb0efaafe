"""MLflow tracking: one experiment per robot, one run per robot × family.

The only module that imports mlflow. The tracking URI is ``MLFLOW_TRACKING_URI``
if set (e.g. a remote ``mlflow server``), else an embedded SQLite database
``sqlite:///<cwd>/mlflow.db`` (MLflow's file store ``./mlruns`` is deprecated
and never used; local artifacts go to ``<db folder>/mlartifacts``). ``train``
creates the run and stores its id in the model folder (``mlflow_run.json``);
``eval`` and ``export`` resume it with :func:`log_to_model_run`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from . import __version__
from .errors import IkpipeError
from .fileio import write_json_atomic

RUN_FILE = "mlflow_run.json"
MAX_PARAM_CHARS = 6000


def tracking_uri() -> str:
    """``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<absolute cwd>/mlflow.db``."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd().resolve() / 'mlflow.db'}"


def git_commit(cwd: Path | None = None) -> str:
    """HEAD commit of the repository containing ``cwd`` (default: the working folder), or "unknown"."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def _client(uri: str | None = None):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri or tracking_uri())


def _experiment_id(client, name: str, uri: str) -> str:
    exp = client.get_experiment_by_name(name)
    if exp is not None:
        if exp.lifecycle_stage != "active":
            client.restore_experiment(exp.experiment_id)
        return exp.experiment_id
    location = None
    if uri.startswith("sqlite:///"):
        # keep artifacts beside the database instead of MLflow's ./mlruns default
        location = (Path(uri[len("sqlite:///"):]).parent / "mlartifacts" / name).resolve().as_uri()
    return client.create_experiment(name, artifact_location=location)


def flatten_params(params: dict, prefix: str = "") -> dict[str, str]:
    """Nested dict → flat ``{"a.b": "value"}``; lists as JSON; long values truncated (MLflow limit)."""
    flat = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten_params(value, f"{name}."))
        else:
            text = json.dumps(value) if isinstance(value, (list, tuple, bool)) or value is None else str(value)
            flat[name] = text[:MAX_PARAM_CHARS]
    return flat


class ModelRun:
    """Handle on an MLflow run: ``run_id``, and logging that goes straight to the tracking store."""

    def __init__(self, client, run_id: str):
        self.client, self.run_id = client, run_id

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        """Log finite numeric ``metrics`` (others skipped) at ``step``."""
        from mlflow.entities import Metric

        stamp = int(time.time() * 1000)
        batch = [Metric(k, float(v), stamp, step or 0) for k, v in metrics.items() if _is_number(v)]
        if batch:
            self.client.log_batch(self.run_id, metrics=batch)

    def log_artifacts(self, paths: Iterable, artifact_path: str | None = None) -> None:
        """Upload files or folders (a folder's contents land under ``artifact_path/<folder name>``)."""
        for path in map(Path, paths):
            if path.is_dir():
                sub = path.name if artifact_path is None else f"{artifact_path}/{path.name}"
                self.client.log_artifacts(self.run_id, str(path), sub)
            elif path.is_file():
                self.client.log_artifact(self.run_id, str(path), artifact_path)


@contextmanager
def start_model_run(model_dir, robot: str, family: str, params: dict, tags: dict | None = None) -> Iterator[ModelRun]:
    """Create the run for ``robot`` × ``family`` in experiment ``robot`` and yield a :class:`ModelRun`.

    Logs ``params`` (flattened) and tags (git commit, ikpipe version, plus ``tags``, e.g.
    the dataset hash), writes ``model_dir/mlflow_run.json``. The run ends FINISHED, or
    FAILED on an exception (then ``mlflow_run.json`` is removed again). Validate the
    user's input *before* entering, so bad input never leaves a run behind.
    """
    uri = tracking_uri()
    client = _client(uri)
    all_tags = {"git_commit": git_commit(), "ikpipe_version": __version__, "robot": robot, "family": family,
                **{k: str(v) for k, v in (tags or {}).items()}}
    exp_id = _experiment_id(client, robot, uri)
    run = client.create_run(exp_id, tags=all_tags, run_name=f"{robot}-{family}")
    run_id = run.info.run_id
    run_file = Path(model_dir) / RUN_FILE
    try:
        from mlflow.entities import Param

        flat = flatten_params(params)
        items = [Param(k, v) for k, v in sorted(flat.items())]
        for lo in range(0, len(items), 100):   # MLflow accepts at most 100 params per batch
            client.log_batch(run_id, params=items[lo:lo + 100])
        write_json_atomic(run_file, {"run_id": run_id, "experiment_id": exp_id, "experiment": robot,
                                     "family": family})
        yield ModelRun(client, run_id)
    except BaseException:
        client.set_terminated(run_id, status="FAILED")
        run_file.unlink(missing_ok=True)
        raise
    client.set_terminated(run_id, status="FINISHED")


def read_run_id(model_dir) -> str | None:
    """The run id stored in ``model_dir/mlflow_run.json``, or None."""
    path = Path(model_dir) / RUN_FILE
    try:
        return json.loads(path.read_text(encoding="utf-8"))["run_id"]
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise IkpipeError(f"{path} is damaged ({exc}); retrain the model with ikpipe train") from exc


def log_to_model_run(model_dir, metrics: dict | None = None, artifacts: list | None = None,
                     artifact_path: str | None = None, step_metrics: Iterable | None = None) -> None:
    """Add ``metrics``, ``step_metrics`` (iterable of ``(step, {name: value})``) and
    ``artifacts`` (files or folders) to the run whose id ``model_dir`` stores.

    No-op with a warning on stderr when the folder has no run id.
    """
    run_id = read_run_id(model_dir)
    if run_id is None:
        print(f"warning: {model_dir} has no {RUN_FILE}; nothing logged to MLflow", file=sys.stderr)
        return
    client = _client()
    try:
        client.get_run(run_id)
    except Exception as exc:  # mlflow raises MlflowException (or a REST error) for unknown runs
        raise IkpipeError(f"MLflow run {run_id} of {model_dir} is not in {tracking_uri()} ({exc}); "
                          "set MLFLOW_TRACKING_URI to the store the model was trained with") from exc
    run = ModelRun(client, run_id)
    if metrics:
        run.log_metrics(metrics)
    for step, values in step_metrics or ():
        run.log_metrics(values, step=step)
    if artifacts:
        run.log_artifacts(artifacts, artifact_path)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value \
        and abs(value) != float("inf")


# --- begin: DLS reference run (added by the evaluation helper) -------------------------------------
def log_dls_reference(robot: str, metrics: dict, artifacts: list | None = None,
                      artifact_path: str | None = None, tags: dict | None = None) -> str:
    """Log the exact-DLS reference evaluation of ``robot`` to its one run (experiment ``robot``, tag
    family=dls), creating it on first use; returns the run id."""
    uri = tracking_uri()
    client = _client(uri)
    exp_id = _experiment_id(client, robot, uri)
    found = client.search_runs([exp_id], filter_string="tags.family = 'dls'", max_results=1,
                               order_by=["attributes.start_time DESC"])
    if found:
        run_id = found[0].info.run_id
    else:
        run_id = client.create_run(exp_id, run_name=f"{robot}-dls", tags={
            "git_commit": git_commit(), "ikpipe_version": __version__, "robot": robot, "family": "dls"}).info.run_id
        client.set_terminated(run_id, status="FINISHED")
    for key, value in (tags or {}).items():
        client.set_tag(run_id, key, str(value))
    run = ModelRun(client, run_id)
    run.log_metrics(metrics)
    if artifacts:
        run.log_artifacts(artifacts, artifact_path)
    return run_id
# --- end: DLS reference run ---------------------------------------------------------------------------
