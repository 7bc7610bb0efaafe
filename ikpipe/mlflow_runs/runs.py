"""Runs of a robot's experiment: one per robot × family (train creates it, eval and export resume it from
``OUT/mlflow_run.json``), the DLS reference's and the report's; what each shows (headline metrics,
description, artifacts, the MLflow Model as a pyfunc logged from code) and how each ends (FINISHED,
FAILED, KILLED; a dead process's RUNNING runs marked FAILED)."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .. import REFERENCE, __version__, interrupts
from ..errors import IkpipeError
from ..fileio import host_name, load_json_bounded, process_alive, write_json_atomic
from ..interrupts import raise_if_interrupted
from .store import (RunUnavailable, check_driver, check_form, check_reachable, check_writable_folder,
                    full_disk_refused, git_commit, in_scratch, mlflow_environment, scratch_folder, sqlite_path,
                    store_client, tracking_uri)
from .experiments import RUNS_VIEW, YARDSTICK_TAG, robot_experiment, runs_view, saved_view
from .logged_models import PYFUNC_CODE, model_metadata, model_name, model_params, signature
from .summaries import (eval_note, eval_summary, is_number, registered_description, train_note, train_summary,
                        trajectory_names)


RUN_FILE = "mlflow_run.json"


MAX_PARAM_CHARS = 6000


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
        self._experiment_id = self.record.get("experiment_id")

    @property
    def experiment_id(self) -> str:
        """The id of the run's experiment (asked of the store once)."""
        if self._experiment_id is None:
            self._experiment_id = self.client.get_run(self.run_id).info.experiment_id
        return self._experiment_id

    def save_id(self, folder) -> Path:
        """Write ``folder/mlflow_run.json`` (give the folder that holds ``model/``); returns its path."""
        path = Path(folder) / RUN_FILE
        write_json_atomic(path, self.record)
        return path

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        """Log finite numeric ``metrics`` (others skipped) at ``step``."""
        from mlflow.entities import Metric

        stamp = int(time.time() * 1000)
        batch = [Metric(k, float(v), stamp, step or 0) for k, v in metrics.items() if is_number(v)]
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
                 note_extra: str = "", *, reference: bool = False) -> None:
        """Log an evaluation's headline metrics (:func:`eval_summary`) to the run and to each MLflow Model
        logged in it (so the Models tab ranks them too), its files under ``eval/`` and a description
        of its result (followed by ``note_extra``); ``reference``: the evaluation is the exact DLS
        reference's own, the yardstick (ratios 1)."""
        summary = eval_summary(metrics, length_unit, dls=reference)
        self.log_metrics(summary)
        self.link_metrics(summary, self.logged_model_ids())
        self.log_artifacts(artifacts, "eval")
        self.log_key_plots(artifacts)
        self.describe(eval_note(robot, family, metrics, length_unit, reference=reference) + note_extra)
        self.client.set_experiment_tag(self.experiment_id, f"mlflow.sharedViewState.{RUNS_VIEW}",
                                       json.dumps(saved_view(runs_view(length_unit, trajectory_names(metrics)))))

    def logged_model_ids(self) -> list[str]:
        """The ids of the MLflow Models logged in this run (the pyfunc, and the ONNX one after export)."""
        found = self.client.search_logged_models([self.experiment_id], filter_string=f"source_run_id = '{self.run_id}'")
        return [model.model_id for model in found]

    def link_metrics(self, metrics: dict, model_ids: Iterable[str]) -> None:
        """Attach the finite numeric ``metrics`` to each logged model of ``model_ids`` (MLflow's model
        metrics, shown on the Models tab and the model's page), step 0."""
        from mlflow.entities import Metric

        stamp = int(time.time() * 1000)
        batch = [Metric(k, float(v), stamp, 0, model_id=model_id, run_id=self.run_id)
                 for model_id in model_ids for k, v in metrics.items() if is_number(v)]
        for lo in range(0, len(batch), 1000):   # MLflow's limit per batch
            self.client.log_batch(self.run_id, metrics=batch[lo:lo + 1000])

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
        """Log the ikpipe model folder ``model_dir`` as this run's MLflow Model ``<robot>-<family>`` (a
        pyfunc, see :func:`pyfunc_model`; loadable as ``runs:/<run id>/<robot>-<family>`` or by its
        ``models:/<model id>`` URI) and, with ``register``, register it as a new version of the
        registered model of that name. Returns the logged model's URI.

        ``robot`` is the training :class:`~ikpipe.kinematics.Robot`, ``region`` the model's working
        region (:class:`~ikpipe.region.Region`, or None), ``example_q (n, dof)`` float64 the input
        example. The signature is q (N, dof) float64 → J† (N, dof·task_dim) float64, each row J†(q)
        flattened row-major (``row.reshape(dof, task_dim)`` gives the matrix), exactly what
        ``Model.predict`` returns; the metadata holds the robot name, its kinematics hash and length
        unit, the family, the working region (JSON form) and that layout, and the model's parameters
        (shown on its page) say the same in words (:func:`model_params`). The pip requirements are
        given (this ikpipe version and MLflow), so nothing is inferred: the model needs the ikpipe
        package installed where it is loaded, as its code lives there (``pyfunc_model``). MLflow links
        the run's metrics so far (the training's) to the model; :meth:`log_eval` adds the evaluation's.
        """
        import mlflow.pyfunc
        from mlflow.models import Model

        params = model_params(robot, family, region, np.float64)
        with self._logging_environment():
            # Model.log, not mlflow.pyfunc.log_model: it takes the run id, so no fluent run is started
            # (whose end would mark the run FINISHED before the stage is done)
            info = Model.log(None, mlflow.pyfunc, name=model_name(robot.name, family), run_id=self.run_id,
                             python_model=str(PYFUNC_CODE), artifacts={"model": str(model_dir)},
                             signature=signature(robot, np.float64),
                             input_example=np.asarray(example_q, dtype=np.float64),
                             metadata=model_metadata(robot, family, region),
                             params=params, model_type=f"ikpipe {family}",
                             pip_requirements=[f"ikpipe=={__version__}", f"mlflow=={mlflow.__version__}"],
                             registered_model_name=register)
        if register is not None:
            self.client.update_registered_model(register, description=registered_description(
                robot.name, robot.kinematics_hash, params["region"],
                f"The latest version is the {family} model of ikpipe train, not evaluated yet{self.training_note()}; "
                "ikpipe promote gives the best evaluated model an alias"))
        return info.model_uri

    def log_onnx_model(self, onnx_path, robot, family: str, region, dtype: str) -> str:
        """Log the exported ONNX graph ``onnx_path`` (input ``q`` (N, dof), output ``pinv`` (N, dof·task), in
        ``dtype`` float32 or float64) as this run's MLflow Model ``<robot>-<family>-onnx``, MLflow's onnx
        flavor (its pyfunc runs onnxruntime; nothing of ikpipe is needed to load it), with
        :meth:`log_model`'s signature layout, metadata and parameters; MLflow links the run's metrics so
        far to it (training's, and the evaluation's when it ran first). Returns its URI."""
        import mlflow.onnx
        import onnx
        from mlflow.models import Model

        with self._logging_environment():
            info = Model.log(None, mlflow.onnx, name=f"{model_name(robot.name, family)}-onnx", run_id=self.run_id,
                             onnx_model=onnx.load(str(onnx_path)), signature=signature(robot, np.dtype(dtype)),
                             metadata={**model_metadata(robot, family, region), "exported_from": "ikpipe export"},
                             params=model_params(robot, family, region, np.dtype(dtype)),
                             model_type=f"ikpipe {family} (ONNX)",
                             pip_requirements=[f"onnx=={onnx.__version__}", "onnxruntime",
                                               f"mlflow=={mlflow.__version__}"])
        return info.model_uri

    @contextmanager
    def _logging_environment(self) -> Iterator[None]:
        """The environment under which MLflow's Model.log writes into this run's store and experiment; a
        full disk of the store met there is an IkpipeError and the temporary files go to this process's
        scratch folder (as for every call of the client; TMPDIR too, for any process MLflow starts)."""
        with full_disk_refused(self.client.uri), in_scratch(), mlflow_environment({
                "MLFLOW_TRACKING_URI": self.client.uri, "MLFLOW_EXPERIMENT_ID": self.experiment_id,
                "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false", "TMPDIR": str(scratch_folder())}):
            yield


