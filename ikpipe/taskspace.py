"""Configurations on the reference's solution branch of a task region, reached from the reference.

Rejection over the joint box (:mod:`ikpipe.dataset`'s other sampler) keeps every configuration whose
pose lies in the task region, on every IK branch (elbow, shoulder and wrist flips) at once, and
fails on arms whose joints turn ±360°, where the task region is a tiny share of the box. A
teleoperated arm starts at its reference pose and moves continuously, so what a learned J† must
cover is the part of the task region that the arm reaches *from the reference*. A region with
``method: task`` (:mod:`ikpipe.region`) is generated that way, in vectorised batches:

1. **Targets** uniform in the task region: a TCP offset in the ball (``radius``, over the task's
   linear rows) or the box, and a tool rotation uniform in the ball of rotation vectors of angle
   ≤ ``cone`` over the task's angular rows (R_target = exp(ω)·R_ref): the whole orientation, roll
   about the tool axis included, stays within ``cone`` of the reference's, a subset of the guard's
   cone on the tool axis alone. Rows the region does not bound are left free.
2. **Continuation** from the reference along the straight task-space line to each target, one
   damped Newton (DLS, thesis §2.5.3 eq. 2.24) step per waypoint, then Newton iterations at the
   target; joints are kept inside the region's joint box (continuous joints are exempt).
3. **Self-motion** (a redundant task: more joints than bounded rows): a displacement of joint-space
   length uniform in [0, ``self_motion``] (rad) along a random null-space direction, integrated in
   small steps that re-project the direction onto the null space and correct the task, so the data
   cover the postures near the minimum-norm motion that tracking from the reference reaches.
4. **Jitter**: each revolute joint moved by up to ±``jitter`` (rad) for density off the exact
   targets; a jittered configuration that leaves the region keeps its unjittered value.

A sample is kept when its final task error is below :data:`REACH_TOLERANCE` (an unreachable target
would pile samples on the workspace's edge), it lies in the region (:meth:`Region.status` is 0: the
rejection sampler's test), and, for a square Jacobian of the bounded rows, det J kept the
reference's sign on every waypoint (no singularity crossed: the reference's branch). Counts:
``unreached``, ``off_branch``.

Every random number comes from one uniform draw ``(k, width)`` per batch (:func:`draw_width`), drawn
in the caller's order, and the solve is a pure function of it: the result does not depend on how
the batches are spread over threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import IkpipeError
from .kinematics import Robot, dls, singular_values

WAYPOINT_STEP = 0.005
"""Task-space distance between continuation waypoints, as a share of the robot's reach: a redundant
arm's minimum-norm motion depends on the path's discretisation, and at this step it agrees with a
4x finer one to within ~1.5° of joint motion on the WAM (tests/test_taskspace.py)."""

WAYPOINT_ANGLE = math.radians(0.5)
"""Rotation between continuation waypoints (rad)."""

MIN_WAYPOINTS, MAX_WAYPOINTS = 8, 256
NEWTON_ITERATIONS = 12
"""Newton iterations at the target after the continuation and after the self-motion."""

SELF_MOTION_STEPS = 8
SOLVER_DAMPING = 1e-3
"""λ of the continuation's Newton steps (robot length unit): small enough to converge quickly, large
enough to pass near a singularity without a jump."""

SINGULAR_REFERENCE = 1e-6
"""σ_min of the bounded rows' Jacobian at the reference, as a share of the reach, below which the
reference is singular: its branch is not defined."""

REACH_TOLERANCE = 1e-6
"""Largest final task error of a kept sample: position as a share of the reach, orientation in rad."""


@dataclass(frozen=True)
class Rows:
    """The task rows the region bounds: ``lin`` (indices 0–2 of x, y, z among the task's linear rows,
    bounded by ``radius`` or ``box``) and ``ang`` (0–2 of wx, wy, wz, bounded by ``cone``)."""

    lin: tuple[int, ...]
    ang: tuple[int, ...]

    @property
    def count(self) -> int:
        return len(self.lin) + len(self.ang)


def bounded_rows(robot: Robot, region) -> Rows:
    """The rows of ``robot``'s task that ``region``'s task part bounds."""
    lin = tuple(int(i) for i in robot.task_index if i < 3) if (region.radius is not None or region.box is not None) else ()
    ang = tuple(int(i) - 3 for i in robot.task_index if i >= 3) if region.cone is not None else ()
    return Rows(lin, ang)


def check_reference(robot: Robot, region) -> None:
    """IkpipeError unless the region bounds some task row and its reference is not singular."""
    rows = bounded_rows(robot, region)
    if not rows.count:
        raise IkpipeError(f"the working region bounds none of {robot.name}'s task rows {list(robot.task)}: "
                          "a task region needs radius or box (linear rows) or cone_deg (angular rows)")
    sigma = singular_values(_bounded_jacobian(robot, rows, region.reference_q[None, :]))[0, -1]
    if sigma < SINGULAR_REFERENCE * max(_reach(robot), 1.0):
        raise IkpipeError(f"the region's reference configuration is singular (sigma_min(J) = {sigma:.3g}), so it "
                          "has no solution branch; move reference_deg away from the singularity "
                          "(`ikpipe region` shows the nearest one)")


def redundancy(robot: Robot, region) -> int:
    """Dimension of the self-motion: joints beyond the bounded task rows (0 for a square task)."""
    return max(0, robot.dof - bounded_rows(robot, region).count)


def draw_width(robot: Robot) -> int:
    """Uniform numbers one target takes: position direction (3) and length (1), rotation direction (3)
    and angle (1), self-motion direction (dof) and length (1), jitter (dof)."""
    return 9 + 2 * robot.dof


@dataclass
class Generated:
    """A batch's kept configurations q ``(kept, dof)`` in draw order, with the counts of the rest."""

    q: np.ndarray
    unreached: int
    off_branch: int


