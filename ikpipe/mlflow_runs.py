"""MLflow runs: one experiment per robot, one run per robot × family.

The only module that imports mlflow, and only the stages (:mod:`ikpipe.stages`) use it.
The tracking URI is ``MLFLOW_TRACKING_URI`` if set (e.g. a remote ``mlflow server``),
else an embedded SQLite database ``sqlite:///<cwd>/mlflow.db`` (MLflow's file store
``./mlruns`` is deprecated and never used; local artifacts go to ``<db folder>/mlartifacts``).
``train`` creates the run and stores its id beside the model folder, in
``OUT/mlflow_run.json`` next to ``OUT/model/``: outside the DVC-cached model, so a new
run id never changes the model's hash. ``eval`` and ``export`` resume it with
:func:`find_model_run`.

Every stage that logs calls :func:`check_store` (or :func:`find_model_run`) before any work, so a
malformed ``MLFLOW_TRACKING_URI`` or an unreachable server is reported in seconds. A run ends
FINISHED, FAILED on an error, KILLED on an interrupt (Ctrl-C, SIGTERM, SIGHUP); a run left
RUNNING by a process that was killed outright is marked FAILED by the next run of the same robot
and family on the same host.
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
from urllib.parse import urlparse

from . import __version__
from .errors import IkpipeError
from .fileio import host_name, process_alive, write_json_atomic

RUN_FILE = "mlflow_run.json"
MAX_PARAM_CHARS = 6000
SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks")
"""URI schemes of the tracking stores ikpipe accepts (a ``+driver`` suffix allowed: postgresql+psycopg2)."""

ACCEPTED = ("sqlite:///ABSOLUTE/PATH/mlflow.db, http(s)://HOST:PORT of an `mlflow server`, a database URL "
            "(postgresql://, mysql://, mssql://) or databricks; unset it for sqlite:///<working folder>/mlflow.db")
PREFLIGHT_TIMEOUT_S = 5
"""How long :func:`check_store` waits for a tracking server (one attempt, no retries)."""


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


class RunUnavailable(IkpipeError):
    """A model's MLflow run cannot be resumed: no run id is kept beside the model folder
    (``no_run_id`` True), or the tracking store or the run in it is missing."""

    def __init__(self, message: str, *, no_run_id: bool = False):
        super().__init__(message)
        self.no_run_id = no_run_id


def _check_form(uri: str) -> None:
    """IkpipeError unless ``uri`` has the form of a store ikpipe accepts (:data:`SCHEMES`)."""
    scheme = "databricks" if uri == "databricks" else urlparse(uri).scheme.split("+")[0].lower()
    if scheme not in SCHEMES or (scheme in ("http", "https") and not urlparse(uri).hostname) or \
            (scheme == "sqlite" and not uri.startswith("sqlite:///")):
        raise IkpipeError(f"MLFLOW_TRACKING_URI={uri!r} is not a tracking store ikpipe can use; give {ACCEPTED}")


@contextmanager
def _one_quick_attempt():
    # MLflow's documented defaults (5 retries, 120 s each) keep an unreachable server silent for
    # minutes; the check makes one attempt with a short timeout and restores the user's values.
    names = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0", "MLFLOW_HTTP_REQUEST_TIMEOUT": str(PREFLIGHT_TIMEOUT_S)}
    saved = {name: os.environ.get(name) for name in names}
    os.environ.update(names)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _check_reachable(uri: str) -> None:
    """IkpipeError unless the tracking server of an http(s) ``uri`` answers within a few seconds."""
    if urlparse(uri).scheme not in ("http", "https"):
        return
    try:
        with _one_quick_attempt():
            _client(uri).search_experiments(max_results=1)
    except Exception as exc:  # MlflowException wrapping the connection error or the HTTP status
        reason = " ".join(str(exc).split())
        reason = "connection refused or no answer" if "NewConnectionError" in reason or "timed out" in reason \
            else reason[:200]
        raise IkpipeError(f"the MLflow tracking server {uri} (MLFLOW_TRACKING_URI) did not answer within "
                          f"{PREFLIGHT_TIMEOUT_S} s ({reason}); start it, or set MLFLOW_TRACKING_URI to a "
                          f"reachable server, or unset it to log to sqlite:///<working folder>/mlflow.db") from exc


def check_store(create: bool = False) -> str:
    """Check the tracking store before any work; returns its URI.

    IkpipeError naming ``MLFLOW_TRACKING_URI`` when it is malformed, when a tracking server does
    not answer within :data:`PREFLIGHT_TIMEOUT_S`, or (``create``: the stage may create the store)
    when an SQLite database's folder does not exist or is not writable.
    """
    uri = tracking_uri()
    _check_form(uri)
    database = _sqlite_path(uri)
    if database is not None and database.exists():
        try:
            with open(database, "rb") as file:
                header = file.read(16)
        except OSError as exc:
            raise IkpipeError(f"cannot read the MLflow store {database} (MLFLOW_TRACKING_URI): {exc.strerror}; "
                              "set MLFLOW_TRACKING_URI to a readable SQLite file") from None
        if header and header != b"SQLite format 3\x00":   # an empty file: SQLite starts a database in it
            raise IkpipeError(f"the MLflow store {database} (MLFLOW_TRACKING_URI) is not an SQLite database; "
                              "point MLFLOW_TRACKING_URI at a new or existing mlflow.db")
    if create and database is not None and not database.is_file():
        folder = database.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK):
            raise IkpipeError(f"the folder {folder} of the MLflow store {uri} (MLFLOW_TRACKING_URI) does not exist "
                              "or is not writable; create it or set MLFLOW_TRACKING_URI to another store")
    _check_reachable(uri)
    return uri


def _sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI, else None."""
    return Path(uri[len("sqlite:///"):]) if uri.startswith("sqlite:///") else None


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
    database = _sqlite_path(uri)
    if database is not None:
        # keep artifacts beside the database instead of MLflow's ./mlruns default
        location = (database.parent / "mlartifacts" / name).resolve().as_uri()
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
    """Handle on an MLflow run: ``run_id``, and logging that goes straight to the tracking store.
    ``record`` is what :meth:`save_id` writes (the run id, its experiment and family)."""

    def __init__(self, client, run_id: str, record: dict | None = None):
        self.client, self.run_id = client, run_id
        self.record = record or {"run_id": run_id}

    def save_id(self, folder) -> Path:
        """Write ``folder/mlflow_run.json`` (give the folder that holds ``model/``); returns its path."""
        path = Path(folder) / RUN_FILE
        write_json_atomic(path, self.record)
        return path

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
def start_model_run(robot: str, family: str, params: dict, tags: dict | None = None) -> Iterator[ModelRun]:
    """Create the run for ``robot`` × ``family`` in experiment ``robot`` and yield a :class:`ModelRun`.

    Logs ``params`` (flattened) and tags (git commit, ikpipe version, plus ``tags``, e.g.
    the dataset hash). The run ends FINISHED, KILLED on an interrupt, FAILED on a bug. Validate the
    user's input *before* entering where possible; bad input found only during the fit (an
    IkpipeError, e.g. a rule grid too large for the inputs the data gives) deletes the run, so
    bad input never leaves a run behind.
    """
    uri = tracking_uri()
    client = _client(uri)
    all_tags = {"git_commit": git_commit(), "ikpipe_version": __version__, "robot": robot, "family": family,
                **{k: str(v) for k, v in (tags or {}).items()}}
    exp_id = _experiment_id(client, robot, uri)
    _fail_orphans(client, exp_id, robot, family)
    all_tags.update({"ikpipe.pid": str(os.getpid()), "ikpipe.host": host_name()})
    run_id = client.create_run(exp_id, tags=all_tags, run_name=f"{robot}-{family}").info.run_id
    try:
        from mlflow.entities import Param

        flat = flatten_params(params)
        items = [Param(k, v) for k, v in sorted(flat.items())]
        for lo in range(0, len(items), 100):   # MLflow accepts at most 100 params per batch
            client.log_batch(run_id, params=items[lo:lo + 100])
        yield ModelRun(client, run_id, {"run_id": run_id, "experiment_id": exp_id, "experiment": robot,
                                        "family": family})
    except BaseException as exc:
        # an interrupt (Ctrl-C, or SIGTERM/SIGHUP raised as SystemExit by ikpipe.interrupts): KILLED
        status = "KILLED" if isinstance(exc, (KeyboardInterrupt, SystemExit)) else "FAILED"
        try:
            client.set_terminated(run_id, status=status)
            if isinstance(exc, IkpipeError):
                client.delete_run(run_id)
        except Exception:  # the store went away: the run's own error matters more (the next run fails it)
            pass
        raise
    client.set_terminated(run_id, status="FINISHED")


