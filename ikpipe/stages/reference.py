"""``ikpipe eval-dls``: the exact DLS reference's own evaluation. The reference is not a model family:
its damping λ and working region come from the dataset (:class:`~ikpipe.evaluation.DLSReference`),
its evaluation writes the tracks every family's evaluation reuses (``reference.h5``) and is logged
to one MLflow run per robot; it exports as C only (``ikpipe export-dls``:
:func:`.export.export_reference`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .. import mlflow_runs
from ..evaluation import evaluate as track_and_compare, reference_tracks
from ..evaluation.reference import save as save_tracks
from ..fileio import check_can_create
from ..kinematics import Robot
from . import to_stderr
from .evaluate import check_replaceable, read_inputs, write_evaluation
from .inputs import check_output_apart


def evaluate(robot: Robot, out_dir: Path, *, data: Path | None = None, params_path: Path | None = None,
             plot: bool = True, mlflow: bool = True, progress: Callable[[str], None] = to_stderr) -> dict[str, float]:
    """Evaluate the exact DLS reference of ``robot`` (λ and region: the dataset ``data``'s; without it
    params' ``sample.<robot>.damping`` and no region) on the eval trajectories and the suite; write ``out_dir``
    with its tracks (``reference.h5``) and log to the robot's reference run (creating the MLflow store
    if needed); returns the metrics, whose ``*_ratio`` are 1."""
    check_output_apart(out_dir, {"dataset": data, "params file": params_path})
    check_can_create(Path(out_dir))
    if mlflow:
        mlflow_runs.check_store(create=True)   # the first run of a study may create the store
    inputs = read_inputs(robot, data, params_path)
    reference = inputs.reference
    check_replaceable(Path(out_dir))
    progress("tracking the DLS reference")
    tracks = reference_tracks(inputs.plan, reference)
    metrics, results = track_and_compare(None, inputs.plan, reference, progress=progress,
                                         region_status=reference.region_status, tracks=tracks)
    log = None if not mlflow else (lambda artifacts: mlflow_runs.log_dls_reference(
        robot.name, metrics, robot.length_unit, artifacts, mlflow_runs.robot_tags(robot, reference.region),
        {"damping": reference.damping, "dataset": str(data)}, f"; damping {reference.damping:g} {robot.length_unit}"))
    write_evaluation(out_dir, reference.name, reference, metrics, results, plot=plot, of_reference=True,
                     extra=lambda staging: save_tracks(staging / "reference.h5", tracks), log=log)
    return metrics


__all__ = ["evaluate"]