def run_tags(robot: str, family: str, tags: dict | None = None) -> dict[str, str]:
    """The tags of an ikpipe run of ``robot`` × ``family``: what a user filters runs by (git commit,
    robot, family, then ``tags`` such as the kinematics hash and the region, values as strings).
    What the process was goes to the run's :data:`PROCESS_FILE` (:func:`log_process`)."""
    return {"git_commit": git_commit(), "robot": robot, "family": family,
            **{k: str(v) for k, v in (tags or {}).items()}}


def robot_tags(robot, region) -> dict[str, str]:
    """The tags that tell which arm and working region a run is of: the robot file's kinematics hash and
    the first 12 hex digits of the SHA-256 of the region's JSON form ("none": the whole joint box)."""
    form = None if region is None else json.dumps(region.to_dict(), sort_keys=True)
    return {"kinematics_hash": robot.kinematics_hash,
            "region": "none" if form is None else hashlib.sha256(form.encode()).hexdigest()[:12]}


PROCESS_FILE = "ikpipe/process.json"
"""The artifact of each run that says which process made it: ikpipe and Python versions, pid and host
(what :func:`_fail_orphans` reads to find a run whose process is gone) and the inputs' paths and hashes."""


def log_process(client, run_id: str, details: dict | None = None) -> None:
    """Write this process's :data:`PROCESS_FILE` record, with ``details`` (e.g. the dataset and its
    hash), to ``run_id``."""
    record = {"ikpipe_version": __version__, "python": platform.python_version(), "pid": os.getpid(),
              "host": host_name(), **(details or {})}
    client.log_text(run_id, json.dumps(record, indent=1, sort_keys=True, default=str), PROCESS_FILE)


