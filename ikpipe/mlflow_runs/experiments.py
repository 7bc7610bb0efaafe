"""A robot's experiment: created with its kind and description (MLflow's empty ``Default`` experiment of
an SQLite store dropped), and the runs-table view it keeps, sorted by the headline metric."""

from __future__ import annotations

import json
import time

from .store import sqlite_path
from .summaries import headline_metric, unit_suffix


YARDSTICK_TAG = "yardstick"
"""The tag that marks the exact DLS reference's run (value "true"): the yardstick every ratio is to."""


EXPERIMENT_KIND = "custom_model_development"
"""The ``mlflow.experimentKind`` tag of ikpipe's experiments: a model-training experiment (runs table,
charts, logged models), not a GenAI one. MLflow 3.18's UI does not choose its pages by it (the
browser's choice or a link's ``workflowType`` does: :mod:`.ui`); MLflow's API and other clients read it."""


def robot_experiment(client, name: str, uri: str) -> str:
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
    location = f"mlflow-artifacts:/{name}" if sqlite_path(uri) is not None else None
    if location is not None:
        _drop_default_experiment(client)
    note = (f"Learned inverse kinematics of {name}: one run per model family (ikpipe train, eval, export) and "
            "one for the exact DLS reference (family dls, tag yardstick). Sort the runs by the suite's open-loop p95 position "
            "error, suite_open_pos_err_max_p95 in the robot's length unit (e.g. _m, _inch), as the saved view "
            "ikpipe does; each run's description holds its result.")   # no <...>: the UI renders it as markup
    return client.create_experiment(name, artifact_location=location, tags={
        "mlflow.experimentKind": EXPERIMENT_KIND, "mlflow.note.content": note})


def _drop_default_experiment(client) -> None:
    """Delete MLflow's ``Default`` experiment (id 0) of an SQLite store ikpipe made, while it holds no
    runs: ikpipe never logs to it, and its artifact location names the folder the store was first
    opened from. A deleted experiment stays deleted (the store recreates it only when missing)."""
    from mlflow.entities import ViewType

    default = client.get_experiment("0")
    if default.lifecycle_stage == "active" and not client.search_runs(["0"], max_results=1,
                                                                      run_view_type=ViewType.ALL):
        client.delete_experiment("0")


RUNS_VIEW = "ikpipe"
"""The key of the runs-table view ikpipe keeps in each experiment: the MLflow UI opens it at
``#/experiments/<id>/runs?viewStateShareKey=ikpipe&workflowType=machine_learning`` (MLflow's shared
views, an experiment tag; :func:`.ui.runs_table_links`)."""


def saved_view(state: dict, name: str = "ikpipe: best first (suite p95)") -> dict:
    """``state`` (:func:`runs_view`) as the UI's Views menu lists a saved view: its name, creation
    and update times (ms) and the state as a JSON string (the bare state opens by URL only)."""
    stamp = int(time.time() * 1000)
    return {"name": name, "createdAt": stamp, "updatedAt": stamp, "state": json.dumps(state)}


def runs_view(length_unit: str, trajectories: list[str]) -> dict:
    """The runs-table view of an experiment whose robot measures lengths in ``length_unit``: sorted by
    :func:`headline_metric` (best first) with the headline metrics as columns: the suite's p95 open and
    closed loop and their ratios to the DLS, the largest open and closed-loop error on each of the
    named ``trajectories``, µs per step and the test error, after the logged models and the tag that
    marks the DLS's run (:data:`YARDSTICK_TAG`). In the form of MLflow's shared view state
    (search facets and UI state in one JSON object; columns named ``metrics.`<name>```)."""
    unit = unit_suffix(length_unit)
    names = [headline_metric(length_unit), "suite_open_pos_err_max_p95_ratio_to_dls",
             f"suite_closed_pos_err_max_p95_{unit}", "suite_closed_pos_err_max_p95_ratio_to_dls",
             *(f"{name}_{loop}_pos_err_max_{unit}" for name in trajectories for loop in ("open", "closed")),
             "step_time_us", "step_time_ratio_to_dls", "test_mse_label_units"]
    columns = ["attributes.`Models`", f"tags.`{YARDSTICK_TAG}`", *(f"metrics.`{name}`" for name in names)]
    return {"orderByKey": f"metrics.`{names[0]}`", "orderByAsc": True, "selectedColumns": columns,
            "columnOrder": columns,   # wide enough (pixels) for each metric's name in full
            "columnWidths": {f"metrics.`{name}`": 6 * len(name) + 40 for name in names}}
