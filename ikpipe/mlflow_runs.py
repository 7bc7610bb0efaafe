"""MLflow runs: one experiment per robot, one run per robot × family.

The only module that imports mlflow, and only the stages (:mod:`ikpipe.stages`) use it.
The tracking URI is ``MLFLOW_TRACKING_URI`` if set (e.g. a remote ``mlflow server``),
else an embedded SQLite database ``sqlite:///<cwd>/mlflow.db`` (MLflow's file store
``./mlruns`` is deprecated and never used; local artifacts go to ``<db folder>/mlartifacts``).
``train`` creates the run and stores its id beside the model folder, in
``OUT/mlflow_run.json`` next to ``OUT/model/``: outside the DVC-cached model, so a new
run id never changes the model's hash. ``eval`` and ``export`` resume it with
:func:`find_model_run`.

What a run shows is kept to what a person compares: at most about 30 metrics with their units in
their names (:func:`train_summary`, :func:`eval_summary`, :func:`export_summary`; the DLS's own
figures in the DLS's run only), a one-line description (``mlflow.note.content``), the detail as
JSON artifacts, the position-error plots as images (side by side across runs in the chart view), and
the trained model as the MLflow Model ``model`` (:meth:`ModelRun.log_model`). Each experiment keeps
a runs-table view sorted by the headline metric (:func:`runs_view`). An SQLite store's artifacts live
in MLflow's proxied artifact store (``mlflow-artifacts:/``, under ``<database folder>/mlartifacts``),
so the project can be copied or moved (:func:`_local_artifact_repository`).
Experiments are tagged for MLflow's model-training view (:data:`EXPERIMENT_KIND`).

Every stage that logs calls :func:`check_store` (or :func:`find_model_run`) before any work, so a
malformed ``MLFLOW_TRACKING_URI`` or an unreachable server is reported in seconds. A run ends
FINISHED, FAILED on an error, KILLED on an interrupt (Ctrl-C, SIGTERM, SIGHUP); a run left
RUNNING by a process that was killed outright is marked FAILED by the next run of the same robot
and family on the same host. MLflow's temporary files live in a folder of this process
(:func:`_scratch_folder`), so that one a killed process left is found and removed by the next.
"""

from __future__ import annotations

import atexit
import functools
import importlib
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from . import __version__, interrupts
from .errors import IkpipeError
from .fileio import host_name, lack_of_space, load_json_bounded, owned_folder, process_alive, write_json_atomic
from .interrupts import raise_if_interrupted

RUN_FILE = "mlflow_run.json"
MAX_PARAM_CHARS = 6000
SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks")
"""URI schemes of the tracking stores ikpipe accepts (a ``+driver`` suffix allowed: postgresql+psycopg2)."""

ACCEPTED = ("sqlite:///ABSOLUTE/PATH/mlflow.db, http(s)://HOST:PORT of an `mlflow server`, a database URL "
            "(postgresql://, mysql://, mssql://) or databricks; unset it for sqlite:///<working folder>/mlflow.db")
PREFLIGHT_TIMEOUT_S = 5
"""How long :func:`check_store` waits for a tracking server (one attempt, no retries)."""


def tracking_uri() -> str:
    """``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<absolute cwd>/mlflow.db``; a relative SQLite path
    (``sqlite:///mlflow.db``, relative to the working folder as in SQLAlchemy) is made absolute, so that the
    store's artifact folder, Ray's workers and MLflow's Model logging all find the same database."""
    uri = os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd().resolve() / 'mlflow.db'}"
    database = _sqlite_path(uri)
    return uri if database is None or database.is_absolute() else f"sqlite:///{Path.cwd().resolve() / database}"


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


def _scheme(uri: str) -> str:
    """The store kind of a tracking ``uri``: its scheme without a ``+driver`` suffix, lower case."""
    return "databricks" if uri == "databricks" else urlparse(uri).scheme.split("+")[0].lower()


def _check_form(uri: str) -> None:
    """IkpipeError unless ``uri`` has the form of a store ikpipe accepts (:data:`SCHEMES`)."""
    scheme = _scheme(uri)
    if scheme not in SCHEMES or (scheme in ("http", "https") and not urlparse(uri).hostname) or \
            (scheme == "sqlite" and not uri.startswith("sqlite:///")):
        raise IkpipeError(f"MLFLOW_TRACKING_URI={uri!r} is not a tracking store ikpipe can use; give {ACCEPTED}")


