"""Generalisation suite: besides the named trajectories of thesis chapter 6, N seeded random smooth
paths inside the working region, tracked open and closed loop by the predictor and by the exact DLS.

The thesis judges each method on one or two hand-picked paths (Figure 6-1, §6.4.3); a learned J† can
be good along those and poor a few centimetres away. A suite path (:func:`candidate`):

- starts at a configuration q0 drawn as the region's data are (a ``task`` region: reached from its
  reference, :mod:`ikpipe.taskspace`; else uniform in its joint box) and kept where
  ``region.status(q0) == 0`` and σ_min(J(q0)) ≥ max(``min_sigma``, region.min_sigma) (without a
  region: the whole joint box, :func:`ikpipe.region.full_region`), so the exact DLS can follow;
- moves the TCP by a closed smooth offset x(t) − x(0) = Σ_h a_h ⊙ (sin(hφ + φ_h) − sin φ_h), h = 1…H,
  per base axis (restricted to the robot's linear task rows), with φ = 2π·s(t/T) and the quintic
  s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ so it starts and ends at rest (as ``path3d``), scaled so its largest
  offset 2-norm is ≤ ``amplitude`` and its peak speed ≤ ``speed``; the orientation is held (ω_d = 0).

A candidate is dropped (``suite.dropped``) when it leaves the robot's reach or when the exact DLS, in
open loop, clamps a joint or leaves the region at any step: a rule that does not depend on the
predictor, so every family and the DLS see the same ``suite.paths``. Candidates are drawn until
``count`` are kept or ``tries × count`` were drawn; candidate i depends only on (seed, i).

The kept paths are tracked in every mode in lockstep with the named trajectories
(:func:`ikpipe.evaluation.evaluate`, one predictor call per step). Metrics, over the per-path maximum position-error 2-norm (robot length unit):
``suite.<mode>.pos_err_max_{median,p95,max}`` (predictor), ``suite.<mode>.dls_pos_err_max_{…}`` (the
DLS along its own path), ``suite.<mode>.pos_err_max_p95_ratio`` = predictor p95 / DLS p95, and
``suite.<mode>.outside_steps`` / ``suite.<mode>.clamps`` / ``suite.<mode>.halted_steps`` summed over the predictor's paths.

Parameters: params.yaml ``eval.suite`` (null or ``count: 0`` disables it), one robot's
:class:`ikpipe.settings.SuiteSpec` (:meth:`ikpipe.settings.SuiteSettings.for_robot`: ``by_robot.<robot>``
overrides any key for one robot).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .. import taskspace
from ..errors import IkpipeError
from ..kinematics import Robot, singular_values
from ..region import Region, full_region
from ..settings import SuiteSpec
from .metrics import outside_steps
from .rollout import NullSpace, Track, dls_predictor, track_batch
from .trajectories import Trajectory, _assemble, _held, reach

START_DRAWS = 64
"""Configurations drawn per attempt at a start configuration."""

START_ATTEMPTS = 200
"""Attempts (of :data:`START_DRAWS` each) before a region is declared too small for the suite."""


def start_configuration(robot: Robot, region: Region, min_sigma: float, rng: np.random.Generator) -> np.ndarray:
    """A start configuration ``(dof,)`` inside the region (status 0) with σ_min(J) ≥ ``min_sigma``,
    :data:`START_DRAWS` at a time: a ``task`` region's own generator (on the reference's branch), else
    uniform in the region's joint box (rejection)."""
    bound = max(min_sigma, region.min_sigma or 0.0)
    for _ in range(START_ATTEMPTS):
        if region.method == "task":   # reached from the reference, as the region's data
            q = taskspace.generate(robot, region, rng.random((START_DRAWS, taskspace.draw_width(robot)))).q
        else:
            q = rng.uniform(region.joint_lower, region.joint_upper, size=(START_DRAWS, robot.dof))
        good = region.status(robot, q) == 0
        good &= singular_values(robot.jacobian(q))[:, -1] >= bound
        if good.any():
            return q[int(np.argmax(good))]
    raise IkpipeError(f"the suite found no start configuration for {robot.name} inside the working region with "
                      f"sigma_min(J) >= {bound:g} in {START_ATTEMPTS * START_DRAWS:,} draws; lower "
                      "eval.suite.min_sigma or disable the suite (eval.suite: null)")


def candidate(robot: Robot, spec: SuiteSpec, region: Region, index: int) -> Trajectory:
    """Suite candidate ``index`` (module docstring), drawn from ``numpy.random.default_rng([seed, index])``."""
    rng = np.random.default_rng([spec.seed, index])
    q0 = start_configuration(robot, region, spec.min_sigma, rng)
    dt, duration, harmonics = float(spec.dt), float(spec.duration), spec.harmonics
    t = np.arange(int(round(duration / dt)) + 1) * dt
    h = np.arange(1, harmonics + 1)
    coef = rng.normal(size=(harmonics, 3)) / h[:, None]          # a_h per axis, decaying with h
    phase = rng.uniform(0.0, 2 * math.pi, size=(harmonics, 3))
    coef[:, [i for i in range(3) if i not in robot.task_index]] = 0.0
    tau = t / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    arg = h[None, :, None] * (2 * math.pi * s)[:, None, None] + phase[None]      # (K, H, 3)
    offset = np.sum(coef * (np.sin(arg) - np.sin(phase)), axis=1)
    vel = np.sum(coef * h[:, None] * np.cos(arg), axis=1) * (2 * math.pi * sdot)[:, None]
    scale = min(spec.amplitude / np.max(np.linalg.norm(offset, axis=1)),
                spec.speed / np.max(np.linalg.norm(vel, axis=1)))
    pose0 = robot.fk(q0)[0]
    return _assemble(robot, f"suite{index}", "suite", t, dt, q0, pose0[:3, 3] + scale * offset, scale * vel,
                     *_held(pose0, len(t)))


