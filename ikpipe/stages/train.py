"""``ikpipe train``: hyper-parameters from params.yaml (and ``--set``), the dataset checked against
the robot, the model fitted, the run tracked in MLflow.

Writes, all at once when training succeeded, under ``OUT``: ``model/`` (``model.json`` +
``arrays.npz``; what DVC caches, the same bytes for the same inputs), ``train_metrics.json``
(errors, epochs, wall times) and ``mlflow_run.json`` (the run id eval and export resume).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from .. import mlflow_runs
from ..dataset import dataset_region, read_attrs
from ..fileio import file_sha256, staged_outputs, write_json_atomic
from ..kinematics import Robot
from ..models import get_family
from ..fitting import check_fit_memory, check_train_size, split_arrays, split_metrics
from ..params import read_params, train_hyper
from . import to_stderr
from .inputs import check_made_for


OUTPUT_MARKS = {"model": "model", "train_metrics.json": "train metrics", mlflow_runs.RUN_FILE: "run record"}
"""What train replaces under ``OUT`` and the kind of each (:data:`ikpipe.fileio.MARKS`)."""


def run(robot: Robot, family: str, data: Path, out: Path, *, params_path: Path | None = None,
        overrides: dict | None = None, callback: Callable[[int, dict], None] | None = None,
        register: str | None = None) -> dict:
    """Train ``family`` for ``robot`` with the hyper-parameters of ``params_path`` (None: ./params.yaml
    if it exists) and ``overrides``; see :func:`train_and_save`."""
    hyper = train_hyper(read_params(params_path), family, robot.name, overrides or {})
    return train_and_save(robot, family, data, out, hyper, callback=callback, register=register)


def _note_empty_splits(model, xy: dict, data: Path, progress: Callable[[str], None]) -> None:
    """One line each for an empty val split (no early stopping; a spread search, which scores spreads
    on that split, is turned off and the given spread used) and an empty test split (no test metrics)."""
    if len(xy["val"][0]) == 0:
        turned_off = model.without_validation()
        note = f", {turned_off}" if turned_off else ""
        progress(f"dataset {data} has an empty val split: no early stopping{note}; sample with a val "
                 "fraction > 0 for them")
    if len(xy["test"][0]) == 0:
        progress(f"dataset {data} has an empty test split: no test metrics")


def _train_metrics(model, xy: dict, family: str, robot: Robot, wall: float, digest: str) -> dict:
    """train_metrics.json of a fitted model: the split metrics, the fit's epochs and stop reasons,
    each group's figures, the input and invariant joints (1-based), the wall time."""
    metrics = split_metrics(model, xy)
    infos = model.fit_info_
    reasons = sorted({str(i.get("stop_reason", "done")) for i in infos})
    # a family's wall-clock figures (fuzzy_ga: seconds per GA generation) are no part of the
    # model, whose folder keeps the same bytes for the same inputs: they go to the metrics only
    timing = getattr(model, "fit_timing_", None) or [{} for _ in infos]
    metrics.update(family=family, robot=robot.name, wall_time_s=wall, dataset_hash=digest,
                   epochs=max(int(i.get("epochs", 0) or 0) for i in infos), stop_reason=",".join(reasons),
                   groups=_merged(infos, timing), input_joints=[j + 1 for j in model.input_joints_],
                   invariant_joints=[j + 1 for j in model.invariant_joints_])
    return metrics


def train_and_save(robot: Robot, family: str, data: Path, out: Path, hyper: dict, *,
                   callback: Callable[[int, dict], None] | None = None,
                   progress: Callable[[str], None] = to_stderr, register: str | None = None) -> dict:
    """Train ``family`` with ``hyper`` on dataset ``data`` for ``robot``, write ``out/model/``,
    ``out/train_metrics.json`` and ``out/mlflow_run.json``, track the run in MLflow. Returns the metrics.

    The run gets a few headline metrics (:func:`ikpipe.mlflow_runs.train_summary`), the per-step
    errors of a one-network fit as curves, every sub-model's steps in ``train/fit_history.json``,
    ``train/train_metrics.json``, and the model folder as the MLflow Model ``model`` (a pyfunc:
    ``mlflow.pyfunc.load_model("runs:/<run id>/<robot>-<family>").predict(q)`` is ``Model.predict(q)``),
    registered as a new version of ``register`` when given.

    Everything the user can get wrong (dataset of another robot, missing/corrupt file,
    unknown family, bad hyper-parameters, unwritable ``out``, an MLflow store that is malformed
    or unreachable, a fit that would not fit in memory) is checked before the MLflow run is
    created; on any failure or interrupt nothing under ``out`` changes.
    ``callback(step, metrics)`` sees the family's progress (metrics["group"] = group); ``progress``
    gets one line for an empty val split (no early stopping, no spread search) and one for an empty
    test split (no test metrics: null in train_metrics.json, not logged).
    """
    model = get_family(family)(**hyper)
    if register is not None:
        mlflow_runs.check_model_name(register)
    mlflow_runs.check_store(create=True)
    if register is not None:   # before the fit, not after it
        mlflow_runs.check_registered_robot(register, robot.name, robot.kinematics_hash, "--register")
    data = Path(data)
    attrs = read_attrs(data)
    check_made_for(robot, "dataset", data, robot_name=attrs.get("robot"),
                   kinematics_hash=attrs.get("kinematics_hash"))
    model.check_hyper(robot=robot)
    xy = split_arrays(data, robot)
    check_train_size(data, family, len(xy["train"][0]), model.min_train_samples)
    _note_empty_splits(model, xy, data, progress)
    check_fit_memory(model, robot, len(xy["train"][0]))
    region = dataset_region(data, robot.dof)
    digest = file_sha256(data)
    with staged_outputs(out, marks=OUTPUT_MARKS) as staging, mlflow_runs.start_model_run(
            robot.name, family, {"family": family, **model.hyper.as_dict()}, mlflow_runs.robot_tags(robot, region),
            {"dataset": str(data), "dataset_hash": digest}) as run:
        # one network: its error curves in MLflow; several (groups, ANFIS/GA systems): their steps in
        # the fit history only, so that a run has a few metrics, not one set per sub-model
        curves = len(model.resolve_groups(robot.dof, robot.task_dim)) == 1
        history = []

        def on_step(step, metrics):
            history.append({"step": step, **metrics})
            if curves and "system" not in metrics:
                run.log_metrics(mlflow_runs.fit_curve(metrics), step=step)
            if callback:
                callback(step, metrics)

        start = time.perf_counter()
        val = xy["val"] if len(xy["val"][0]) else None
        model.fit(*xy["train"], val=val, callback=on_step, robot=robot, dataset_hash=digest,
                  region=region, damping=float(attrs["damping"]))
        wall = time.perf_counter() - start
        metrics = _train_metrics(model, xy, family, robot, wall, digest)
        model.save(staging / "model")
        write_json_atomic(staging / "train_metrics.json", metrics)
        run.save_id(staging)
        run.log_train(metrics, history, staging / "train_metrics.json")
        run.log_model(staging / "model", robot, family, model.region_, xy["train"][0][:2], register=register)
    return metrics


def _merged(info, extra):
    """``info`` (nested dicts and lists) with ``extra``'s entries added at the same places."""
    if isinstance(info, dict) and isinstance(extra, dict):
        return {**info, **{k: _merged(info.get(k), v) for k, v in extra.items()}}
    if isinstance(info, list) and isinstance(extra, list):
        return [_merged(a, b) for a, b in zip(info, extra)]
    return extra
