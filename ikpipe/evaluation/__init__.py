"""Trajectory evaluation (thesis chapter 6): track every trajectory of params' ``eval`` section with a
predictor and with the exact DLS reference, summarise the Table 6-3 errors and Table 6-4 timing, and
write metrics.json, per-step error curves (CSV, for ``dvc plots``) and PNG figures.

Metric names are flat and the same for every family: ``<trajectory>.<mode>.<metric>`` for the predictor's
own path (mode ``open`` or ``closed``), ``<trajectory>.<mode>.dls_<metric>`` for the DLS reference's path,
``<trajectory>.<mode>.<metric>_ratio`` = predictor / DLS, and ``<trajectory>.time.<method>_us`` etc. for
the per-step IK timing (see :mod:`.metrics`). The generalisation suite (:mod:`.suite`: random smooth
paths in the working region) adds ``suite.paths``, ``suite.dropped`` and ``suite.<mode>.<metric>``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import IkpipeError
from ..fileio import ensure_writable_dir, write_json_atomic, write_text_atomic
from ..kinematics import Robot
from ..resources import check_memory
from ..settings import EvalSettings, SuiteSpec
from . import metrics as M
from . import plots
from .reference import DLSReference, ReferenceTracks
from .suite import select_paths, suite_metrics, suite_paths
from .rollout import NullSpace, Predictor, Track, joint_limit_velocity, track_batch
from .trajectories import TRACK_BYTES_PER_STEP, Trajectory, build_all


@dataclass
class TrajectoryResult:
    """Everything measured on one trajectory: per mode the predictor's and the DLS reference's track
    and error curves (the reference's equal the predictor's when the predictor is the DLS itself)."""

    traj: Trajectory
    tracks: dict[str, Track] = field(default_factory=dict)
    curves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    ref_tracks: dict[str, Track] = field(default_factory=dict)
    ref_curves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)


@dataclass(frozen=True)
class EvalPlan:
    """What an evaluation of one robot tracks, built and checked once (:func:`plan`): the complete eval
    settings, the modes, the closed-loop gain, the named trajectories, the suite's parameters (None:
    no suite) and the DLS reference's null-space term (None: the minimum-norm DLS)."""

    settings: EvalSettings
    modes: list[str]
    gain: float
    trajectories: list[Trajectory]
    suite: SuiteSpec | None
    dls_null_space: NullSpace | None = None


def plan(robot: Robot, settings: EvalSettings, source: str = "params.yaml") -> EvalPlan:
    """The :class:`EvalPlan` of ``settings`` (:func:`ikpipe.params.eval_settings`) for ``robot``;
    IkpipeError naming ``source``, the params file, for a bad trajectory definition."""
    modes = list(settings.modes)
    trajs = build_all(robot, settings, source)
    if any(traj.name.startswith("suite") for traj in trajs):
        raise IkpipeError(f"{source}: no trajectory name may start with 'suite' (the generalisation suite's "
                          "paths and metrics)")
    spec = settings.suite.for_robot(robot.name, source) if settings.suite is not None else None
    # the lockstep batch holds every path in every mode at once: refuse what memory cannot hold
    steps = sum(traj.steps for traj in trajs) + (spec.count * (round(spec.duration / spec.dt) + 1) if spec else 0)
    check_memory(TRACK_BYTES_PER_STEP * len(modes) * steps,
                 f"tracking {len(trajs)} named and {spec.count if spec else 0} suite path(s) in "
                 f"{len(modes)} mode(s) ({steps:,} steps per mode)",
                 "shorten the trajectories or eval.suite.duration, raise their dt or lower eval.suite.count")
    null_gain = settings.dls_null_space_gain
    return EvalPlan(settings, modes, settings.closed_loop_gain, trajs, spec,
                    joint_limit_velocity(robot, null_gain) if null_gain > 0 else None)


def evaluate(predictor: Predictor | None, eval_plan: EvalPlan, reference: DLSReference, *,
             timing: bool = True, progress: Callable[[str], None] | None = None,
             region_status: Callable[[np.ndarray], np.ndarray] | None = None,
             tracks: ReferenceTracks | None = None) -> tuple[dict[str, float], list[TrajectoryResult]]:
    """Track every trajectory of ``eval_plan`` (:func:`plan`) in every mode with ``predictor``, then the
    generalisation suite, and compare each track with the exact DLS ``reference``'s along the same
    path. Every trajectory and suite path, in every mode, is tracked in one lockstep batch
    (:func:`.rollout.track_batch`: one predictor call per step).

    ``predictor`` None evaluates the reference itself. The suite draws and keeps its paths in
    ``reference.region``. ``region_status`` (q ``(N, dof)`` → ``(N,)`` int, 0 inside; e.g. a model's
    own guard, or :attr:`DLSReference.region_status`) counts each track's ``outside_steps`` (None:
    none counted). ``tracks``: the reference's tracks from :func:`reference_tracks` for these inputs (None,
    or made for other inputs: tracked here). Returns (flat metrics, per-trajectory results).
    """
    # Rollouts call BLAS on a few rows per step, where OpenBLAS's thread hand-offs cost more than
    # they save (a 6-row kernel product: 0.57 ms on one thread, 6.9 ms on two with a busy core);
    # one thread is also what a controller's per-call J† gets, so Table 6-4 times it that way.
    with threadpool_limits(limits=1, user_api="blas"):
        if tracks is None or tracks.fingerprint != reference.fingerprint(eval_plan.settings):
            if progress:
                progress("tracking the DLS reference")
            tracks = reference_tracks(eval_plan, reference)
        return _evaluate(reference.predictor if predictor is None else predictor, eval_plan, reference, tracks,
                         timing=timing, progress=progress, region_status=region_status, same=predictor is None)