def _fail_orphans(client, exp_id: str, robot: str, family: str) -> None:
    """Mark FAILED the RUNNING runs of ``robot`` × ``family`` whose ikpipe process (on this host) is
    gone, e.g. killed with SIGKILL or by the OOM killer; one line on stderr names them."""
    found = client.search_runs([exp_id], filter_string=f"tags.family = '{family}' and attributes.status = 'RUNNING'",
                               max_results=100)
    orphans = [r.info.run_id for r in found
               if r.data.tags.get("ikpipe.host") == host_name() and r.data.tags.get("ikpipe.pid", "").isdigit()
               and not process_alive(int(r.data.tags["ikpipe.pid"]))]
    for run_id in orphans:
        client.set_terminated(run_id, status="FAILED")
        client.set_tag(run_id, "ikpipe.ended", "its process was gone; marked FAILED by a later run")
    if orphans:
        sys.stderr.write(f"marked FAILED {len(orphans)} MLflow run(s) of {robot}-{family} left RUNNING by a "
                         f"process that no longer runs: {', '.join(orphans)}\n")


def run_file(model_dir) -> Path:
    """Where the run id of the model in ``model_dir`` is kept: ``mlflow_run.json`` beside the folder."""
    return Path(model_dir).parent / RUN_FILE


def read_run_id(model_dir) -> str | None:
    """The run id kept beside ``model_dir`` (:func:`run_file`), or None when there is none."""
    path = run_file(model_dir)
    try:
        return json.loads(path.read_text(encoding="utf-8"))["run_id"]
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RunUnavailable(f"{path} is damaged ({exc}); retrain the model with ikpipe train") from exc