def read_process(client, run_id: str) -> dict:
    """The :data:`PROCESS_FILE` record of ``run_id`` ({} when it has none or it cannot be read)."""
    with tempfile.TemporaryDirectory(dir=scratch_folder()) as tmp:
        try:
            path = client.download_artifacts(run_id, PROCESS_FILE, tmp)
            record = json.loads(Path(path).read_text(encoding="utf-8"))
        except Exception:   # no record (a run of another tool), or one cut short: not ikpipe's to judge
            return {}
    return record if isinstance(record, dict) else {}


@contextmanager
def start_model_run(robot: str, family: str, params: dict, tags: dict | None = None,
                    details: dict | None = None) -> Iterator[ModelRun]:
    """Create the run for ``robot`` × ``family`` in experiment ``robot`` and yield a :class:`ModelRun`.

    Logs ``params`` (flattened), the tags of :func:`run_tags` (with ``tags``, e.g. the kinematics
    hash and the region) and the process record (:func:`log_process`, with ``details``, e.g. the
    dataset and its hash). The run ends FINISHED, KILLED on an interrupt, FAILED on a bug. Validate the
    user's input *before* entering where possible; bad input found only during the fit (an
    IkpipeError, e.g. a rule grid too large for the inputs the data gives) deletes the run, so
    bad input never leaves a run behind.
    """
    uri = tracking_uri()
    client = store_client(uri)
    exp_id = robot_experiment(client, robot, uri)
    _fail_orphans(client, exp_id, robot, family)
    run_id = client.create_run(exp_id, tags=run_tags(robot, family, tags), run_name=f"{robot}-{family}").info.run_id
    try:
        log_process(client, run_id, details)
        log_params(client, run_id, params)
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
    records = {r.info.run_id: read_process(client, r.info.run_id) for r in found}
    orphans = [run_id for run_id, record in records.items()
               if record.get("host") == host_name() and isinstance(record.get("pid"), int)
               and not process_alive(record["pid"])]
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
    check_form(uri)
    check_driver(uri)
    database = sqlite_path(uri)
    if database is not None and not database.is_file():
        raise RunUnavailable(f"the MLflow store {uri} holding run {run_id} of {model_dir} does not exist; "
                             "set MLFLOW_TRACKING_URI to the store the model was trained with")
    try:
        check_reachable(uri)
        if database is not None:   # the run is logged to: SQLite writes beside the database
            check_writable_folder(database.parent, uri)
    except IkpipeError as exc:
        raise RunUnavailable(str(exc)) from exc
    client = store_client(uri)
    try:
        client.get_run(run_id)
    except Exception as exc:  # mlflow raises MlflowException (or a REST error) for unknown runs
        raise RunUnavailable(f"MLflow run {run_id} of {model_dir} is not in {uri} ({exc}); "
                             "set MLFLOW_TRACKING_URI to the store the model was trained with") from exc
    return ModelRun(client, run_id)