def reference_tracks(eval_plan: EvalPlan, reference: DLSReference) -> ReferenceTracks:
    """The exact DLS ``reference``'s tracks of every trajectory in every mode and of the suite's kept
    paths (:mod:`.reference`). The suite's open-loop tracks come from selecting its paths
    (:func:`.suite.select_paths`); everything else is one lockstep batch. With
    ``eval.dls_null_space_gain`` > 0 every DLS track has the joint-limit null-space term."""
    robot, damping, region = reference.robot, reference.damping, reference.region
    with threadpool_limits(limits=1, user_api="blas"):
        modes, trajs, spec, null_space = (eval_plan.modes, eval_plan.trajectories, eval_plan.suite,
                                          eval_plan.dls_null_space)
        paths, open_tracks, dropped, kept = (select_paths(robot, spec, region, damping, null_space) if spec
                                             else ([], [], 0, []))
        jobs = [(traj, mode) for mode in modes for traj in trajs]
        jobs += [(path, mode) for mode in modes if mode != "open" for path in paths]
        tracks = _track_jobs(robot, reference.predictor, jobs, eval_plan.gain, null_space)
        named = {(traj.name, mode): tracks[(traj.name, mode)] for mode in modes for traj in trajs}
        suite = {mode: open_tracks if mode == "open" else [tracks[(path.name, mode)] for path in paths]
                 for mode in modes} if paths else {}
        return ReferenceTracks(reference.fingerprint(eval_plan.settings), named, kept, dropped, suite)


def _track_jobs(robot: Robot, predictor: Predictor, jobs: list[tuple[Trajectory, str]], gain: float,
                null_space: NullSpace | None = None) -> dict[tuple[str, str], Track]:
    """Track every (trajectory, mode) of ``jobs`` in one lockstep batch; keyed by (name, mode). No jobs
    (a plan without named trajectories whose suite is open loop only): no tracks."""
    if not jobs:
        return {}
    trks = track_batch(robot, predictor, [traj for traj, _ in jobs], mode=[mode for _, mode in jobs], gain=gain,
                       null_space=null_space)
    return {(traj.name, mode): trk for (traj, mode), trk in zip(jobs, trks)}


def _evaluate(model: Predictor, eval_plan: EvalPlan, reference: DLSReference, ref_tracks: ReferenceTracks, *,
              timing: bool, progress, region_status, same: bool):
    """:func:`evaluate`'s work; ``same``: ``model`` is the reference, whose tracks are ``ref_tracks``."""
    robot, damping = reference.robot, reference.damping
    modes, gain, trajs, spec, settings = (eval_plan.modes, eval_plan.gain, eval_plan.trajectories, eval_plan.suite,
                                          eval_plan.settings)
    paths = suite_paths(robot, spec, reference.region, ref_tracks.suite_kept) if spec else []
    if same:
        tracks = {**ref_tracks.named, **{(path.name, mode): trk for mode, trks in ref_tracks.suite.items()
                                         for path, trk in zip(paths, trks)}}
    else:
        # every trajectory and suite path in every mode advances together: one predictor call per step
        jobs = [(traj, mode) for mode in modes for traj in trajs + paths]
        if progress:
            progress(f"tracking {len(trajs)} trajectories and {len(paths)} suite paths, {' and '.join(modes)} "
                     f"loop, in lockstep ({max((traj.steps for traj, _ in jobs), default=0)} steps)")
        tracks = _track_jobs(robot, model, jobs, gain)
    out: dict[str, float] = {}
    results = {traj.name: TrajectoryResult(traj) for traj in trajs}
    for mode in modes:
        for traj in trajs:
            trk, ref = tracks[(traj.name, mode)], ref_tracks.named[(traj.name, mode)]
            res = results[traj.name]
            ref_curves = M.error_curves(robot, traj, ref, damping)
            curves = ref_curves if same else M.error_curves(robot, traj, trk, damping)
            res.tracks[mode], res.curves[mode] = trk, curves
            res.ref_tracks[mode], res.ref_curves[mode] = ref, ref_curves
            length = M.path_length(robot, traj)
            stats = M.compare(M.summarise(curves, trk, path_length=length, region_status=region_status),
                              M.summarise(ref_curves, ref, path_length=length, region_status=region_status))
            out.update({f"{traj.name}.{mode}.{k}": v for k, v in stats.items()})
    for res in results.values() if timing else []:
        traj = res.traj
        if progress:
            progress(f"{traj.name} timing")
        ref = res.ref_tracks[modes[0]]
        pick = np.unique(np.linspace(0, traj.steps - 1, min(traj.steps, settings.timing_steps)).astype(int))
        per_step = M.time_ik(robot, model, ref.q[pick], traj.xdot_d[pick], damping,
                             repeats=settings.timing_repeats)
        out.update({f"{traj.name}.time.{k}": v for k, v in M.timing_metrics(per_step, traj.steps).items()})
    if spec is not None:
        model_tracks = {mode: [tracks[(path.name, mode)] for path in paths] for mode in modes}
        out.update(suite_metrics(robot, paths, model_tracks, ref_tracks, region_status=region_status, same=same))
    return out, list(results.values())


