"""Trajectory tracking with any J† predictor: θ̇ = J†(θ)·ẋ, integrated step by step (thesis §5.1, eq. 5.4;
the HLC loop of §3.3 and Figure 6-24).

A predictor maps joint values ``(N, dof)`` to J† flattened row-major ``(N, dof*task)`` — a trained
model's ``predict`` or :func:`dls_predictor`, the conventional DLS computed exactly. :func:`track` calls it
with one configuration per step, as a 200 Hz controller does; :func:`track_batch` advances P paths in
lockstep — of any lengths, time steps and modes — with one call on ``(P, dof)`` per step (the same arithmetic
per path).

- open loop (the thesis): θ_{k+1} = θ_k + J†(θ_k)·ẋ_d,k·Δt;
- closed loop (CLIK): the command is ẋ_d,k + K·e_k, e_k = (x_d,k − x(θ_k), orientation error) where the
  orientation error is the rotation vector of R_d,k·R(θ_k)ᵀ (base frame).

Joint limits are enforced by clamping θ_{k+1} into [lower, upper] (continuous joints exempt); every
clamped joint-step is counted. A step whose predicted J† is not finite (a model far outside its data)
halts the arm, as a controller's safe stop does: zero joint velocity, J† recorded as zero, the step
counted in ``halted``; the path goes on from where it stopped, so its position error shows the cost.
A redundant arm's DLS is the minimum-norm solution; ``null_space`` adds a secondary joint velocity
projected onto the Jacobian's null space, θ̇ = J†·ẋ + (I − J†J)·θ̇₀ (thesis §2.5), e.g.
:func:`joint_limit_velocity` (Liégeois' joint-range availability), for the DLS reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import IkpipeError
from ..kinematics import Robot
from .trajectories import Trajectory

Predictor = Callable[[np.ndarray], np.ndarray]
"""q ``(N, dof)`` → J† flattened row-major ``(N, dof*task)``."""

MODES = ("open", "closed")


def dls_predictor(robot: Robot, damping: float) -> Predictor:
    """The exact DLS reference J† = Jᵀ(JJᵀ + λ²I)⁻¹ (eq. 2.24) as a predictor."""
    def predict(q: np.ndarray) -> np.ndarray:
        q = robot.as_batch(q)
        return robot.dls(q, damping).reshape(len(q), robot.label_dim)
    return predict


NullSpace = Callable[[np.ndarray], np.ndarray]
"""q ``(N, dof)`` → secondary joint velocity θ̇₀ ``(N, dof)`` (rad/s, or unit/s for a prismatic joint)."""


def joint_limit_velocity(robot: Robot, gain: float) -> NullSpace:
    """θ̇₀ = −k·∇H of H(q) = ½ Σ_i ((q_i − c_i)/h_i)², c_i the middle and h_i the half-width of joint i's
    range (continuous joints: 0): a pull towards the middle of every range, strongest near a limit's end
    in relative terms (Liégeois 1977). ``gain`` k in rad²/s (unit²/s for a prismatic joint)."""
    centre = np.where(robot.continuous, 0.0, 0.5 * (robot.lower + robot.upper))
    weight = np.where(robot.continuous, 0.0, gain / (0.5 * (robot.upper - robot.lower)) ** 2)

    def velocity(q: np.ndarray) -> np.ndarray:
        return -weight * (q - centre)
    return velocity


@dataclass(frozen=True)
class Track:
    """One tracked path, sample k at time t_k of the trajectory.

    q ``(K, dof)`` θ_k; pinv ``(K, dof, task)`` the predictor's J†(θ_k); command ``(K, task)`` the task
    velocity fed to J† (ẋ_d in open loop, ẋ_d + K·e in closed loop); qdot ``(K, dof)`` the joint velocity
    actually applied, (θ_{k+1} − θ_k)/Δt (differs from J†·command only where a joint was clamped or a
    null-space term was added; the last row is that velocity unclamped); clamped ``(K, dof)`` bool,
    True where step k → k+1 hit a limit; halted ``(K,)`` bool, True where the predictor's J† at θ_k was
    not finite and the arm stood still (None: no step halted, as for the stored DLS reference).
    """

    mode: str
    gain: float
    q: np.ndarray
    pinv: np.ndarray
    command: np.ndarray
    qdot: np.ndarray
    clamped: np.ndarray
    halted: np.ndarray | None = None

    @property
    def clamps(self) -> int:
        return int(np.count_nonzero(self.clamped))

    @property
    def halted_steps(self) -> int:
        return 0 if self.halted is None else int(np.count_nonzero(self.halted))


def task_error(robot: Robot, pose: np.ndarray, x_d: np.ndarray, R_d: np.ndarray | None) -> np.ndarray:
    """Task-space error x_d − x(θ) ``(N, task)``: linear rows from positions, angular rows from the
    rotation vector of R_d·Rᵀ (rad, base frame). pose ``(N, 4, 4)``, x_d ``(N, task)``, R_d ``(N, 3, 3)``."""
    lin = [i for i in robot.task_index if i < 3]
    ang = [i - 3 for i in robot.task_index if i >= 3]
    err = np.empty((len(pose), robot.task_dim))
    err[:, : len(lin)] = x_d[:, : len(lin)] - pose[:, lin, 3]
    if ang:
        rotvec = Rotation.from_matrix(R_d @ pose[:, :3, :3].transpose(0, 2, 1)).as_rotvec()
        err[:, len(lin):] = rotvec[:, ang]
    return err


def track(robot: Robot, predictor: Predictor, traj: Trajectory, *, mode: str = "open",
          gain: float = 10.0, null_space: NullSpace | None = None) -> Track:
    """Integrate θ along ``traj`` with ``predictor`` (forward Euler, one configuration per call).

    ``mode`` "open" (thesis) or "closed" (CLIK with gain K = ``gain`` 1/s; K·Δt < 2 for stability).
    :func:`track_batch` with this one path.
    """
    return track_batch(robot, predictor, [traj], mode=mode, gain=gain, null_space=null_space)[0]


def _predicted_pinv(robot: Robot, predictor: Predictor, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The predictor's J† at q ``(P, dof)`` as ``(P, dof, task)``, and which rows were not finite
    ``(P,)`` (those rows zeroed: the path halts); IkpipeError for a predictor of another shape."""
    live, dof, task = len(q), robot.dof, robot.task_dim
    out = np.asarray(predictor(q), dtype=np.float64)
    if out.shape != (live, dof * task):
        raise IkpipeError(f"predictor returned shape {out.shape} for {live} configuration(s); {robot.name} "
                          f"needs ({live}, {dof * task}) (dof {dof} × task {task}) — was it trained for "
                          "another robot?")
    broken = ~np.all(np.isfinite(out), axis=1)
    if broken.any():
        out = np.where(broken[:, None], 0.0, out)
    return out.reshape(live, dof, task), broken