def generate(robot: Robot, region, u: np.ndarray) -> Generated:
    """Configurations for the uniform draws ``u (k, draw_width)`` (module docstring)."""
    rows = bounded_rows(robot, region)
    k = len(u)
    ref_pose = region.reference_pose(robot)
    offset, rotvec = _targets(region, rows, u, robot)
    q = np.repeat(region.reference_q[None, :], k, axis=0)
    steps = _waypoints(robot, region, rows)
    sign0 = _det_sign(robot, rows, q[:1])[0] if rows.count == robot.dof else None
    on_branch = np.ones(k, dtype=bool)
    for s in range(1, steps + 1):
        goal = _goal(ref_pose, offset, rotvec, s / steps)
        q = _newton(robot, region, rows, q, goal, 1)
        if sign0 is not None:
            on_branch &= _det_sign(robot, rows, q) == sign0
    goal = _goal(ref_pose, offset, rotvec, 1.0)
    q = _newton(robot, region, rows, q, goal, NEWTON_ITERATIONS)
    if redundancy(robot, region) and region.self_motion:
        q = _self_motion(robot, region, rows, q, goal, u)
    reached = (_error_norms(robot, rows, q, goal) <= REACH_TOLERANCE * np.array([_reach(robot), 1.0])).all(axis=1)
    reached &= region.status(robot, q) == 0
    jitter = region.jitter * (2 * u[:, 9 + robot.dof:] - 1) * _revolute(robot)
    shaken = _clip(robot, region, q + jitter)
    q = np.where((region.status(robot, shaken) == 0)[:, None], shaken, q)
    keep = reached & on_branch
    return Generated(q[keep], int(np.count_nonzero(~reached)), int(np.count_nonzero(reached & ~on_branch)))


def _revolute(robot: Robot) -> np.ndarray:
    return np.array([j.revolute for j in robot.joints])


def _reach(robot: Robot) -> float:
    """The sum of the link lengths (robot unit): an upper bound of the TCP's distance from joint 1."""
    return float(sum(abs(j.a) + abs(j.d) for j in robot.joints) + np.linalg.norm(robot.tool[:3, 3])) or 1.0