def find_model_run(model_dir) -> ModelRun:
    """The MLflow run of the model in ``model_dir`` (its id kept beside the folder, :func:`run_file`).

    Raises :class:`RunUnavailable` saying why not: no run id, the tracking server does not answer
    (within seconds), or the tracking store (an SQLite file that does not exist is never created
    here) or the run in it does not exist; an IkpipeError when ``MLFLOW_TRACKING_URI`` is malformed.
    """
    run_id = read_run_id(model_dir)
    if run_id is None:
        raise RunUnavailable(f"no {run_file(model_dir)} beside the model folder (`ikpipe train` writes it)",
                             no_run_id=True)
    uri = tracking_uri()
    _check_form(uri)
    try:
        _check_reachable(uri)
    except IkpipeError as exc:
        raise RunUnavailable(str(exc)) from exc
    database = _sqlite_path(uri)
    if database is not None and not database.is_file():
        raise RunUnavailable(f"the MLflow store {uri} holding run {run_id} of {model_dir} does not exist; "
                             "set MLFLOW_TRACKING_URI to the store the model was trained with")
    client = _client(uri)
    try:
        client.get_run(run_id)
    except Exception as exc:  # mlflow raises MlflowException (or a REST error) for unknown runs
        raise RunUnavailable(f"MLflow run {run_id} of {model_dir} is not in {uri} ({exc}); "
                             "set MLFLOW_TRACKING_URI to the store the model was trained with") from exc
    return ModelRun(client, run_id)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value \
        and abs(value) != float("inf")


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