def _clamped_step(q: np.ndarray, qdot: np.ndarray, dt: np.ndarray, lower: np.ndarray,
                  upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """θ + θ̇·dt ``(P, dof)`` clamped to the joint limits, and which joints were clamped ``(P, dof)``;
    where a path was clamped its θ̇ (a view, updated in place) becomes the step actually taken."""
    nxt = q + qdot * dt
    clamped = (nxt < lower) | (nxt > upper)
    hit = np.flatnonzero(clamped.any(axis=1))
    if hit.size:
        nxt[hit] = np.clip(nxt[hit], lower, upper)
        qdot[hit] = (nxt[hit] - q[hit]) / dt[hit]
    return nxt, clamped


def track_batch(robot: Robot, predictor: Predictor, trajs: list[Trajectory], *,
                mode: str | Sequence[str] = "open", gain: float = 10.0,
                null_space: NullSpace | None = None) -> list[Track]:
    """Integrate P trajectories in lockstep: per step one predictor call on the configurations of the
    paths still running ``(P_k, dof)`` → ``(P_k, dof*task)``, then per path exactly :func:`track`'s
    arithmetic (the same command, clamping and CLIK error), so every path's :class:`Track` is the one
    tracking it alone gives.

    Paths may differ in dt, length and mode: ``mode`` is one mode for all or one per trajectory
    (the same trajectory may appear once per mode). A path of K_p steps takes part in the first K_p
    calls. ``null_space`` (None: none) adds (I − J†J)·θ̇₀(θ_k) to every step's joint velocity, J the
    robot's Jacobian at θ_k and J† the predictor's. Returns one Track per trajectory, in order.
    """
    if not trajs:
        raise IkpipeError("track_batch needs at least one trajectory")
    modes = [mode] * len(trajs) if isinstance(mode, str) else list(mode)
    if len(modes) != len(trajs):
        raise IkpipeError(f"track_batch got {len(modes)} modes for {len(trajs)} trajectories")
    for traj, path_mode in zip(trajs, modes):
        _check_path(robot, traj, path_mode, gain)
    # longest first, so the paths still running at step k are a prefix of the batch
    order = sorted(range(len(trajs)), key=lambda p: -trajs[p].steps)
    paths = [trajs[p] for p in order]
    n, dof, task = len(paths), robot.dof, robot.task_dim
    lengths = np.array([traj.steps for traj in paths])
    horizon = int(lengths[0])
    running = np.searchsorted(-lengths, -np.arange(horizon + 1), side="left")   # paths with K_p > k
    dt = np.array([traj.dt for traj in paths])[:, None]
    closed = np.array([modes[p] == "closed" for p in order])
    lower = np.where(robot.continuous, -np.inf, robot.lower)
    upper = np.where(robot.continuous, np.inf, robot.upper)
    q = np.zeros((n, horizon, dof))
    pinv = np.zeros((n, horizon, dof, task))
    command = np.zeros((n, horizon, task))
    qdot = np.zeros((n, horizon, dof))
    clamped = np.zeros((n, horizon, dof), dtype=bool)
    halted = np.zeros((n, horizon), dtype=bool)
    x_d = np.zeros((n, horizon, task))
    R_d = None if paths[0].R_d is None else np.tile(np.eye(3), (n, horizon, 1, 1))
    for p, traj in enumerate(paths):
        command[p, : traj.steps] = traj.xdot_d
        x_d[p, : traj.steps] = traj.x_d
        if R_d is not None:
            R_d[p, : traj.steps] = traj.R_d
        q[p, 0] = traj.q0
    for k in range(horizon):
        live = int(running[k])
        pinv[:live, k], halted[:live, k] = _predicted_pinv(robot, predictor, q[:live, k])
        broken = halted[:live, k]
        loop = np.flatnonzero(closed[:live])
        if loop.size:
            pose = robot.fk(q[loop, k])
            command[loop, k] += gain * task_error(robot, pose, x_d[loop, k], None if R_d is None else R_d[loop, k])
        qdot[:live, k] = (pinv[:live, k] @ command[:live, k, :, None])[:, :, 0]
        if null_space is not None:
            secondary = null_space(q[:live, k])
            moved = robot.jacobian(q[:live, k]) @ secondary[:, :, None]
            qdot[:live, k] += secondary - (pinv[:live, k] @ moved)[:, :, 0]
        if broken.any():
            qdot[:live, k][broken] = 0.0                             # halted: no null-space motion either
        going = int(running[k + 1])                                   # paths that take step k → k+1
        if going:
            q[:going, k + 1], clamped[:going, k] = _clamped_step(q[:going, k], qdot[:going, k], dt[:going], lower, upper)
    tracks = [None] * n
    for p, (traj, index) in enumerate(zip(paths, order)):
        K = traj.steps
        tracks[index] = Track(modes[index], float(gain), q[p, :K], pinv[p, :K], command[p, :K], qdot[p, :K],
                              clamped[p, :K], halted[p, :K])
    return tracks


def _check_path(robot: Robot, traj: Trajectory, mode: str, gain: float) -> None:
    """IkpipeError unless ``traj`` fits ``robot`` and ``mode``/``gain`` are valid for its dt."""
    if mode not in MODES:
        raise IkpipeError(f"unknown tracking mode {mode!r}; use one of {', '.join(MODES)}")
    dt = traj.dt
    if not (math.isfinite(dt) and dt > 0):
        raise IkpipeError(f"trajectory {traj.name}: time step dt must be > 0, got {dt}")
    if mode == "closed" and not (math.isfinite(gain) and 0 < gain * dt < 2):
        raise IkpipeError(f"closed-loop gain K = {gain} 1/s with dt = {dt} s is unstable or invalid; "
                          f"choose 0 < K < {2 / dt:g}")
    if traj.x_d.shape[1] != robot.task_dim or traj.q0.shape != (robot.dof,):
        raise IkpipeError(f"trajectory {traj.name} does not fit robot {robot.name} (task {list(robot.task)})")