def _targets(region, rows: Rows, u: np.ndarray, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """TCP offsets ``(k, 3)`` and rotation vectors ``(k, 3)`` uniform in the region (zero in the rows
    it leaves free)."""
    k = len(u)
    offset = np.zeros((k, 3))
    if rows.lin:
        lin = list(rows.lin)
        if region.radius is not None:
            offset[:, lin] = _in_ball(u[:, :len(lin)], u[:, 3], region.radius)
        else:   # a box (with a ball too, the box's draws outside the ball are dropped as unreached)
            box = region.box[lin]
            offset[:, lin] = box[:, 0] + u[:, :len(lin)] * (box[:, 1] - box[:, 0])
    rotvec = np.zeros((k, 3))
    if rows.ang:
        ang = list(rows.ang)
        rotvec[:, ang] = _in_ball(u[:, 4:4 + len(ang)], u[:, 7], region.cone)
    return offset, rotvec


def _gaussian(u: np.ndarray) -> np.ndarray:
    """Standard normal draws from uniform ones (the inverse CDF, so a Sobol' stream stays one)."""
    from scipy.special import ndtri   # lazily: its import costs 0.25 s

    return ndtri(np.clip(u, 1e-300, 1 - 1e-16))


def _in_ball(direction_u: np.ndarray, length_u: np.ndarray, radius: float) -> np.ndarray:
    """Points uniform in the ball of ``radius`` in ``d = direction_u.shape[1]`` dimensions: a Gaussian
    direction (:func:`_gaussian`) and a length ∝ U^(1/d)."""
    d = direction_u.shape[1]
    gauss = _gaussian(direction_u)
    norm = np.linalg.norm(gauss, axis=1, keepdims=True)
    unit = np.where(norm > 0, gauss / np.where(norm > 0, norm, 1.0), 0.0)
    return unit * (radius * length_u ** (1.0 / d))[:, None]


def _waypoints(robot: Robot, region, rows: Rows) -> int:
    size = 0.0
    if rows.lin:
        size = region.radius if region.radius is not None else float(np.max(np.abs(region.box)) * math.sqrt(3))
    steps = max(size / (WAYPOINT_STEP * _reach(robot)), (region.cone or 0.0) / WAYPOINT_ANGLE if rows.ang else 0.0)
    return int(min(MAX_WAYPOINTS, max(MIN_WAYPOINTS, math.ceil(steps))))


def _goal(ref_pose: np.ndarray, offset: np.ndarray, rotvec: np.ndarray, share: float):
    """The waypoint at ``share`` of the line: positions ``(k, 3)`` and rotations ``(k, 3, 3)``."""
    from scipy.spatial.transform import Rotation   # lazily: its import costs 0.4 s
    return ref_pose[:3, 3] + share * offset, Rotation.from_rotvec(share * rotvec).as_matrix() @ ref_pose[:3, :3]


def _error(robot: Robot, rows: Rows, q: np.ndarray, goal) -> np.ndarray:
    """Errors of the bounded rows ``(k, rows.count)``: position, then the rotation vector of R_goal·Rᵀ."""
    from scipy.spatial.transform import Rotation   # lazily: its import costs 0.4 s
    pose = robot.fk(q)
    parts = []
    if rows.lin:
        parts.append((goal[0] - pose[:, :3, 3])[:, list(rows.lin)])
    if rows.ang:
        to_goal = Rotation.from_matrix(goal[1] @ pose[:, :3, :3].transpose(0, 2, 1))
        parts.append(to_goal.as_rotvec()[:, list(rows.ang)])
    return np.concatenate(parts, axis=1)


def _error_norms(robot: Robot, rows: Rows, q: np.ndarray, goal) -> np.ndarray:
    """Position and orientation error 2-norms ``(k, 2)`` (robot unit, rad)."""
    err = _error(robot, rows, q, goal)
    n_lin = len(rows.lin)
    return np.stack([np.linalg.norm(err[:, :n_lin], axis=1), np.linalg.norm(err[:, n_lin:], axis=1)], axis=1)


def _bounded_jacobian(robot: Robot, rows: Rows, q: np.ndarray) -> np.ndarray:
    full = robot.jacobian(q, full=True)
    return full[:, list(rows.lin) + [3 + i for i in rows.ang]]


def _det_sign(robot: Robot, rows: Rows, q: np.ndarray) -> np.ndarray:
    return np.sign(np.linalg.det(_bounded_jacobian(robot, rows, q)))


def _clip(robot: Robot, region, q: np.ndarray) -> np.ndarray:
    """q kept in the region's joint box, continuous joints exempt."""
    return np.where(robot.continuous, q, np.clip(q, region.joint_lower, region.joint_upper))


def _newton(robot: Robot, region, rows: Rows, q: np.ndarray, goal, iterations: int) -> np.ndarray:
    for _ in range(iterations):
        step = np.einsum("nij,nj->ni", dls(_bounded_jacobian(robot, rows, q), SOLVER_DAMPING),
                         _error(robot, rows, q, goal))
        q = _clip(robot, region, q + step)
    return q


def _self_motion(robot: Robot, region, rows: Rows, q: np.ndarray, goal, u: np.ndarray) -> np.ndarray:
    """Move each configuration a joint-space length U·``self_motion`` along the self-motion, in
    :data:`SELF_MOTION_STEPS` steps: the direction (first a random one projected onto the null space)
    is re-projected onto each step's null space, so it turns continuously, and one Newton step keeps
    the task."""
    direction = _gaussian(u[:, 8:8 + robot.dof])
    length = region.self_motion * u[:, 8 + robot.dof]
    for _ in range(SELF_MOTION_STEPS):
        jac = _bounded_jacobian(robot, rows, q)
        direction = direction - np.einsum("nij,nj->ni", dls(jac, SOLVER_DAMPING),
                                          np.einsum("nij,nj->ni", jac, direction))
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        direction = np.where(norm > 0, direction / np.where(norm > 0, norm, 1.0), 0.0)
        q = _clip(robot, region, q + direction * (length / SELF_MOTION_STEPS)[:, None])
        q = _newton(robot, region, rows, q, goal, 1)
    return _newton(robot, region, rows, q, goal, NEWTON_ITERATIONS)
