"""``ikpipe eval``: the eval settings from params.yaml, the reference damping and working region from
the dataset, the model checked against the robot; every trajectory and the suite tracked
(:func:`ikpipe.evaluation.evaluate`), the outputs written and logged to the model's MLflow run (the
DLS reference: to its own run per robot)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from .. import mlflow_runs
from ..dataset import dataset_region, read_attrs
from ..errors import IkpipeError
from ..fileio import check_can_create, check_regular_file, staged_outputs
from ..fileio import check_replaceable as check_replaceable_path
from ..evaluation import dls_reference, evaluate, plan, write_outputs
from ..evaluation.reference import fingerprint, load as load_reference, save as save_reference
from ..kinematics import Robot
from ..params import eval_damping, eval_settings, read_params
from . import to_stderr
from .inputs import check_made_for, check_output_apart, open_model


EVAL_OUTPUTS = ("metrics.json", "timing.json", "eval.json", "curves", "plots", "reference.h5")
"""What an evaluation folder holds (:func:`ikpipe.evaluation.write_outputs`, the DLS's reference)."""


def check_replaceable(out_dir: Path) -> None:
    """IkpipeError unless ``out_dir`` is new, empty or an evaluation's folder: eval replaces it whole, and
    must not remove what someone keeps beside an evaluation (``--out .``)."""
    if not out_dir.is_dir():
        check_replaceable_path(out_dir, "evaluation")   # e.g. a device at --out
        return
    # owner-named entries are ikpipe's own temporary files, removed as leftovers (fileio)
    other = sorted(p.name for p in out_dir.iterdir() if p.name not in EVAL_OUTPUTS and ".ikpipe-" not in p.name)
    if other:
        raise IkpipeError(f"--out {out_dir} holds files that are no evaluation's ({', '.join(other[:5])}"
                          f"{', …' if len(other) > 5 else ''}); eval replaces its output folder whole: give a new "
                          "or empty folder, or one an earlier eval wrote")
    check_replaceable_path(out_dir, "evaluation")


def run(robot: Robot, family: str, out_dir: Path, *, model_dir: Path | None = None, data: Path | None = None,
        params_path: Path | None = None, plot: bool = True, mlflow: bool = True,
        reference_path: Path | None = None, progress: Callable[[str], None] = to_stderr) -> dict[str, float]:
    """Evaluate the model in ``model_dir`` (or the DLS reference when ``family`` is ``dls``) on
    ``robot``'s trajectories, write ``out_dir`` and log to MLflow; returns the metrics.

    The reference's damping λ is the dataset's (``data``), else params ``eval.damping``. Every input
    (model family and robot, dataset robot, params, the model's MLflow run) is checked before any
    tracking starts. Steps outside the working region are counted with ``model.region_status`` (the
    DLS: the dataset's region, none without one); the suite's paths come from the dataset's region
    (without ``data``: the model's), the same for every family. The DLS writes its tracks to
    ``out_dir/reference.h5``; a family reads ``reference_path`` when it was made for the same inputs
    (else it tracks the DLS itself and says so).
    """
    check_output_apart(out_dir, {"model folder": model_dir, "dataset": data, "DLS reference": reference_path,
                                 "params file": params_path})
    check_can_create(Path(out_dir))
    if mlflow:
        mlflow_runs.check_store(create=family == "dls")   # the DLS's run may create the store
    source = "params.yaml" if params_path is None else str(params_path)
    doc = read_params(params_path)
    settings = eval_settings(doc, source)
    eval_plan = plan(robot, settings, source)   # every trajectory and the suite checked before any tracking
    region = None
    if data is not None:
        attrs = read_attrs(data)
        check_made_for(robot, "dataset", data, robot_name=attrs.get("robot"),
                       kinematics_hash=attrs.get("kinematics_hash"))
        damping = attrs.get("damping")
        if isinstance(damping, bool) or not isinstance(damping, (int, float)) or not 0 <= damping < math.inf:
            raise IkpipeError(f"dataset {data}: its damping attribute is {damping!r}, not a number >= 0; it is "
                              "damaged: resample it with `ikpipe sample`")
        damping = float(damping)
        region = dataset_region(data, robot.dof)
    else:
        damping = eval_damping(doc, source)
    model_run = None
    if family == "dls":
        if model_dir is not None:
            raise IkpipeError("family dls is the exact DLS reference: drop --model (give --data for its damping)")
        predictor = None
        region_status = None if region is None else (lambda q: region.status(robot, q))
    else:
        model = open_model(model_dir, family, robot)
        predictor, region_status = model.predict, model.region_status
        if data is None:
            region = getattr(model, "region_", None)
        if mlflow:
            try:
                model_run = mlflow_runs.find_model_run(model_dir)
            except mlflow_runs.RunUnavailable as exc:
                if not exc.no_run_id:   # the run id says the model is tracked: its store must be reachable
                    raise
                progress(f"not logged to MLflow: {exc}")
    reference = None
    if family == "dls":
        if reference_path is not None:
            raise IkpipeError("family dls writes the reference (OUT/reference.h5): drop --reference")
        reference = dls_reference(robot, eval_plan, damping, region)
    elif reference_path is not None:
        wanted = (f"the reference.h5 that `ikpipe eval {robot.name} dls --out DIR` writes in DIR, or leave out "
                  "--reference")
        check_regular_file(reference_path, "--reference", None, kind=wanted, missing=f"give {wanted}")
        reference = load_reference(reference_path, fingerprint(robot, settings, damping, region))
        if reference is None:
            progress(f"{reference_path} was made for other inputs (robot file, damping, eval settings or "
                     "region); tracking the DLS here")
    check_replaceable(Path(out_dir))   # the inputs first: what is wrong with them is the first thing to fix
    metrics, results = evaluate(robot, predictor, eval_plan, damping, progress=progress,
                                region_status=region_status, region=region, reference=reference)
    # the whole folder staged and swapped in at once: an interrupt or failure leaves the old
    # evaluation as it was, never some of its files beside the new metrics
    with staged_outputs(out_dir, whole=True, mark="evaluation") as staging:
        _write_and_log(staging, robot, family, damping, metrics, results, reference, plot=plot,
                       log=mlflow, model_run=model_run, data=data)
    return metrics


def _write_and_log(staging: Path, robot: Robot, family: str, damping: float, metrics: dict, results: list,
                   reference, *, plot: bool, log: bool, model_run, data: Path | None) -> None:
    """Write the evaluation into ``staging`` (the DLS: also its reference tracks) and log it to MLflow
    before it is moved into place, so that a failed upload changes no output either."""
    written = write_outputs(staging, robot, family, damping, metrics, results, plot=plot)
    if family == "dls":
        save_reference(staging / "reference.h5", reference)   # not an MLflow artifact: tens of MB
    if not log:
        return
    artifacts = [p for p in written if p.parent == staging] + [staging / "curves"]
    if plot:
        artifacts.append(staging / "plots")
    if family == "dls":
        mlflow_runs.log_dls_reference(robot.name, metrics, robot.length_unit, artifacts,
                                      tags={"damping": damping, "dataset": str(data)})
    elif model_run is not None:
        model_run.log_eval(robot.name, family, metrics, robot.length_unit, artifacts, model_run.training_note())
