"""The physics loop: an exported J† module in the control loop of a simulated arm (MuJoCo).

Every control period T (default 1 ms) the controller reads the simulated joint values q (with
``delay_steps`` 1: those of the period before), calls the C module's ``PREFIX_pinv`` (timed) and
turns the task velocity into a joint-velocity reference, as the thesis' slave controller does
(§6.4.3, Figure 6-24): q̇_ref = J†(q)·ẋ with ẋ = ẋ_d (open loop) or ẋ_d + K·e (closed loop, CLIK).
The joint reference integrates it, q_ref(t) = q_ref,k + q̇_ref·(t − t_k), and the joint servos follow
it at the physics rate (timestep h, T/h substeps):

- ``pd``: τ = K_p·(q_ref − q) + K_d·(q̇_ref − q̇) + b(q, q̇), per joint K_p = M_ii·ω², K_d = 2ζ·M_ii·ω
  (M_ii the joint's inertia at the start pose, ω = 2π·bandwidth), b MuJoCo's gravity and Coriolis
  forces (``qfrc_bias``): PD with gravity compensation;
- ``computed_torque``: τ = M(q)·(ω²·(q_ref − q) + 2ζω·(q̇_ref − q̇)) + b(q, q̇): the ideal servo the
  set-up is validated with (very stiff, no gravity: the simulated TCP then follows ``ikpipe eval``'s
  kinematic tracking).

Torques are clipped to ±``torque_limit_nm`` when it is set. The TCP error is measured from the
simulated state with MuJoCo's own kinematics (:meth:`~ikpipe.sim.mujoco_model.Arm.tcp_pose`).

The loop runs under the real-time scheduler SCHED_FIFO, as a controller does, where the OS lets the
process take it and a second CPU is left for the rest of the machine (:func:`control_priority`); each
track records the scheduler its calls were timed under.
"""

from __future__ import annotations

import gc
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..errors import IkpipeError
from ..evaluation.rollout import task_error
from ..evaluation.trajectories import Trajectory
from ..kinematics import Robot
from ..settings import ServoSettings
from .cmodule import CModule
from .mujoco_model import Arm

@dataclass(frozen=True)
class SimTrack:
    """One simulated path at the control steps k = 0 … K−1 (time t_k, before step k's command).

    q ``(K, dof)`` simulated joints; tcp ``(K, 3)`` simulated TCP position (robot unit);
    position_error ``(K,)`` ‖x_d − x‖ (robot unit); status ``(K,)`` the module's return values;
    compute_ns ``(K,)`` each ``PREFIX_pinv`` call's wall time; saturated ``(K,)`` physics substeps of the
    period on which a torque hit its limit; scheduler: what the loop ran under (:func:`control_priority`).
    """

    name: str
    t: np.ndarray
    q: np.ndarray
    tcp: np.ndarray
    position_error: np.ndarray
    status: np.ndarray
    compute_ns: np.ndarray
    saturated: np.ndarray
    scheduler: str


CONTROL_PRIORITY = 10
"""The SCHED_FIFO priority of the control loop (1–99: above every ordinary process, below the kernel's own
real-time threads)."""


@contextmanager
def control_priority() -> Iterator[str]:
    """Run the block under SCHED_FIFO at :data:`CONTROL_PRIORITY` and restore the scheduler after it; yields
    ``"SCHED_FIFO"``, or the reason it stays on the default scheduler: the OS refuses (no root, CAP_SYS_NICE
    or rtprio limit), there is no second CPU for the rest of the machine, or the OS has no such call."""
    if not hasattr(os, "sched_setscheduler"):
        yield "default (no real-time scheduler on this OS)"
        return
    if len(os.sched_getaffinity(0)) < 2:
        yield "default (one CPU: a real-time loop would stall the machine)"
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONTROL_PRIORITY))
    except OSError:   # PermissionError without the privilege
        yield "default (SCHED_FIFO not permitted)"
        return
    try:
        yield "SCHED_FIFO"
    finally:
        os.sched_setscheduler(0, policy, param)