def log_dls_reference(robot: str, metrics: dict, length_unit: str, artifacts: list, tags: dict | None = None,
                      details: dict | None = None, note_extra: str = "") -> str:
    """Log the exact-DLS reference evaluation of ``robot`` (its ``metrics``, lengths in ``length_unit``)
    to its one run (experiment ``robot``, tag family=dls and :data:`YARDSTICK_TAG`), creating it on
    first use, as :meth:`ModelRun.log_eval` does, with ``tags`` (e.g. kinematics hash, region) and the
    process record with ``details`` (e.g. λ and the dataset); returns the run id."""
    client, run_id = _robot_run(robot, REFERENCE)
    for key, value in {**(tags or {}), YARDSTICK_TAG: "true"}.items():
        client.set_tag(run_id, key, str(value))
    log_process(client, run_id, details)
    ModelRun(client, run_id).log_eval(robot, REFERENCE, metrics, length_unit, artifacts, note_extra, reference=True)
    return run_id


def _robot_run(robot: str, family: str) -> tuple:
    """The client and the one run of ``robot`` tagged ``family`` (the DLS reference, the report): the
    latest such run of experiment ``robot``, created FINISHED on first use."""
    uri = tracking_uri()
    client = store_client(uri)
    exp_id = robot_experiment(client, robot, uri)
    found = client.search_runs([exp_id], filter_string=f"tags.family = '{family}'", max_results=1,
                               order_by=["attributes.start_time DESC"])
    if found:
        return client, found[0].info.run_id
    run_id = client.create_run(exp_id, run_name=f"{robot}-{family}", tags=run_tags(robot, family)).info.run_id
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


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` ends a run by an interrupt: Ctrl-C, a signal's exception, or an error raised
    after a signal (by a cleanup it cut short)."""
    return isinstance(exc, (KeyboardInterrupt, SystemExit)) or interrupts.received() is not None


def end_run(client, run_id: str, exc: BaseException) -> None:
    """End ``run_id`` after ``exc``: KILLED on an interrupt, else FAILED with the reason as a tag."""
    status = "KILLED" if _interrupted(exc) else "FAILED"
    try:
        client.set_tag(run_id, "ikpipe.ended", " ".join(f"{type(exc).__name__}: {exc}".split())[:500])
        client.set_terminated(run_id, status=status)
    except Exception:  # the store went away: the run's own error matters more
        pass


def log_params(client, run_id: str, params: dict) -> None:
    """Log ``params`` (flattened) to ``run_id``, at most 100 per batch (MLflow's limit)."""
    from mlflow.entities import Param

    items = [Param(k, v) for k, v in sorted(flatten_params(params).items())]
    for lo in range(0, len(items), 100):
        client.log_batch(run_id, params=items[lo:lo + 100])
