"""``ikpipe eval``: the eval settings from params.yaml, the exact DLS reference's damping and working
region from the dataset, the model checked against the robot; every trajectory and the suite tracked
(:func:`ikpipe.evaluation.evaluate`), the outputs written and logged to the model's MLflow run. What
every evaluation shares with the reference's own (:mod:`.reference`) is here too."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .. import mlflow_runs
from ..dataset import dataset_region, read_attrs
from ..errors import IkpipeError
from ..fileio import check_can_create, check_regular_file, staged_outputs
from ..fileio import check_replaceable as check_replaceable_path
from ..evaluation import DLSReference, EvalPlan, evaluate, plan, write_outputs
from ..evaluation.reference import load as load_reference
from ..kinematics import Robot
from ..params import eval_settings, read_params, sample_settings
from . import to_stderr
from .inputs import check_made_for, check_output_apart, open_model


EVAL_OUTPUTS = ("metrics.json", "timing.json", "eval.json", "curves", "plots", "reference.h5")
"""What an evaluation folder holds (:func:`ikpipe.evaluation.write_outputs`; the reference's own:
its tracks, reference.h5)."""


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


@dataclass(frozen=True)
class EvalInputs:
    """What an evaluation reads besides its subject, checked before any tracking: the plan (from the
    params file), the exact DLS reference (λ and region from the dataset, else λ from the params file
    and no region)."""

    plan: EvalPlan
    reference: DLSReference
    from_dataset: bool


def read_inputs(robot: Robot, data: Path | None, params_path: Path | None) -> EvalInputs:
    """The :class:`EvalInputs` of an evaluation of ``robot``: params ``eval`` section (``params_path``,
    None: ./params.yaml) planned for ``robot``, and λ and the working region of the dataset ``data``
    (checked as made for ``robot``), or without a dataset the params' ``sample.<robot>.damping`` and no region."""
    source = "params.yaml" if params_path is None else str(params_path)
    doc = read_params(params_path)
    settings = eval_settings(doc, source)
    eval_plan = plan(robot, settings, source)   # every trajectory and the suite checked before any tracking
    if data is None:
        return EvalInputs(eval_plan, DLSReference(robot, sample_settings(doc, robot.name, source).damping), False)
    attrs = read_attrs(data)
    check_made_for(robot, "dataset", data, robot_name=attrs.get("robot"), kinematics_hash=attrs.get("kinematics_hash"))
    damping = attrs.get("damping")
    if isinstance(damping, bool) or not isinstance(damping, (int, float)) or not 0 <= damping < math.inf:
        raise IkpipeError(f"dataset {data}: its damping attribute is {damping!r}, not a number >= 0; it is "
                          "damaged: resample it with `ikpipe sample`")
    return EvalInputs(eval_plan, DLSReference(robot, float(damping), dataset_region(data, robot.dof)), True)


def write_evaluation(out_dir: Path, name: str, reference: DLSReference, metrics: dict, results: list, *,
                     plot: bool, of_reference: bool, extra: Callable[[Path], None] | None = None,
                     log: Callable[[list[Path]], None] | None = None) -> None:
    """Write an evaluation into a staging folder swapped in for ``out_dir`` at once: the outputs of
    :func:`ikpipe.evaluation.write_outputs`, then ``extra(staging)``'s files, then ``log(artifacts)``
    before the move, so that a failure or an interrupt leaves the old evaluation as it was, never some
    of its files beside the new metrics, and a failed upload changes no output either."""
    with staged_outputs(out_dir, whole=True, mark="evaluation") as staging:
        written = write_outputs(staging, reference.robot, name, reference.damping, metrics, results, plot=plot,
                                of_reference=of_reference)
        if extra is not None:
            extra(staging)
        if log is None:
            return
        artifacts = [p for p in written if p.parent == staging] + [staging / "curves"]
        if plot:
            artifacts.append(staging / "plots")
        log(artifacts)


def run(robot: Robot, family: str, out_dir: Path, *, model_dir: Path | None = None, data: Path | None = None,
        params_path: Path | None = None, plot: bool = True, mlflow: bool = True,
        reference_path: Path | None = None, progress: Callable[[str], None] = to_stderr) -> dict[str, float]:
    """Evaluate the ``family`` model in ``model_dir`` on ``robot``'s trajectories against the exact
    DLS reference, write ``out_dir`` and log to the model's MLflow run; returns the metrics.

    The reference's damping λ and the working region are the dataset's (``data``; without it params
    ``sample.<robot>.damping`` and the model's region). Every input (model family and robot, dataset robot,
    params, the model's MLflow run) is checked before any tracking starts. Steps outside the working
    region are counted with ``model.region_status``; the suite's paths come from the reference's
    region, the same for every family. The reference's tracks are read from ``reference_path`` when
    it was made for the same inputs (else the DLS is tracked here, and ``progress`` says so).
    """
    check_output_apart(out_dir, {"model folder": model_dir, "dataset": data, "DLS reference": reference_path,
                                 "params file": params_path})
    check_can_create(Path(out_dir))
    if mlflow:
        mlflow_runs.check_store(create=False)
    inputs = read_inputs(robot, data, params_path)
    model = open_model(model_dir, family, robot)
    reference = inputs.reference
    if not inputs.from_dataset:
        reference = DLSReference(robot, reference.damping, getattr(model, "region_", None))
    model_run = None
    if mlflow:
        try:
            model_run = mlflow_runs.find_model_run(model_dir)
        except mlflow_runs.RunUnavailable as exc:
            if not exc.no_run_id:   # the run id says the model is tracked: its store must be reachable
                raise
            progress(f"not logged to MLflow: {exc}")
    tracks = None
    if reference_path is not None:
        wanted = (f"the reference.h5 that `ikpipe eval-dls {robot.name} --out DIR` writes in DIR, or leave out "
                  "--reference")
        check_regular_file(reference_path, "--reference", None, kind=wanted, missing=f"give {wanted}")
        tracks = load_reference(reference_path, reference.fingerprint(inputs.plan.settings))
        if tracks is None:
            progress(f"{reference_path} was made for other inputs (robot file, damping, eval settings or "
                     "region); tracking the DLS here")
    check_replaceable(Path(out_dir))   # the inputs first: what is wrong with them is the first thing to fix
    metrics, results = evaluate(model.predict, inputs.plan, reference, progress=progress,
                                region_status=model.region_status, tracks=tracks)
    log = None if model_run is None else (lambda artifacts: model_run.log_eval(
        robot.name, family, metrics, robot.length_unit, artifacts, model_run.training_note()))
    write_evaluation(out_dir, family, reference, metrics, results, plot=plot, of_reference=False, log=log)
    return metrics
