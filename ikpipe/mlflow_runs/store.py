"""The tracking store: its URI (``MLFLOW_TRACKING_URI`` or the embedded SQLite ``sqlite:///<cwd>/mlflow.db``),
checks that refuse a malformed URI or an unreachable server in seconds, a full disk reported as one
line, MLflow's temporary files in a folder of this process, and an SQLite store's artifacts served from
``<database folder>/mlartifacts`` without a server (so a project can be copied or moved)."""

from __future__ import annotations

import atexit
import functools
import importlib
import logging
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlparse

from .. import interrupts
from ..errors import IkpipeError
from ..fileio import lack_of_space, owned_folder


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
    database = sqlite_path(uri)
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


def check_form(uri: str) -> None:
    """IkpipeError unless ``uri`` has the form of a store ikpipe accepts (:data:`SCHEMES`)."""
    scheme = _scheme(uri)
    if scheme not in SCHEMES or (scheme in ("http", "https") and not urlparse(uri).hostname) or \
            (scheme == "sqlite" and not uri.startswith("sqlite:///")):
        raise IkpipeError(f"MLFLOW_TRACKING_URI={uri!r} is not a tracking store ikpipe can use; give {ACCEPTED}")


DRIVER_PACKAGES = {"psycopg": "psycopg[binary]", "psycopg2": "psycopg2-binary", "pg8000": "pg8000",
                   "MySQLdb": "mysqlclient", "pymysql": "PyMySQL", "mysql": "mysql-connector-python",
                   "pyodbc": "pyodbc", "pymssql": "pymssql", "databricks": "databricks-sdk"}
"""The pip package of each driver module a tracking store may need (others: the module's own name)."""


def check_driver(uri: str) -> None:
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
def mlflow_environment(names: dict[str, str]):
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
    return mlflow_environment({"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0",
                         "MLFLOW_HTTP_REQUEST_TIMEOUT": str(PREFLIGHT_TIMEOUT_S)})


def check_reachable(uri: str) -> None:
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
            store_client(uri).search_experiments(max_results=1)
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


def check_writable_folder(folder: Path, uri: str) -> None:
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
    check_form(uri)
    check_driver(uri)
    database = sqlite_path(uri)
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
        check_writable_folder(database.parent, uri)
    check_reachable(uri)
    return uri


def sqlite_path(uri: str) -> Path | None:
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
    database = sqlite_path(uri)
    return f"{database.parent} (MLFLOW_TRACKING_URI {uri})" if database is not None else f"{uri} (MLFLOW_TRACKING_URI)"


def _outside_store(exc: BaseException, uri: str) -> Path | None:
    """The folder of the file whose write failed for lack of space in ``exc`` when it is no part of the
    store ``uri`` (MLflow's temporary files, :func:`in_scratch`), else None."""
    failed = next((e.filename for e in _chain(exc) if isinstance(e, OSError) and e.filename), None)
    database = sqlite_path(uri)
    if failed is None or not lack_of_space(exc):
        return None
    folder = Path(os.fsdecode(failed)).absolute().parent
    return None if database is not None and database.absolute().parent in (folder, *folder.parents) else folder


@contextmanager
def full_disk_refused(uri: str) -> Iterator[None]:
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
"""The name of this process's folder for MLflow's temporary files (:func:`in_scratch`)."""


_scratch: dict[int, tuple[Path, Path]] = {}
"""pid → (the system's temporary folder, this process's scratch folder in it)."""


def scratch_folder() -> Path:
    """This process's folder for MLflow's temporary files,
    ``<system temporary folder>/.mlflow.ikpipe-<pid>@<host>.<random>`` (created on first use, removed when the process ends). Those a killed process left (kill -9: MLflow's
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
def in_scratch() -> Iterator[None]:
    """MLflow's temporary files and folders made in the block (Python's ``tempfile``) go to this process's
    scratch folder (:func:`scratch_folder`), never left behind in the system's temporary folder."""
    saved = tempfile.tempdir
    tempfile.tempdir = str(scratch_folder())
    try:
        yield
    finally:
        tempfile.tempdir = saved


class _QuietFullDisk(logging.Filter):
    """Drops MLflow's traceback of a full SQLite database: ikpipe reports it as one line (:func:`full_disk_refused`)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return STORE_FULL not in record.getMessage()


_QUIET_FULL_DISK = _QuietFullDisk()


HTTP_LIMITS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_TIMEOUT": "30"}
"""The bounds of MLflow's requests to a tracking server unless the user sets them: MLflow's own
defaults (7 retries with doubling waits, 120 s each) keep a server that went away silent for many
minutes; these give up within about two minutes."""


class _Client:
    """An ``MlflowClient`` of the store ``uri`` whose every call raises a full disk of the store as an
    IkpipeError (:func:`full_disk_refused`) and keeps its temporary files in this process's scratch
    folder (:func:`in_scratch`); everything else is the client's."""

    def __init__(self, uri: str):
        from mlflow.tracking import MlflowClient

        self.uri = uri
        with full_disk_refused(uri), in_scratch():
            self._client = MlflowClient(tracking_uri=uri)

    def __getattr__(self, name: str):
        value = getattr(self._client, name)
        if not callable(value):
            return value

        @functools.wraps(value)
        def call(*args, **kwargs):
            with full_disk_refused(self.uri), in_scratch():
                return value(*args, **kwargs)
        return call


def store_client(uri: str | None = None) -> _Client:
    """A client of the store ``uri`` (default: :func:`tracking_uri`). A new SQLite store gets its
    tables here, with the signals held: MLflow's migrations stopped half-way leave a store no
    command can open."""
    serve_artifacts_locally()
    logging.getLogger("mlflow.store.db.utils").addFilter(_QUIET_FULL_DISK)   # added once: a set of filters
    for name, value in HTTP_LIMITS.items():
        os.environ.setdefault(name, value)
    uri = uri or tracking_uri()
    database = sqlite_path(uri)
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

    database = sqlite_path(tracking_uri or get_tracking_uri())
    if database is None:
        return MlflowArtifactsRepository(artifact_uri, tracking_uri=tracking_uri, registry_uri=registry_uri)
    # absolute: a relative sqlite:/// path is relative to the working folder (SQLAlchemy's reading)
    folder = database.absolute().parent / ARTIFACTS_FOLDER / urlparse(artifact_uri).path.lstrip("/")
    return LocalArtifactRepository(folder.as_uri(), tracking_uri=tracking_uri, registry_uri=registry_uri)


def serve_artifacts_locally() -> None:
    """Let this process read and write ``mlflow-artifacts:`` locations without a server when the store is
    SQLite (:func:`_local_artifact_repository` below); MLflow alone refuses them outside an http(s) tracking URI.
    Every store function here calls it; other code reading an SQLite store's artifacts (e.g.
    ``mlflow.pyfunc.load_model("runs:/<run id>/<robot>-<family>")``) calls it first."""
    from mlflow.store.artifact.artifact_repository_registry import _artifact_repository_registry

    _artifact_repository_registry.register("mlflow-artifacts", _local_artifact_repository)
