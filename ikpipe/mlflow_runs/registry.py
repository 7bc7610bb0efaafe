"""The model registry: the best model of a robot registered and given an alias (``ikpipe promote``),
refusing a registered model of another robot file."""

from __future__ import annotations

from .. import REFERENCE
from ..errors import IkpipeError
from .logged_models import model_name
from .store import check_store, full_disk_refused, in_scratch, mlflow_environment, sqlite_path, store_client
from .summaries import headline_figures, headline_metric, registered_description


def check_model_name(name: str) -> None:
    """IkpipeError unless ``name`` can name a registered model (not empty, no "/" or ":", MLflow's rule)."""
    if not name.strip() or "/" in name or ":" in name:
        raise IkpipeError(f"--register {name!r} cannot name a registered model: give a name without '/' or ':', "
                          "e.g. planar3r-mlp")


def check_registered_robot(name: str, robot: str, kinematics_hash: str, option: str, client=None) -> list:
    """The versions of the registered model ``name`` (none if it does not exist); IkpipeError if one
    is a model of another robot file than ``kinematics_hash``'s, since ``models:/<name>@<alias>``
    must fit the arm that loads it. ``option`` is the command's option that names the model."""
    if client is None:
        client = store_client(check_store())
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
    finished run of experiment ``robot`` (not the DLS) with a logged MLflow Model ``<robot>-<family>``
    made for the robot of ``kinematics_hash`` (its metadata's; a model of another robot file of the
    same name is no candidate) and the smallest :func:`headline_metric`. That logged model (its
    ``models:/<model id>`` URI) is registered as a new version of ``name`` unless a version already
    comes from that run; ``models:/<name>@<alias>`` then loads it, and the registered model's
    description says what it is (:func:`registered_description`).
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
    database = sqlite_path(uri)
    if database is not None and not database.is_file():   # never created here
        raise IkpipeError(f"no evaluated model of {robot}: the MLflow store {uri} does not exist; run "
                          "`ikpipe train` and `ikpipe eval` first (or set MLFLOW_TRACKING_URI to their store)")
    client = store_client(uri)
    metric = headline_metric(length_unit)
    exp = client.get_experiment_by_name(robot)
    runs = [] if exp is None else client.search_runs(
        [exp.experiment_id], filter_string=f"attributes.status = 'FINISHED' and tags.family != '{REFERENCE}' "
                                           f"and metrics.{metric} >= 0", order_by=[f"metrics.{metric} ASC"])
    # each run's pyfunc model (its ONNX export is a second logged model of the run)
    runs = [(r, logged[0]) for r in runs if (logged := client.search_logged_models(
        [exp.experiment_id], max_results=1, filter_string=f"source_run_id = '{r.info.run_id}' and "
                                                          f"name = '{model_name(robot, r.data.tags.get('family'))}'"))]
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
    with full_disk_refused(uri), in_scratch(), mlflow_environment({"MLFLOW_TRACKING_URI": uri}):
        # the logged model's own URI: a runs:/ URI is resolved to it with a warning
        version = versions[0].version if versions else mlflow.register_model(logged.model_uri, name).version
    client.set_registered_model_alias(name, alias, version)
    client.update_registered_model(name, description=registered_description(
        robot, kinematics_hash, logged.params.get("region", "not recorded"),
        f"@{alias} is version {version}, the {best.data.tags.get('family')} model: "
        + headline_figures(best.data.metrics, length_unit)))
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