def write_outputs(out_dir: Path, robot: Robot, name: str, damping: float, metrics: dict[str, float],
                  results: list[TrajectoryResult], *, plot: bool = True, of_reference: bool = False) -> list[Path]:
    """Write ``metrics.json`` (errors: the same bytes for the same inputs), ``timing.json`` (the
    ``<traj>.time.*`` metrics, which vary run to run), ``eval.json`` (what was run),
    ``curves/<traj>_<mode>.csv`` and ``plots/*.png`` under ``out_dir``; returns the written paths.

    The files are written one by one: give a staging folder (``fileio.staged_outputs(out, whole=True)``,
    as the eval stage does), so that no reader ever sees some of them beside an older evaluation's."""
    out_dir = ensure_writable_dir(Path(out_dir))
    written = []
    info = {"robot": robot.name, "family": name, "damping": damping, "length_unit": robot.length_unit,
            "task": list(robot.task),
            "trajectories": {r.traj.name: {"kind": r.traj.kind, "steps": r.traj.steps, "dt": r.traj.dt,
                                           "modes": list(r.tracks)} for r in results}}
    timing = {k: v for k, v in metrics.items() if ".time." in k}
    write_json_atomic(out_dir / "metrics.json", {k: v for k, v in metrics.items() if k not in timing})
    write_json_atomic(out_dir / "timing.json", timing)
    write_json_atomic(out_dir / "eval.json", info)
    written += [out_dir / "metrics.json", out_dir / "timing.json", out_dir / "eval.json"]
    for res in results:
        for mode, curves in res.curves.items():
            path = out_dir / "curves" / f"{res.traj.name}_{mode}.csv"
            write_text_atomic(path, curves_csv(res.traj.t, curves, res.ref_curves[mode]))
            written.append(path)
    if plot:
        written += write_plots(out_dir / "plots", robot, name, results, of_reference=of_reference)
    return written


def curves_csv(t: np.ndarray, curves: dict[str, np.ndarray], ref_curves: dict[str, np.ndarray]) -> str:
    """Per-step 2-norms of every error curve (and the DLS path's position error) as CSV for ``dvc plots``."""
    cols = {"t": t}
    for name, values in curves.items():
        cols[name] = np.abs(values) if values.ndim == 1 else np.linalg.norm(values, axis=1)
    cols["dls_pos_err"] = np.linalg.norm(ref_curves["pos_err"], axis=1)
    lines = [",".join(cols)]
    lines += [",".join(f"{v:.9g}" for v in row) for row in zip(*cols.values())]
    return "\n".join(lines) + "\n"


def write_plots(plot_dir: Path, robot: Robot, name: str, results: list[TrajectoryResult], *,
                of_reference: bool = False) -> list[Path]:
    """Per trajectory: the four error figures for each mode and one commanded-vs-tracked path figure
    (with the DLS's track beside ``name``'s unless the results are the reference's own)."""
    n_lin = sum(1 for i in robot.task_index if i < 3)
    paths = []
    for res in results:
        traj = res.traj
        tracked = {}
        for mode, curves in res.curves.items():
            paths += plots.error_figures(traj.t, curves, dof=robot.dof, task=robot.task, unit=robot.length_unit,
                                         title=f"{robot.name} {name} {traj.name} ({mode} loop)",
                                         out_dir=plot_dir, stem=f"{traj.name}_{mode}")
            tracked[f"{name} {mode} loop"] = traj.x_d[:, :n_lin] + curves["pos_err"]
        if not of_reference:
            first = next(iter(res.ref_curves))
            tracked[f"dls {first} loop"] = traj.x_d[:, :n_lin] + res.ref_curves[first]["pos_err"]
        paths.append(plots.path_figure(traj.x_d[:, :n_lin], tracked, task=robot.task, unit=robot.length_unit,
                                       title=f"{robot.name} {traj.name}: commanded vs tracked",
                                       path=plot_dir / f"{traj.name}_path.png"))
    return paths


__all__ = ["DLSReference", "EvalPlan", "TrajectoryResult", "curves_csv", "evaluate", "plan", "reference_tracks",
           "write_outputs", "write_plots"]
