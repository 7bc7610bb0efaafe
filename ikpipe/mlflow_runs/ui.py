"""MLflow's web UI over a study's store: the ``mlflow server`` that serves it and the links that open
each robot's runs table ranked best first, in the model-training workflow."""

from __future__ import annotations

import sys
import urllib.parse

from .experiments import RUNS_VIEW
from .store import ARTIFACTS_FOLDER, sqlite_path, store_client

WORKFLOW = "machine_learning"
"""The workflow every link asks for. MLflow 3's UI (3.18) picks GenAI or model-training pages from the
browser's local storage (``mlflow.workflowType``, GenAI until the user switches) unless a link's
``workflowType`` parameter says otherwise; it does not read the experiment's ``mlflow.experimentKind``
tag for it (``useExperimentKind``: ``shouldEnableWorkflowBasedNavigation()`` is always true), and a
server cannot set the browser's choice. So each link carries the parameter."""


def server_command(uri: str, host: str, port: int) -> list[str]:
    """``mlflow server`` over the SQLite store ``uri`` and its artifacts (``<database folder>/mlartifacts``,
    served through the server as the study logged them), on ``host:port`` with one worker, serving
    ikpipe's app (:mod:`.ui_app`: MLflow's server whose UI opens on the ranked runs tables)."""
    database = sqlite_path(uri)
    return [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", uri, "--artifacts-destination",
            str(database.parent / ARTIFACTS_FOLDER), "--host", host, "--port", str(port), "--workers", "1", "--app-name", "ikpipe"]


def runs_table_links(base: str, uri: str) -> dict[str, str]:
    """Each experiment of the store ``uri`` that holds ikpipe's runs view (one per evaluated robot) →
    the URL under the UI at ``base`` of its runs table: sorted by the headline metric, best first, with
    the headline columns (:func:`.experiments.runs_view`), in the model-training workflow."""
    client = store_client(uri)
    query = urllib.parse.urlencode({"workflowType": WORKFLOW, "viewStateShareKey": RUNS_VIEW})
    return {exp.name: f"{base}/#/experiments/{exp.experiment_id}/runs?{query}"
            for exp in sorted(client.search_experiments(), key=lambda e: e.name)
            if f"mlflow.sharedViewState.{RUNS_VIEW}" in exp.tags}


def experiments_link(base: str) -> str:
    """The experiment list of the UI at ``base``, in the model-training workflow."""
    return f"{base}/#/experiments?{urllib.parse.urlencode({'workflowType': WORKFLOW})}"
