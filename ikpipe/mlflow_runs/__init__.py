"""MLflow runs: one experiment per robot, one run per robot × family.

The only package that imports mlflow, and only the stages (:mod:`ikpipe.stages`) use it: the store
(:mod:`.store`), experiments (:mod:`.experiments`), runs (:mod:`.runs`), what a logged model is
(:mod:`.logged_models`), the registry (:mod:`.registry`), sweep runs (:mod:`.sweeps`), the UI (:mod:`.ui`,
:mod:`.ui_app`) and what a
run shows (:mod:`.summaries`, no MLflow). The names below are its interface.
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
so the project can be copied or moved (:mod:`.store`).
Experiments are tagged for MLflow's model-training view (:data:`EXPERIMENT_KIND`).

Every stage that logs calls :func:`check_store` (or :func:`find_model_run`) before any work, so a
malformed ``MLFLOW_TRACKING_URI`` or an unreachable server is reported in seconds. A run ends
FINISHED, FAILED on an error, KILLED on an interrupt (Ctrl-C, SIGTERM, SIGHUP); a run left
RUNNING by a process that was killed outright is marked FAILED by the next run of the same robot
and family on the same host. MLflow's temporary files live in a folder of this process
(:func:`.store.scratch_folder`), so that one a killed process left is found and removed by the next.
"""

from .registry import check_model_name, check_registered_robot, promote
from .logged_models import model_name, pyfunc_model
from .runs import (MAX_PARAM_CHARS, PROCESS_FILE, RUN_FILE, YARDSTICK_TAG, ModelRun, find_model_run, flatten_params,
                   log_dls_reference, log_report, read_run_id, robot_tags, start_model_run)
from .store import RunUnavailable, check_store, serve_artifacts_locally, tracking_uri
from .summaries import export_summary, fit_curve, train_summary
from .sweeps import close_trial_runs, start_sweep_run, start_trial_run
from .ui import experiments_link, runs_table_links, server_command

__all__ = ["MAX_PARAM_CHARS", "PROCESS_FILE", "RUN_FILE", "YARDSTICK_TAG", "ModelRun", "RunUnavailable", "check_model_name", "check_registered_robot",
           "check_store", "close_trial_runs", "experiments_link", "export_summary", "find_model_run", "fit_curve", "flatten_params",
           "log_dls_reference", "log_report", "model_name", "promote", "pyfunc_model", "read_run_id", "robot_tags",
           "runs_table_links", "serve_artifacts_locally",
           "server_command", "start_model_run", "start_sweep_run", "start_trial_run", "tracking_uri", "train_summary"]