def simulate(robot: Robot, arm: Arm, module: CModule, traj: Trajectory, settings: ServoSettings) -> SimTrack:
    """Run ``traj`` (sampled at the control period) with ``module`` in the loop on ``arm``."""
    import mujoco

    if module.dof != robot.dof or module.task != robot.task_dim:
        raise IkpipeError(f"the C module computes a {module.dof} × {module.task} J†, {robot.name} needs "
                          f"{robot.dof} × {robot.task_dim}; give the export of a model of this robot")
    if not math.isclose(traj.dt, settings.period, rel_tol=1e-9):
        raise IkpipeError(f"path {traj.name} is sampled every {traj.dt:g} s, the control period is "
                          f"{settings.period:g} s; build it at the control rate")
    model, data = arm.model, arm.data
    if model.nv != robot.dof:
        raise IkpipeError(f"the URDF has {model.nv} moving joints, the robot's chain {robot.dof}; the physics loop "
                          "simulates a URDF whose moving joints are its base-to-tip chain")
    mujoco.mj_resetData(model, data)
    data.qpos[arm.qpos] = traj.q0
    module.pinv(traj.q0)
    data.qvel[arm.dof] = module.out @ traj.xdot_d[0]   # the arm starts on the path, moving as it commands
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    omega = 2 * math.pi * settings.bandwidth_hz
    zeta = settings.damping_ratio
    order = arm.dof
    inertia = np.diag(full)[order]
    kp, kd = inertia * omega ** 2, inertia * 2 * zeta * omega
    limit = settings.torque_limit_nm
    steps, h, n_sub = traj.steps, settings.timestep_s, settings.substeps
    out_q, out_tcp = np.empty((steps, robot.dof)), np.empty((steps, 3))
    status, compute_ns, saturated = (np.zeros(steps, np.int64) for _ in range(3))
    q_ref = np.array(traj.q0, dtype=np.float64)
    q_previous = q_ref.copy()
    lin = [i for i in robot.task_index if i < 3]
    collecting = gc.isenabled()
    gc.disable()   # a collection inside a timed call would count as the module's compute time
    try:
        with control_priority() as scheduler:
            for k in range(steps):
                for sub in range(n_sub):
                    mujoco.mj_step1(model, data)
                    q, qdot = data.qpos[arm.qpos], data.qvel[order]
                    if sub == 0:
                        q_meas = q.copy()
                        pose = arm.tcp_pose()
                        out_q[k], out_tcp[k] = q_meas, pose[:3, 3]
                        q_used = q_previous if settings.delay_steps else q_meas
                        q_previous = q_meas
                        status[k], compute_ns[k] = module.pinv(q_used)
                        command = traj.xdot_d[k].copy()
                        if settings.mode == "closed":
                            pose_used = pose if not settings.delay_steps else robot.fk(q_used)[0]
                            R_d = None if traj.R_d is None else traj.R_d[k:k + 1]
                            command += settings.closed_loop_gain * task_error(robot, pose_used[None],
                                                                              traj.x_d[k:k + 1], R_d)[0]
                        qdot_ref = module.out @ command
                    target = q_ref + qdot_ref * (sub * h)
                    if settings.servo == "pd":
                        tau = kp * (target - q) + kd * (qdot_ref - qdot)
                    else:
                        mujoco.mj_fullM(model, data, full)
                        tau = full[np.ix_(order, order)] @ (omega ** 2 * (target - q) + 2 * zeta * omega * (qdot_ref - qdot))
                    tau = tau + data.qfrc_bias[order]
                    if limit is not None:
                        clipped = np.clip(tau, -limit, limit)
                        saturated[k] += bool(np.any(clipped != tau))
                        tau = clipped
                    data.qfrc_applied[order] = tau
                    mujoco.mj_step2(model, data)
                q_ref = q_ref + qdot_ref * settings.period
    finally:
        if collecting:
            gc.enable()
    error = np.linalg.norm(traj.x_d[:, : len(lin)] - out_tcp[:, lin], axis=1)
    return SimTrack(traj.name, traj.t, out_q, out_tcp, error, status, compute_ns, saturated, scheduler)


TIMING_KEYS = ("compute_us_median", "compute_us_p99", "compute_us_max", "deadline_misses", "scheduler")
"""The figures of :func:`summary` that measure this machine's clock, not the loop: they differ run to run."""


def summary(track: SimTrack, period: float) -> dict[str, float]:
    """Metrics of one simulated path: position error max and RMS (robot unit), out-of-region steps (non-zero
    status), saturated substeps, and (:data:`TIMING_KEYS`) the module's call time (median, p99, max in µs)
    and its deadline misses (calls longer than the control period), and the scheduler it ran under."""
    micros = track.compute_ns / 1000.0
    return {"pos_err_max": float(track.position_error.max()),
            "pos_err_rms": float(np.sqrt(np.mean(track.position_error ** 2))),
            "out_of_region_steps": int(np.count_nonzero(track.status)),
            "saturated_substeps": int(track.saturated.sum()), "steps": int(len(track.t)),
            "compute_us_median": float(np.median(micros)), "compute_us_p99": float(np.quantile(micros, 0.99)),
            "compute_us_max": float(micros.max()),
            "deadline_misses": int(np.count_nonzero(track.compute_ns > period * 1e9)), "scheduler": track.scheduler}