DRIVER_PACKAGES = {"psycopg": "psycopg[binary]", "psycopg2": "psycopg2-binary", "pg8000": "pg8000",
                   "MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                   "pyodbc": "pyodbc", "pymssql": "pymssql", "databricks": "databricks-sdk"}
"""The pip package of each driver module a tracking store may need (others: the module's own name)."""


def _check_driver(uri: str) -> None:
    """IkpipeError naming the package to install when the Python driver of a database or Databricks
    ``uri`` is missing (the database's default driver, or its ``+driver``, as SQLAlchemy resolves it).
    The URI itself is not shown: it may hold a password."""
    scheme = _scheme(uri)
    if scheme in ("sqlite", "http", "https"):   # their drivers come with Python and MLflow
        return
    try:
        if scheme == "databricks":
            importlib.import_module("databricks.sdk")
        else:
            from sqlalchemy.engine import make_url
            from sqlalchemy.exc import ArgumentError, NoSuchModuleError

            try:
                make_url(uri).get_dialect().import_dbapi()
            except (ArgumentError, NoSuchModuleError) as exc:
                raise IkpipeError(f"MLFLOW_TRACKING_URI is not a {scheme} database URL SQLAlchemy can open "
                                  f"({' '.join(str(exc).split())[:200]}); give {ACCEPTED}") from None
    except ImportError as exc:
        module = exc.name or str(exc)
        package = DRIVER_PACKAGES.get(module.split(".")[0], module)
        raise IkpipeError(f"the {scheme} tracking store of MLFLOW_TRACKING_URI needs the Python module {module}, which "
                          f"is not installed: pip install '{package}', or set MLFLOW_TRACKING_URI to another store "
                          "(unset: sqlite:///<working folder>/mlflow.db)") from None


@contextmanager
def _environment(names: dict[str, str]):
    """Set the environment variables ``names`` for the block, then restore the user's values."""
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


def _one_quick_attempt():
    # MLflow's documented defaults (5 retries, 120 s each) keep an unreachable server silent for
    # minutes; the check makes one attempt with a short timeout.
    return _environment({"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0",
                         "MLFLOW_HTTP_REQUEST_TIMEOUT": str(PREFLIGHT_TIMEOUT_S)})


def _check_reachable(uri: str) -> None:
    """IkpipeError unless the tracking server of an http(s) ``uri`` answers within a few seconds, or
    Databricks (``databricks``, ``databricks://PROFILE``) answers with the configured credentials."""
    if _scheme(uri) not in ("http", "https", "databricks"):
        return
    databricks = logging.getLogger("mlflow.utils.databricks_utils")
    quiet = databricks.disabled
    try:
        # MLflow's warning of missing Databricks credentials: the error below says it in one line
        databricks.disabled = True
        with _one_quick_attempt():
            _client(uri).search_experiments(max_results=1)
    except Exception as exc:  # MlflowException wrapping the connection error or the HTTP status
        reason = " ".join(str(exc).split())
        if _scheme(uri) == "databricks":
            raise IkpipeError(f"the Databricks tracking store {uri} (MLFLOW_TRACKING_URI) cannot be used "
                              f"({reason.split('. ')[0][:200]}); configure its authentication (e.g. DATABRICKS_HOST "
                              "and DATABRICKS_TOKEN, or `databricks auth login`), or set MLFLOW_TRACKING_URI to "
                              "another store") from None
        reason = "connection refused or no answer" if "NewConnectionError" in reason or "timed out" in reason \
            else reason[:200]
        raise IkpipeError(f"the MLflow tracking server {uri} (MLFLOW_TRACKING_URI) did not answer within "
                          f"{PREFLIGHT_TIMEOUT_S} s ({reason}); start it, or set MLFLOW_TRACKING_URI to a "
                          f"reachable server, or unset it to log to sqlite:///<working folder>/mlflow.db") from exc
    finally:
        databricks.disabled = quiet


def _check_writable_folder(folder: Path, uri: str) -> None:
    """IkpipeError unless files can be created in ``folder``, the folder of the SQLite store ``uri``
    (SQLite writes its journal beside the database). A real attempt, not the permission bits: a
    pseudo file system such as /proc lets root "write" yet creates nothing, and MLflow would retry
    opening the database there for about 100 s."""
    if not folder.is_dir():
        reason = "does not exist" if not folder.exists() else "is not a folder"
    else:
        try:
            tempfile.TemporaryFile(dir=folder).close()   # unnamed where the system allows: nothing left behind
            return
        except OSError as exc:
            reason = f"is no folder where files can be created ({exc.strerror})"
    raise IkpipeError(f"the folder {folder} of the MLflow store {uri} (MLFLOW_TRACKING_URI) {reason}; create "
                      "it or set MLFLOW_TRACKING_URI to a store in a writable folder")


def check_store(create: bool = False) -> str:
    """Check the tracking store before any work; returns its URI.

    IkpipeError naming ``MLFLOW_TRACKING_URI`` when it is malformed, when the Python driver of its
    database (or of Databricks) is not installed, when a tracking server (or Databricks) does not
    answer within :data:`PREFLIGHT_TIMEOUT_S`, when an SQLite database is no regular SQLite file or
    its folder is not one where files can be created (an existing database, or with ``create``: the
    stage may create the store).
    """
    uri = tracking_uri()
    _check_form(uri)
    _check_driver(uri)
    database = _sqlite_path(uri)
    if database is not None and database.exists():
        if not database.is_file():
            raise IkpipeError(f"the MLflow store {database} (MLFLOW_TRACKING_URI) is not a regular file; point "
                              "MLFLOW_TRACKING_URI at a new or existing mlflow.db")
        try:
            with open(database, "rb") as file:
                header = file.read(16)
        except OSError as exc:
            raise IkpipeError(f"cannot read the MLflow store {database} (MLFLOW_TRACKING_URI): {exc.strerror}; "
                              "set MLFLOW_TRACKING_URI to a readable SQLite file") from None
        if header and header != b"SQLite format 3\x00":   # an empty file: SQLite starts a database in it
            raise IkpipeError(f"the MLflow store {database} (MLFLOW_TRACKING_URI) is not an SQLite database; "
                              "point MLFLOW_TRACKING_URI at a new or existing mlflow.db")
    if database is not None and (create or database.exists()):
        _check_writable_folder(database.parent, uri)
    _check_reachable(uri)
    return uri


def _sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI, else None."""
    return Path(uri[len("sqlite:///"):]) if uri.startswith("sqlite:///") else None


STORE_FULL = "database or disk is full"
"""SQLite's message for SQLITE_FULL (no room left for the database), as SQLAlchemy and MLflow pass it on."""


def _full_disk(exc: BaseException | None) -> str | None:
    """What filled up when ``exc`` (or an exception it was raised from) is a write to the store failing for
    lack of space: an artifact or temporary file (ENOSPC, EDQUOT, EFBIG; its path when known) or SQLite's
    SQLITE_FULL. None for anything else."""
    if code := lack_of_space(exc):
        failed = next((e for e in _chain(exc) if isinstance(e, OSError) and e.filename), None)
        return os.strerror(code) + ("" if failed is None else f" writing {failed.filename}")
    return STORE_FULL if any(STORE_FULL in str(e) for e in _chain(exc)) else None


def _chain(exc: BaseException | None) -> Iterator[BaseException]:
    while exc is not None:
        yield exc
        exc = exc.__cause__ or exc.__context__


def _store_place(uri: str) -> str:
    """Where the store ``uri`` keeps its data: an SQLite database's folder (with ``mlartifacts/``), else the URI."""
    database = _sqlite_path(uri)
    return f"{database.parent} (MLFLOW_TRACKING_URI {uri})" if database is not None else f"{uri} (MLFLOW_TRACKING_URI)"


def _outside_store(exc: BaseException, uri: str) -> Path | None:
    """The folder of the file whose write failed for lack of space in ``exc`` when it is no part of the
    store ``uri`` (MLflow's temporary files, :func:`_in_scratch`), else None."""
    failed = next((e.filename for e in _chain(exc) if isinstance(e, OSError) and e.filename), None)
    database = _sqlite_path(uri)
    if failed is None or not lack_of_space(exc):
        return None
    folder = Path(os.fsdecode(failed)).absolute().parent
    return None if database is not None and database.absolute().parent in (folder, *folder.parents) else folder


@contextmanager
def _full_disk_refused(uri: str) -> Iterator[None]:
    """Raise a full disk of the store ``uri`` (or of MLflow's temporary files) met in the block as one
    IkpipeError (the stages roll their outputs back on it, and a run being created is deleted: nothing
    is recorded half)."""
    try:
        yield
    except Exception as exc:
        reason = _full_disk(exc)
        if reason is None:
            raise
        outside = _outside_store(exc, uri)
        if outside is not None:
            raise IkpipeError(f"no space left for MLflow's temporary files ({reason}), so the run could not be "
                              f"recorded: free space on the disk of {outside} (or set TMPDIR to a folder with room) "
                              "and rerun; the command's outputs were left as they were") from exc
        raise IkpipeError(f"the disk of the MLflow store is full ({reason}), so the run could not be recorded: "
                          f"free space on the disk of {_store_place(uri)}, or set MLFLOW_TRACKING_URI to a store with "
                          "room, and rerun; the command's outputs were left as they were") from exc


SCRATCH = "mlflow"
"""The name of this process's folder for MLflow's temporary files (:func:`_in_scratch`)."""

_scratch: dict[int, tuple[Path, Path]] = {}
"""pid → (the system's temporary folder, this process's scratch folder in it)."""


def _scratch_folder() -> Path:
    """This process's folder for MLflow's temporary files, ``<system temporary folder>/.mlflow.ikpipe-<pid>@<host>.<random>``
    (created on first use, removed when the process ends). Those a killed process left (kill -9: MLflow's
    copies of a model being logged, of artifacts) are removed when the next ikpipe process creates its own."""
    pid = os.getpid()
    base, folder = _scratch.get(pid) or (Path(tempfile.gettempdir()), None)
    if folder is None or not folder.is_dir():
        folder = owned_folder(base, SCRATCH)
        if pid not in _scratch:
            atexit.register(_remove_scratch, pid)
        _scratch[pid] = base, folder
    return folder


def _remove_scratch(pid: int) -> None:
    if os.getpid() == pid and pid in _scratch:   # a forked child's exit leaves its parent's folder alone
        folder = _scratch.pop(pid)[1]
        if tempfile.tempdir == str(folder):
            tempfile.tempdir = None
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def _in_scratch() -> Iterator[None]:
    """MLflow's temporary files and folders made in the block (Python's ``tempfile``) go to this process's
    scratch folder (:func:`_scratch_folder`), never left behind in the system's temporary folder."""
    saved = tempfile.tempdir
    tempfile.tempdir = str(_scratch_folder())
    try:
        yield
    finally:
        tempfile.tempdir = saved


class _QuietFullDisk(logging.Filter):
    """Drops MLflow's traceback of a full SQLite database: ikpipe reports it as one line (:func:`_full_disk_refused`)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return STORE_FULL not in record.getMessage()


_QUIET_FULL_DISK = _QuietFullDisk()

HTTP_LIMITS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_TIMEOUT": "30"}
"""The bounds of MLflow's requests to a tracking server unless the user sets them: MLflow's own
defaults (7 retries with doubling waits, 120 s each) keep a server that went away silent for many
minutes; these give up within about two minutes."""


class _Client:
    """An ``MlflowClient`` of the store ``uri`` whose every call raises a full disk of the store as an
    IkpipeError (:func:`_full_disk_refused`) and keeps its temporary files in this process's scratch
    folder (:func:`_in_scratch`); everything else is the client's."""

    def __init__(self, uri: str):
        from mlflow.tracking import MlflowClient

        self.uri = uri
        with _full_disk_refused(uri), _in_scratch():
            self._client = MlflowClient(tracking_uri=uri)

    def __getattr__(self, name: str):
        value = getattr(self._client, name)
        if not callable(value):
            return value

        @functools.wraps(value)
        def call(*args, **kwargs):
            with _full_disk_refused(self.uri), _in_scratch():
                return value(*args, **kwargs)
        return call


def _client(uri: str | None = None) -> _Client:
    """A client of the store ``uri`` (default: :func:`tracking_uri`). A new SQLite store gets its
    tables here, with the signals held: MLflow's migrations stopped half-way leave a store no
    command can open."""
    serve_artifacts_locally()
    logging.getLogger("mlflow.store.db.utils").addFilter(_QUIET_FULL_DISK)   # added once: a set of filters
    for name, value in HTTP_LIMITS.items():
        os.environ.setdefault(name, value)
    uri = uri or tracking_uri()
    database = _sqlite_path(uri)
    if database is None or (database.exists() and database.stat().st_size > 0):
        return _Client(uri)
    with interrupts.held():
        client = _Client(uri)
        client.search_experiments(max_results=1)
    return client


ARTIFACTS_FOLDER = "mlartifacts"
"""Where the artifacts of an SQLite store live: ``<database folder>/mlartifacts``, also the default
``--artifacts-destination`` of ``mlflow server`` / ``mlflow ui`` started in that folder."""


def _local_artifact_repository(artifact_uri: str, tracking_uri: str | None = None, registry_uri: str | None = None):
    """The artifact repository of a ``mlflow-artifacts:/<path>`` URI: through the tracking server when the
    tracking URI is one (MLflow's own behaviour), else, for an SQLite store, the folder
    ``<database folder>/mlartifacts/<path>`` (what a server started beside the database would serve)."""
    from mlflow.store.artifact.local_artifact_repo import LocalArtifactRepository
    from mlflow.store.artifact.mlflow_artifacts_repo import MlflowArtifactsRepository
    from mlflow.tracking import get_tracking_uri

    database = _sqlite_path(tracking_uri or get_tracking_uri())
    if database is None:
        return MlflowArtifactsRepository(artifact_uri, tracking_uri=tracking_uri, registry_uri=registry_uri)
    # absolute: a relative sqlite:/// path is relative to the working folder (SQLAlchemy's reading)
    folder = database.absolute().parent / ARTIFACTS_FOLDER / urlparse(artifact_uri).path.lstrip("/")
    return LocalArtifactRepository(folder.as_uri(), tracking_uri=tracking_uri, registry_uri=registry_uri)


def serve_artifacts_locally() -> None:
    """Let this process read and write ``mlflow-artifacts:`` locations without a server when the store is
    SQLite (:func:`_local_artifact_repository`); MLflow alone refuses them outside an http(s) tracking URI.
    Every store function here calls it; other code reading an SQLite store's artifacts (e.g.
    ``mlflow.pyfunc.load_model("runs:/<run id>/model")``) calls it first."""
    from mlflow.store.artifact.artifact_repository_registry import _artifact_repository_registry

    _artifact_repository_registry.register("mlflow-artifacts", _local_artifact_repository)


EXPERIMENT_KIND = "custom_model_development"
"""The ``mlflow.experimentKind`` tag of ikpipe's experiments: MLflow's UI opens them on the model-training
view (runs table, charts, logged models) instead of the GenAI view (traces)."""


def _experiment_id(client, name: str, uri: str) -> str:
    exp = client.get_experiment_by_name(name)
    if exp is not None:
        if exp.lifecycle_stage != "active":
            client.restore_experiment(exp.experiment_id)
        if "mlflow.experimentKind" not in exp.tags:   # a kind chosen in the UI is kept
            client.set_experiment_tag(exp.experiment_id, "mlflow.experimentKind", EXPERIMENT_KIND)
        return exp.experiment_id
    # An SQLite store's experiments keep their artifacts in the proxied store of MLflow's tracking server,
    # a location relative to the server's --artifacts-destination: copying or moving the project (database
    # and mlartifacts/ together) keeps them readable, where an absolute file:// location would not.
    # A tracking server gives its own default (its proxied store when it serves artifacts).
    location = f"mlflow-artifacts:/{name}" if _sqlite_path(uri) is not None else None
    note = (f"Learned inverse kinematics of {name}: one run per model family (ikpipe train, eval, export) and "
            "one for the exact DLS reference (family dls). Sort the runs by the suite's open-loop p95 position "
            "error, suite_open_pos_err_max_p95 in the robot's length unit (e.g. _m, _inch), as the saved view "
            "ikpipe does; each run's description holds its result.")   # no <...>: the UI renders it as markup
    return client.create_experiment(name, artifact_location=location, tags={
        "mlflow.experimentKind": EXPERIMENT_KIND, "mlflow.note.content": note})


RUNS_VIEW = "ikpipe"
"""The key of the runs-table view ikpipe keeps in each experiment: the MLflow UI opens it at
``#/experiments/<id>/runs?viewStateShareKey=ikpipe`` (MLflow's shared views, an experiment tag)."""


def runs_view(length_unit: str, trajectories: list[str]) -> dict:
    """The runs-table view of an experiment whose robot measures lengths in ``length_unit``: sorted by
    :func:`headline_metric` (best first) with the headline metrics as columns: the suite's p95 open and
    closed loop and their ratios to the DLS, the largest open and closed-loop error on each of the
    named ``trajectories``, µs per step and the test error. In the form of MLflow's shared view state
    (search facets and UI state in one JSON object; columns named ``metrics.`<name>```)."""
    unit = unit_suffix(length_unit)
    names = [headline_metric(length_unit), "suite_open_pos_err_max_p95_ratio_to_dls",
             f"suite_closed_pos_err_max_p95_{unit}", "suite_closed_pos_err_max_p95_ratio_to_dls",
             *(f"{name}_{loop}_pos_err_max_{unit}" for name in trajectories for loop in ("open", "closed")),
             "step_time_us", "step_time_ratio_to_dls", "test_mse_label_units"]
    columns = ["attributes.`Models`", *(f"metrics.`{name}`" for name in names)]
    return {"orderByKey": f"metrics.`{names[0]}`", "orderByAsc": True, "selectedColumns": columns,
            "columnOrder": columns,   # wide enough (pixels) for each metric's name in full
            "columnWidths": {f"metrics.`{name}`": 6 * len(name) + 40 for name in names}}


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

    def log_json(self, value, artifact_file: str) -> None:
        """Upload ``value`` as the JSON artifact ``artifact_file`` (e.g. ``train/fit_history.json``)."""
        self.client.log_text(self.run_id, json.dumps(value, indent=1, default=float), artifact_file)

    def describe(self, text: str) -> None:
        """Set the run's one-line description (the ``mlflow.note.content`` tag the UI shows)."""
        self.client.set_tag(self.run_id, "mlflow.note.content", text)

    def log_train(self, metrics: dict, history: list[dict], metrics_file: Path) -> None:
        """Log a training's headline metrics (:func:`train_summary` of ``metrics``, train_metrics.json's
        content), its description, ``history`` (every fit step of every sub-model) as
        ``train/fit_history.json`` and ``metrics_file`` under ``train/``."""
        self.log_metrics(train_summary(metrics))
        self.log_json(history, "train/fit_history.json")
        self.log_artifacts([metrics_file], "train")
        self.describe(train_note(metrics))

    def log_eval(self, robot: str, family: str, metrics: dict, length_unit: str, artifacts: list,
                 note_extra: str = "") -> None:
        """Log an evaluation's headline metrics (:func:`eval_summary`), its files under ``eval/`` and a
        description of its result (followed by ``note_extra``)."""
        self.log_metrics(eval_summary(metrics, length_unit, dls=family == "dls"))
        self.log_artifacts(artifacts, "eval")
        self.log_key_plots(artifacts)
        self.describe(eval_note(robot, family, metrics, length_unit) + note_extra)
        experiment_id = self.client.get_run(self.run_id).info.experiment_id
        self.client.set_experiment_tag(experiment_id, f"mlflow.sharedViewState.{RUNS_VIEW}",
                                       json.dumps(runs_view(length_unit, trajectory_names(metrics))))

    def log_key_plots(self, artifacts: Iterable) -> None:
        """Log the position-error plots (``*_pos_err.png``) of the ``plots`` folders among ``artifacts`` as
        MLflow images keyed by their names (``circle_open_pos_err``, step 0): flat in ``images/``, so the
        UI's chart view shows each key's plot of every run side by side (an image grid)."""
        from PIL import Image

        for folder in (Path(p) for p in artifacts):
            if folder.name == "plots" and folder.is_dir():
                for path in sorted(folder.glob("*_pos_err.png")):
                    with Image.open(path) as image:
                        self.client.log_image(self.run_id, image.convert("RGB"), key=path.stem, step=0)

    def training_note(self) -> str:
        """The training's part of the run's description ("" when the run has no test error)."""
        value = self.client.get_run(self.run_id).data.metrics.get("test_mse_label_units")
        return "" if value is None else f"; test MSE {value:.3g} (label units)"

    def log_model(self, model_dir, robot, family: str, region, example_q, register: str | None = None) -> str:
        """Log the ikpipe model folder ``model_dir`` as the MLflow Model ``model`` of this run (a pyfunc,
        see :func:`pyfunc_model`; loadable as ``runs:/<run id>/model``) and, with ``register``, register
        it as a new version of the registered model of that name. Returns the logged model's URI.

        ``robot`` is the training :class:`~ikpipe.kinematics.Robot`, ``region`` the model's working
        region (:class:`~ikpipe.region.Region`, or None), ``example_q (n, dof)`` float64 the input
        example. The signature is q (N, dof) float64 → J† (N, dof·task_dim) float64, each row J†(q)
        flattened row-major (``row.reshape(dof, task_dim)`` gives the matrix), exactly what
        ``Model.predict`` returns; the metadata holds the robot name, its kinematics hash and length
        unit, the family, the working region (JSON form) and that layout. The pip requirements are
        given (this ikpipe version and MLflow), so nothing is inferred: the model needs the ikpipe
        package installed where it is loaded, as its code lives there (``pyfunc_model``).
        """
        import mlflow.pyfunc
        from mlflow.models import Model

        with self._logging_environment(), tempfile.TemporaryDirectory() as tmp:
            code = Path(tmp) / "ikpipe_pyfunc.py"
            code.write_text(PYFUNC_CODE, encoding="utf-8")
            # Model.log, not mlflow.pyfunc.log_model: it takes the run id, so no fluent run is started
            # (whose end would mark the run FINISHED before the stage is done)
            info = Model.log(None, mlflow.pyfunc, name="model", run_id=self.run_id, python_model=str(code),
                             artifacts={"model": str(model_dir)}, signature=_signature(robot, np.float64),
                             input_example=np.asarray(example_q, dtype=np.float64),
                             metadata=_model_metadata(robot, family, region),
                             pip_requirements=[f"ikpipe=={__version__}", f"mlflow=={mlflow.__version__}"],
                             registered_model_name=register)
        return info.model_uri

    def log_onnx_model(self, onnx_path, robot, family: str, region, dtype: str) -> str:
        """Log the exported ONNX graph ``onnx_path`` (input ``q`` (N, dof), output ``pinv`` (N, dof·task), in
        ``dtype`` float32 or float64) as the MLflow Model ``onnx_model`` of this run, MLflow's onnx flavor
        (its pyfunc runs onnxruntime; nothing of ikpipe is needed to load it), with :meth:`log_model`'s
        signature layout and metadata. Returns its URI."""
        import mlflow.onnx
        import onnx
        from mlflow.models import Model

        with self._logging_environment():
            info = Model.log(None, mlflow.onnx, name="onnx_model", run_id=self.run_id,
                             onnx_model=onnx.load(str(onnx_path)), signature=_signature(robot, np.dtype(dtype)),
                             metadata={**_model_metadata(robot, family, region), "exported_from": "ikpipe export"},
                             pip_requirements=[f"onnx=={onnx.__version__}", "onnxruntime",
                                               f"mlflow=={mlflow.__version__}"])
        return info.model_uri

    @contextmanager
    def _logging_environment(self) -> Iterator[None]:
        """The environment under which MLflow's Model.log writes into this run's store and experiment; a
        full disk of the store met there is an IkpipeError and the temporary files go to this process's
        scratch folder (as for every call of the client; TMPDIR too, for any process MLflow starts)."""
        experiment_id = self.client.get_run(self.run_id).info.experiment_id
        with _full_disk_refused(self.client.uri), _in_scratch(), _environment({
                "MLFLOW_TRACKING_URI": self.client.uri, "MLFLOW_EXPERIMENT_ID": experiment_id,
                "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false", "TMPDIR": str(_scratch_folder())}):
            yield


def _signature(robot, dtype):
    """q (N, dof) → J† (N, dof·task_dim), both of ``dtype``."""
    from mlflow.models import ModelSignature
    from mlflow.types import Schema, TensorSpec

    dtype = np.dtype(dtype)
    return ModelSignature(inputs=Schema([TensorSpec(dtype, (-1, robot.dof))]),
                          outputs=Schema([TensorSpec(dtype, (-1, robot.label_dim))]))


def _model_metadata(robot, family: str, region) -> dict:
    """An MLflow Model's metadata: robot, kinematics identity, length unit, family, working region, layout."""
    return {"robot": robot.name, "kinematics_hash": robot.kinematics_hash, "family": family,
            "length_unit": robot.length_unit, "working_region": None if region is None else region.to_dict(),
            "output": f"J+ (N, {robot.label_dim}): row n is J+(q[n]) of shape ({robot.dof}, {robot.task_dim}) "
                      "flattened row-major"}


def check_model_name(name: str) -> None:
    """IkpipeError unless ``name`` can name a registered model (not empty, no "/" or ":", MLflow's rule)."""
    if not name.strip() or "/" in name or ":" in name:
        raise IkpipeError(f"--register {name!r} cannot name a registered model: give a name without '/' or ':', "
                          "e.g. planar3r-mlp")


def headline_metric(length_unit: str) -> str:
    """The metric a robot's runs are ranked by: the suite's open-loop p95 position error in its unit."""
    return f"suite_open_pos_err_max_p95_{unit_suffix(length_unit)}"


def check_registered_robot(name: str, robot: str, kinematics_hash: str, option: str, client=None) -> list:
    """The versions of the registered model ``name`` (none if it does not exist); IkpipeError if one
    is a model of another robot file than ``kinematics_hash``'s, since ``models:/<name>@<alias>``
    must fit the arm that loads it. ``option`` is the command's option that names the model."""
    if client is None:
        client = _client(check_store())
    versions = client.search_model_versions(f"name = '{name}'")
    for version in versions:
        theirs = _kinematics_hash_of(version.source)
        if theirs != kinematics_hash:
            raise IkpipeError(f"the registered model {name} holds version {version.version}, a model of another "
                              f"robot file (kinematics hash {str(theirs)[:12]}…, this {robot} "
                              f"{kinematics_hash[:12]}…); give this robot file's models their own with {option}, "
                              f"e.g. {option} {robot}-{kinematics_hash[:8]}")
    return versions


def promote(robot: str, length_unit: str, alias: str, name: str, kinematics_hash: str) -> dict:
    """Give the best model of ``robot`` the alias ``alias`` of the registered model ``name``: the
    finished run of experiment ``robot`` (not the DLS) with a logged MLflow Model made for the robot
    of ``kinematics_hash`` (its metadata's; a model of another robot file of the same name is no
    candidate) and the smallest :func:`headline_metric`. Its model is registered as a new version of
    ``name`` unless a version already comes from that run; ``models:/<name>@<alias>`` then loads it.
    A registered model holds the models of one robot file: IkpipeError if ``name`` has a version of
    another.
    Returns the run id, family, version, metric value and how many better runs were of another robot
    file (``skipped``); IkpipeError when the experiment has no evaluated model of this robot."""
    import mlflow

    check_model_name(name)
    # MLflow's rule: letters, digits, '-' and '_'; "latest" and v<number> name versions, not aliases
    reserved = alias.lower() == "latest" or (alias[:1].lower() == "v" and alias[1:].isdigit())
    if not alias.replace("_", "").replace("-", "").isalnum() or alias.isdigit() or reserved:
        raise IkpipeError(f"--alias {alias!r} cannot name an alias: give letters, digits, '-' or '_' "
                          "(not only digits, not 'latest' or v<number>), e.g. best")
    uri = check_store()
    database = _sqlite_path(uri)
    if database is not None and not database.is_file():   # never created here
        raise IkpipeError(f"no evaluated model of {robot}: the MLflow store {uri} does not exist; run "
                          "`ikpipe train` and `ikpipe eval` first (or set MLFLOW_TRACKING_URI to their store)")
    client = _client(uri)
    metric = headline_metric(length_unit)
    exp = client.get_experiment_by_name(robot)
    runs = [] if exp is None else client.search_runs(
        [exp.experiment_id], filter_string=f"attributes.status = 'FINISHED' and tags.family != 'dls' "
                                           f"and metrics.{metric} >= 0", order_by=[f"metrics.{metric} ASC"])
    runs = [(r, logged[0]) for r in runs if (logged := client.search_logged_models(
        [exp.experiment_id], filter_string=f"source_run_id = '{r.info.run_id}'", max_results=1))]
    if not runs:
        raise IkpipeError(f"no evaluated model of {robot} in {uri}: no finished run with a logged model and "
                          f"the metric {metric}; run `ikpipe train` and `ikpipe eval` first")
    others = []   # better runs whose model was trained on another robot file of this name
    for best, logged in runs:
        theirs = _kinematics_hash_of(logged.model_uri)
        if theirs == kinematics_hash:
            break
        others.append((best.info.run_id, theirs))
    else:
        run_id, theirs = others[0]
        raise IkpipeError(f"no evaluated model of this {robot} in {uri}: the best run {run_id} has a model trained "
                          f"on another robot file of that name (kinematics hash {str(theirs)[:12]}…, this robot "
                          f"{kinematics_hash[:12]}…), and so have the other {len(others) - 1}; pass the robot "
                          "file they were trained on, or train and evaluate models of this one")
    versions = [v for v in check_registered_robot(name, robot, kinematics_hash, "--name", client)
                if v.run_id == best.info.run_id]
    with _full_disk_refused(uri), _in_scratch(), _environment({"MLFLOW_TRACKING_URI": uri}):
        version = versions[0].version if versions else \
            mlflow.register_model(f"runs:/{best.info.run_id}/model", name).version
    client.set_registered_model_alias(name, alias, version)
    return {"run_id": best.info.run_id, "family": best.data.tags.get("family"), "version": str(version),
            "metric": metric, "value": best.data.metrics[metric], "skipped": len(others)}


def _kinematics_hash_of(model_uri: str) -> str | None:
    """The robot kinematics hash in the metadata of the MLflow Model at ``model_uri`` (None: none)."""
    from mlflow.models import get_model_info

    try:
        metadata = get_model_info(model_uri).metadata or {}
    except Exception:   # an unreadable model is no candidate
        return None
    return metadata.get("kinematics_hash") if isinstance(metadata, dict) else None


PYFUNC_CODE = """# An ikpipe model folder as an MLflow pyfunc, logged as code: nothing is pickled.
import mlflow.models

from ikpipe.mlflow_runs import pyfunc_model

mlflow.models.set_model(pyfunc_model())
"""
"""The model code of :meth:`ModelRun.log_model` (MLflow "models from code")."""


def pyfunc_model():
    """An ``mlflow.pyfunc.PythonModel`` over an ikpipe model folder (the artifact ``model``:
    ``model.json`` + ``arrays.npz``): ``load_context`` loads it with :func:`ikpipe.models.load_model`;
    ``predict(q (N, dof))`` returns ``Model.predict(q)``, J† as (N, dof·task_dim) float64."""
    from mlflow.pyfunc import PythonModel

    from .models import load_model

    class JacobianPinv(PythonModel):
        def load_context(self, context):
            self.model = load_model(context.artifacts["model"])

        # an ndarray hint: MLflow checks q against the signature's tensor spec, not against the hint
        def predict(self, context, model_input: np.ndarray, params=None) -> np.ndarray:
            return self.model.predict(np.asarray(model_input, dtype=np.float64))

    return JacobianPinv()


def _run_tags(robot: str, family: str, tags: dict | None = None, *, process: bool = True) -> dict[str, str]:
    """The tags of an ikpipe run of ``robot`` × ``family``: git commit, ikpipe version, robot and family,
    then ``tags`` (values as strings), then with ``process`` this process's pid and host (what
    :func:`_fail_orphans` reads to find a run whose process is gone)."""
    out = {"git_commit": git_commit(), "ikpipe_version": __version__, "robot": robot, "family": family,
           **{k: str(v) for k, v in (tags or {}).items()}}
    if process:
        out.update({"ikpipe.pid": str(os.getpid()), "ikpipe.host": host_name()})
    return out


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
    exp_id = _experiment_id(client, robot, uri)
    _fail_orphans(client, exp_id, robot, family)
    run_id = client.create_run(exp_id, tags=_run_tags(robot, family, tags), run_name=f"{robot}-{family}").info.run_id
    try:
        _log_params(client, run_id, params)
        yield ModelRun(client, run_id, {"run_id": run_id, "experiment_id": exp_id, "experiment": robot,
                                        "family": family})
        # the run ends FINISHED and the stage's outputs are committed as one step (ikpipe.interrupts)
        interrupts.hold()
        raise_if_interrupted()
        client.set_terminated(run_id, status="FINISHED")   # inside: a store that cannot record it fails the stage
    except BaseException as exc:
        # an interrupt (Ctrl-C, or SIGTERM/SIGHUP raised as SystemExit by ikpipe.interrupts): KILLED
        status = "KILLED" if _interrupted(exc) else "FAILED"
        try:
            client.set_terminated(run_id, status=status)
            if isinstance(exc, IkpipeError):
                client.delete_run(run_id)
        except Exception:  # the store went away: the run's own error matters more (the next run fails it)
            pass
        raise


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
    if not path.exists():
        return None
    advice = "retrain the model with ikpipe train"
    try:
        return load_json_bounded(path, "run file", advice)["run_id"]
    except IkpipeError as exc:
        raise RunUnavailable(str(exc)) from exc
    except (KeyError, TypeError) as exc:
        raise RunUnavailable(f"{path} is damaged (no run_id: {exc}); {advice}") from exc


def find_model_run(model_dir) -> ModelRun:
    """The MLflow run of the model in ``model_dir`` (its id kept beside the folder, :func:`run_file`).

    Raises :class:`RunUnavailable` saying why not: no run id, the tracking server does not answer
    (within seconds), the tracking store (an SQLite file that does not exist is never created
    here) or the run in it does not exist, or an SQLite store's folder is not writable; an IkpipeError
    when ``MLFLOW_TRACKING_URI`` is malformed or its driver is not installed.
    """
    run_id = read_run_id(model_dir)
    if run_id is None:
        raise RunUnavailable(f"no {run_file(model_dir)} beside the model folder (`ikpipe train` writes it)",
                             no_run_id=True)
    uri = tracking_uri()
    _check_form(uri)
    _check_driver(uri)
    database = _sqlite_path(uri)
    if database is not None and not database.is_file():
        raise RunUnavailable(f"the MLflow store {uri} holding run {run_id} of {model_dir} does not exist; "
                             "set MLFLOW_TRACKING_URI to the store the model was trained with")
    try:
        _check_reachable(uri)
        if database is not None:   # the run is logged to: SQLite writes beside the database
            _check_writable_folder(database.parent, uri)
    except IkpipeError as exc:
        raise RunUnavailable(str(exc)) from exc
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


def log_dls_reference(robot: str, metrics: dict, length_unit: str, artifacts: list,
                      tags: dict | None = None) -> str:
    """Log the exact-DLS reference evaluation of ``robot`` (its ``metrics``, lengths in ``length_unit``)
    to its one run (experiment ``robot``, tag family=dls), creating it on first use, as
    :meth:`ModelRun.log_eval` does; returns the run id."""
    client, run_id = _robot_run(robot, "dls")
    for key, value in (tags or {}).items():
        client.set_tag(run_id, key, str(value))
    ModelRun(client, run_id).log_eval(robot, "dls", metrics, length_unit, artifacts)
    return run_id


def _robot_run(robot: str, family: str) -> tuple:
    """The client and the one run of ``robot`` tagged ``family`` (the DLS reference, the report): the
    latest such run of experiment ``robot``, created FINISHED on first use."""
    uri = tracking_uri()
    client = _client(uri)
    exp_id = _experiment_id(client, robot, uri)
    found = client.search_runs([exp_id], filter_string=f"tags.family = '{family}'", max_results=1,
                               order_by=["attributes.start_time DESC"])
    if found:
        return client, found[0].info.run_id
    run_id = client.create_run(exp_id, run_name=f"{robot}-{family}",
                               tags=_run_tags(robot, family, process=False)).info.run_id
    client.set_terminated(run_id, status="FINISHED")
    return client, run_id


def log_report(robots: Iterable[str], paths: Iterable) -> list[str]:
    """Log the study report's files ``paths`` (report.md, families.png, summary.json) under ``report/`` of
    one run per robot (run ``<robot>-report``, tag family=report, in experiment ``robot``), each with a
    one-line description; returns the run ids. The report covers every robot, so each robot's
    experiment holds the same files."""
    paths = list(paths)
    run_ids = []
    for robot in robots:
        client, run_id = _robot_run(robot, "report")
        ModelRun(client, run_id).log_artifacts(paths, "report")
        client.set_tag(run_id, "mlflow.note.content", "the study report of every robot and family: "
                       + ", ".join(f"report/{Path(p).name}" for p in paths))
        run_ids.append(run_id)
    return run_ids


# -- what a run shows: a few headline metrics with their units in their names --------------------------

def unit_suffix(length_unit: str) -> str:
    """A robot's length unit as a metric-name suffix: "m", "mm", "inch"."""
    return "".join(c if c.isalnum() else "_" for c in length_unit).strip("_") or "length"


def train_summary(metrics: dict) -> dict[str, float]:
    """The MLflow metrics of a training from ``metrics`` (train_metrics.json's content): J† errors in the
    label units (``*_label_units``: the dataset's J†, 1/length for position rows), the errors of the
    normalised labels the fit minimises (``*_normalised``: mean over sub-models, where the family
    reports them), epochs and wall time in seconds. None values are left out when logged."""
    groups = [g for g in metrics.get("groups") or [] if isinstance(g, dict)]

    def mean(*keys):
        values = [next((g[k] for k in keys if _is_number(g.get(k))), None) for g in groups]
        values = [v for v in values if v is not None]
        return sum(values) / len(values) if values else None

    return {"train_mse_label_units": metrics.get("train_mse"), "val_mse_label_units": metrics.get("val_mse"),
            "test_mse_label_units": metrics.get("test_mse"),
            "test_max_abs_err_label_units": metrics.get("test_max_abs"),
            "train_mse_normalised": mean("train_mse_normalised"),
            "val_mse_normalised": mean("val_mse_normalised", "val_mse"),
            "epochs": metrics.get("epochs"), "train_wall_time_s": metrics.get("wall_time_s")}


def fit_curve(metrics: dict) -> dict[str, float]:
    """The per-step MLflow metrics of one fit step (a family's callback ``metrics``, errors of the
    normalised labels): ``fit.train_mse_normalised``, ``fit.val_rmse_normalised``, ..."""
    return {f"fit.{k}_normalised": v for k, v in metrics.items()
            if k.partition("_")[0] in ("train", "val") and k.partition("_")[2] in ("mse", "rmse")}


def _median(values: list[float]) -> float | None:
    values = sorted(v for v in values if _is_number(v))
    if not values:
        return None
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else (values[mid - 1] + values[mid]) / 2


def trajectory_names(metrics: dict) -> list[str]:
    """The named trajectories of an evaluation's ``metrics`` (``<name>.open.pos_err_max`` keys)."""
    return sorted({k.split(".")[0] for k in metrics if k.endswith((".open.pos_err_max", ".closed.pos_err_max"))}
                  - {"suite"})


def eval_summary(metrics: dict, length_unit: str, dls: bool = False) -> dict[str, float]:
    """The MLflow metrics of an evaluation from its ``metrics`` (metrics.json and timing.json together):
    the largest position error of each named trajectory, open and closed loop
    (``<name>_<loop>_pos_err_max_<unit>``), the suite's 95th percentile of the per-path largest
    error (``suite_<loop>_pos_err_max_p95_<unit>``), the model's time per step (``step_time_us``,
    median over the trajectories) and the steps outside the working region. A model's run (``dls``
    False) adds its ratios to the DLS (``*_ratio_to_dls``: < 1 is better than the DLS); the DLS's
    own figures go to the DLS's run only."""
    unit = unit_suffix(length_unit)
    out = {}
    for name in trajectory_names(metrics):
        for loop in ("open", "closed"):
            out[f"{name}_{loop}_pos_err_max_{unit}"] = metrics.get(f"{name}.{loop}.pos_err_max")
    for loop in ("open", "closed"):
        out[f"suite_{loop}_pos_err_max_p95_{unit}"] = metrics.get(f"suite.{loop}.pos_err_max_p95")
        if not dls:
            out[f"suite_{loop}_pos_err_max_p95_ratio_to_dls"] = metrics.get(f"suite.{loop}.pos_err_max_p95_ratio")
    names = sorted({k.split(".")[0] for k in metrics if k.endswith(".time.model_us")})
    out["step_time_us"] = _median([metrics[f"{n}.time.model_us"] for n in names])
    if not dls:
        out["step_time_ratio_to_dls"] = _median([1 / metrics[f"{n}.time.chol_over_model"] for n in names
                                                 if _is_number(metrics.get(f"{n}.time.chol_over_model"))
                                                 and metrics[f"{n}.time.chol_over_model"] > 0])
    outside = [v for k, v in metrics.items() if k.endswith(".outside_steps") and _is_number(v)]
    out["outside_region_steps"] = sum(outside) if outside else None
    return out


def export_summary(fmt: str, report: dict) -> dict[str, float]:
    """The MLflow metric of an export in format ``fmt``: the largest relative error of its
    verification checks (``export_<fmt>_max_rel_err``; each check's figure is in verification.json)."""
    errors = [c["max_relative_error"] for c in report["checks"] if not c["what"].endswith("status")]
    return {f"export_{fmt}_max_rel_err": max(errors) if errors else None}


def train_note(metrics: dict) -> str:
    """A training's one-line description."""
    test = metrics.get("test_mse")
    score = f"test MSE {test:.3g} (label units)" if _is_number(test) else "no test split"
    return (f"{metrics.get('robot')} {metrics.get('family')}: trained, {score}, {metrics.get('epochs')} epochs "
            f"({metrics.get('stop_reason')}), {metrics.get('wall_time_s', 0):.1f} s; not evaluated yet")


def eval_note(robot: str, family: str, metrics: dict, length_unit: str) -> str:
    """An evaluation's one-line description: the suite's p95 position error (its ratio to the DLS), or
    without a suite the worst named trajectory, and the time per step."""
    summary = eval_summary(metrics, length_unit, dls=family == "dls")
    unit = unit_suffix(length_unit)
    parts = []
    for loop in ("open", "closed"):
        value = summary.get(f"suite_{loop}_pos_err_max_p95_{unit}")
        what = "suite p95"
        if not _is_number(value):
            value = max((v for k, v in summary.items() if k.endswith(f"_{loop}_pos_err_max_{unit}") and _is_number(v)),
                        default=None)
            what = "worst trajectory"
        if not _is_number(value):
            continue
        ratio = summary.get(f"suite_{loop}_pos_err_max_p95_ratio_to_dls") if what == "suite p95" else None
        versus = f" ({ratio:.3g}x the DLS)" if _is_number(ratio) else ""
        parts.append(f"{loop} loop {what} {value:.3g} {length_unit}{versus}")
    step = summary.get("step_time_us")
    who = "exact DLS reference" if family == "dls" else family
    return (f"{robot} {who}: max position error, {', '.join(parts) or 'none tracked'}"
            + (f"; {step:.3g} us per step" if _is_number(step) else ""))


# -- sweeps: one parent run, a child run per trial (ikpipe.stages.sweep) ----------------------------

def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` ends a run by an interrupt: Ctrl-C, a signal's exception, or an error raised
    after a signal (by a cleanup it cut short)."""
    return isinstance(exc, (KeyboardInterrupt, SystemExit)) or interrupts.received() is not None


def _end_run(client, run_id: str, exc: BaseException) -> None:
    """End ``run_id`` after ``exc``: KILLED on an interrupt, else FAILED with the reason as a tag."""
    status = "KILLED" if _interrupted(exc) else "FAILED"
    try:
        client.set_tag(run_id, "ikpipe.ended", " ".join(f"{type(exc).__name__}: {exc}".split())[:500])
        client.set_terminated(run_id, status=status)
    except Exception:  # the store went away: the run's own error matters more
        pass


def _log_params(client, run_id: str, params: dict) -> None:
    """Log ``params`` (flattened) to ``run_id``, at most 100 per batch (MLflow's limit)."""
    from mlflow.entities import Param

    items = [Param(k, v) for k, v in sorted(flatten_params(params).items())]
    for lo in range(0, len(items), 100):
        client.log_batch(run_id, params=items[lo:lo + 100])


class SweepRun(ModelRun):
    """The parent run of a sweep (:func:`start_sweep_run`)."""

    def log_sweep_result(self, objective: str, score: float, values: dict, best_run_id: str,
                         outcomes: dict) -> None:
        """Log the best trial (its ``objective`` ``score``, ``values``, run id), the trial counts and
        every trial's outcome (``outcomes``, as ``sweep/trials.json``), and the run's description."""
        statuses = [o.get("status") for o in outcomes.values()]
        stopped = sum(1 for o in outcomes.values() if o.get("score") is None and o.get("status") == "FINISHED")
        self.log_metrics({f"best_{objective}": score, "trials_finished": statuses.count("FINISHED") - stopped,
                          "trials_stopped_early": stopped, "trials_failed": statuses.count("FAILED")})
        self.client.set_tag(self.run_id, "ikpipe.sweep.best_run_id", best_run_id)
        self.client.set_tag(self.run_id, "ikpipe.sweep.best", json.dumps(values)[:MAX_PARAM_CHARS])
        self.log_json(outcomes, "sweep/trials.json")
        self.describe(f"sweep of {len(outcomes)} trials: best {objective} {score:.4g} with {json.dumps(values)} "
                      f"(run {best_run_id})")


@contextmanager
def start_sweep_run(robot: str, family: str, settings: dict, tags: dict | None = None) -> Iterator[SweepRun]:
    """Create the parent run of a sweep of ``family`` on ``robot`` (experiment ``robot``, run name
    ``<robot>-<family>-sweep``, tag ``ikpipe.kind`` = sweep; ``settings`` logged as params) and yield
    it. It ends FINISHED, KILLED on an interrupt, FAILED otherwise (with the reason as the tag
    ``ikpipe.ended``)."""
    uri = tracking_uri()
    client = _client(uri)
    exp_id = _experiment_id(client, robot, uri)
    run_id = client.create_run(exp_id, tags=_run_tags(robot, family, {"ikpipe.kind": "sweep", **(tags or {})}),
                               run_name=f"{robot}-{family}-sweep").info.run_id
    try:
        _log_params(client, run_id, settings)
        yield SweepRun(client, run_id, {"run_id": run_id, "experiment_id": exp_id, "experiment": robot,
                                        "family": family, "robot": robot})
        client.set_terminated(run_id, status="FINISHED")
    except BaseException as exc:
        _end_run(client, run_id, exc)
        raise


@contextmanager
def start_trial_run(uri: str, parent: dict, name: str, params: dict) -> Iterator[ModelRun]:
    """Create a sweep trial's run, a child (tag ``mlflow.parentRunId``) of the sweep run ``parent``
    (:attr:`SweepRun.record`) in the store ``uri`` (given: a Ray worker's folder and environment are
    not the driver's), log ``params`` and yield it. It ends FINISHED, or KILLED / FAILED with the
    reason (tag ``ikpipe.ended``) when the block raises."""
    client = _client(uri)
    tags = {"mlflow.parentRunId": parent["run_id"], "ikpipe.kind": "sweep-trial", "robot": parent["robot"],
            "family": parent["family"], "ikpipe.pid": str(os.getpid()), "ikpipe.host": host_name()}
    run_id = client.create_run(parent["experiment_id"], tags=tags, run_name=name).info.run_id
    try:
        _log_params(client, run_id, params)
        yield ModelRun(client, run_id)
        client.set_terminated(run_id, status="FINISHED")
    except BaseException as exc:
        _end_run(client, run_id, exc)
        raise


def close_trial_runs(uri: str, parent_id: str, outcomes: dict[str, tuple[str, str]],
                     lost: tuple[str, str] = ("FAILED", "its trial ended without a result (worker lost)")) -> list[str]:
    """End the child runs of sweep run ``parent_id`` left RUNNING: a trial stopped early by the
    scheduler (its worker stopped inside the fit), lost with its worker, or stopped by an interrupt of
    the sweep. ``outcomes`` maps a run id to (status, reason) as the sweep saw the trial; a run not in
    it ends with ``lost`` (status, reason). Returns the run ids ended here."""
    client = _client(uri)
    run = client.get_run(parent_id)
    found = client.search_runs([run.info.experiment_id], max_results=10_000, filter_string=(
        f"tags.mlflow.parentRunId = '{parent_id}' and attributes.status = 'RUNNING'"))
    for child in found:
        status, reason = outcomes.get(child.info.run_id, lost)
        client.set_tag(child.info.run_id, "ikpipe.ended", reason or status.lower())
        client.set_terminated(child.info.run_id, status=status)
    return [child.info.run_id for child in found]