def select_paths(robot: Robot, spec: SuiteSpec, region: Region | None, damping: float,
                 null_space: NullSpace | None = None) -> tuple[list[Trajectory], list[Track], int, list[int]]:
    """The suite's kept paths, the exact DLS's open-loop tracks of them (with the ``null_space`` term,
    :func:`.rollout.track_batch`), the number dropped and the kept candidates' indices.

    Candidates are drawn in rounds and filtered in lockstep; the kept set is the first ``count``
    candidates (in index order) that stay within reach and that the DLS follows without a clamp and
    inside ``region`` (None: the whole joint box).
    """
    region = full_region(robot) if region is None else region
    count, limit = spec.count, spec.tries * spec.count
    lin = [i for i in robot.task_index if i < 3]
    reach_limit = reach(robot) * (1 + 1e-12)
    dls = dls_predictor(robot, damping)
    paths: list[Trajectory] = []
    tracks: list[Track] = []
    kept: list[int] = []
    dropped = drawn = 0
    while len(paths) < count and drawn < limit:
        # a round sized by the acceptance so far (half again as many as needed), so one round usually
        # suffices: the DLS's per-step cost barely grows with the number of paths
        missing = count - len(paths)
        if drawn == 0 or paths:
            batch = min(limit - drawn, math.ceil(1.5 * missing * (drawn / len(paths) if paths else 1)))
        else:
            batch = limit - drawn
        cands = [candidate(robot, spec, region, i) for i in range(drawn, drawn + batch)]
        drawn += batch
        in_reach = [not lin or np.max(np.linalg.norm(c.x_d[:, :len(lin)], axis=1)) <= reach_limit for c in cands]
        reachable = [c for c, ok in zip(cands, in_reach) if ok]
        followed = iter(track_batch(robot, dls, reachable, mode="open", null_space=null_space) if reachable else [])
        for index, (cand, ok) in enumerate(zip(cands, in_reach), start=drawn - batch):
            if len(paths) == count:
                break
            trk = next(followed) if ok else None
            if trk is None or trk.clamps or np.any(region.status(robot, trk.q) != 0):
                dropped += 1
            else:
                paths.append(cand)
                tracks.append(trk)
                kept.append(index)
    return paths, tracks, dropped, kept


def max_position_errors(robot: Robot, paths: list[Trajectory], tracks: list[Track]) -> np.ndarray:
    """Per path the largest 2-norm of FK(θ_k) − x_d,k over its steps ``(P,)`` (robot length unit),
    one vectorised FK over every path's steps."""
    lin = [i for i in robot.task_index if i < 3]
    q = np.concatenate([trk.q for trk in tracks])
    x_d = np.concatenate([traj.x_d[:, :len(lin)] for traj in paths])
    err = robot.fk(q)[:, lin, 3] - x_d
    return np.linalg.norm(err, axis=1).reshape(len(paths), -1).max(axis=1)


def _spread(name: str, values: np.ndarray) -> dict[str, float]:
    return {f"{name}_median": float(np.median(values)), f"{name}_p95": float(np.percentile(values, 95)),
            f"{name}_max": float(np.max(values))}


def suite_paths(robot: Robot, spec: SuiteSpec, region: Region | None, kept: list[int]) -> list[Trajectory]:
    """The kept suite paths, regenerated from their candidate indices ``kept`` (from
    :func:`select_paths`, stored in the DLS reference); ``region`` None: the whole joint box."""
    draw_region = full_region(robot) if region is None else region
    return [candidate(robot, spec, draw_region, i) for i in kept]


def suite_metrics(robot: Robot, paths: list[Trajectory], tracks: dict[str, list[Track]], reference, *,
                  region_status: Callable[[np.ndarray], np.ndarray] | None = None,
                  same: bool = False) -> dict[str, float]:
    """The flat ``suite.*`` metrics (module docstring) of a predictor's ``tracks[mode]`` of ``paths``
    against the exact DLS's in ``reference`` (a :class:`~.reference.Reference`: its ``suite`` tracks and
    ``suite_dropped``). ``region_status`` counts ``outside_steps``; ``same``: the predictor is the DLS."""
    out: dict[str, float] = {"suite.paths": len(paths), "suite.dropped": reference.suite_dropped}
    if not paths:
        return out
    for mode, trks in tracks.items():
        model_err = max_position_errors(robot, paths, trks)
        ref_err = model_err if same else max_position_errors(robot, paths, reference.suite[mode])
        stats = {**_spread("pos_err_max", model_err), **_spread("dls_pos_err_max", ref_err)}
        if stats["dls_pos_err_max_p95"] > 0:
            stats["pos_err_max_p95_ratio"] = stats["pos_err_max_p95"] / stats["dls_pos_err_max_p95"]
        stats["outside_steps"] = outside_steps(np.concatenate([trk.q for trk in trks]), region_status)
        stats["clamps"] = sum(trk.clamps for trk in trks)
        stats["halted_steps"] = sum(trk.halted_steps for trk in trks)
        out.update({f"suite.{mode}.{k}": v for k, v in stats.items()})
    return out
