"""The error columns of thesis Table 6-3 along a tracked path, and the timing of Table 6-4.

Errors are taken along the path each predictor drives itself (θ_k of its own :class:`Track`):

- ``pinv_err``: J†_DLS(θ_k) − J†_model(θ_k), every element (Figures 6-3, 6-11, 6-20);
  ``pinv_lin_err`` / ``pinv_ang_err``: the same restricted to the columns that multiply the linear
  (x, y, z) and the angular (wx, wy, wz) task rows. With orientation held (ω_d = 0) only the linear
  columns move the arm in open loop, so ``pinv_lin_err`` is the J† error that matters for position;
- ``qdot_err``: (J†_DLS − J†_model)(θ_k)·u_k, u_k the commanded task velocity (= ẋ_d in open loop), rad/s
  (Figures 6-4, 6-12, 6-21);
- ``vel_err`` / ``ang_vel_err``: J(θ_k)·θ̇_k − ẋ_d,k, linear (unit/s) and angular (rad/s) task rows
  (Figures 6-5, 6-13, 6-22);
- ``pos_err``: FK(θ_k) − x_d,k (Figures 6-6, 6-14, 6-23); ``ori_err``: angle of R_d·Rᵀ (rad) for tasks
  with angular rows.

Each is summarised as max-abs over elements and steps (the thesis' "maximum error") and RMS; positions
also by the largest and the final 2-norm (the drift), and by the largest 2-norm over the commanded path's
length (``pos_err_rel_max``). Metric names are the same for every family.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from ..kinematics import Robot
from .rollout import Predictor, Track, task_error
from .trajectories import Trajectory

RATIO_KEYS = ("pos_err_max", "pos_err_rms", "pos_err_final", "vel_err_max", "ori_err_max")
"""Metrics also reported as model / DLS-reference ratios (1.0 means as good as the DLS it imitates)."""


def error_curves(robot: Robot, traj: Trajectory, trk: Track, damping: float) -> dict[str, np.ndarray]:
    """Per-step errors along ``trk``: pinv_err ``(K, dof*task)``, pinv_lin_err ``(K, dof*n_lin)`` (J† columns
    of the linear task rows, row-major), qdot_err ``(K, dof)``, vel_err ``(K, n_lin)``, pos_err ``(K, n_lin)``
    (robot length unit), and for angular tasks pinv_ang_err ``(K, dof*n_ang)``, ang_vel_err ``(K, n_ang)``
    (rad/s), ori_err ``(K,)`` (rad)."""
    n_lin = sum(1 for i in robot.task_index if i < 3)
    pose, jac, pinv_ref = robot.fk_jacobian_dls(trk.q, damping)
    pinv_err = pinv_ref - trk.pinv
    xdot = np.einsum("kij,kj->ki", jac, trk.qdot) - traj.xdot_d
    err = -task_error(robot, pose, traj.x_d, traj.R_d)      # FK − x_d
    curves = {
        "pinv_err": pinv_err.reshape(len(pinv_err), -1),
        "pinv_lin_err": pinv_err[:, :, :n_lin].reshape(len(pinv_err), -1),
        "qdot_err": np.einsum("kij,kj->ki", pinv_err, trk.command),
        "vel_err": xdot[:, :n_lin],
        "pos_err": err[:, :n_lin],
    }
    if n_lin < robot.task_dim:
        curves["pinv_ang_err"] = pinv_err[:, :, n_lin:].reshape(len(pinv_err), -1)
        curves["ang_vel_err"] = xdot[:, n_lin:]
        curves["ori_err"] = _orientation_angle(pose, traj.R_d)
    return curves


def summarise(curves: dict[str, np.ndarray], trk: Track, *, path_length: float | None = None,
              region_status: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, float]:
    """Max-abs and RMS of every curve, the position error's largest and final 2-norm, the clamp count,
    the steps the arm stood halted by a non-finite J† (``halted_steps``).

    With ``path_length`` (the commanded path's length, :func:`path_length`, > 0) also ``pos_err_rel_max``,
    the largest 2-norm over it; ``outside_steps`` counts the steps whose θ_k lies outside the working
    region, ``region_status`` q ``(K, dof)`` → ``(K,)`` (0 inside; None: every step counts as inside).
    """
    out: dict[str, float] = {}
    for name, values in curves.items():
        out[f"{name}_max"] = float(np.max(np.abs(values)))
        out[f"{name}_rms"] = float(np.sqrt(np.mean(np.square(values))))
    norm = np.linalg.norm(curves["pos_err"], axis=1)
    out["pos_err_norm_max"] = float(norm.max())
    out["pos_err_final"] = float(norm[-1])
    if path_length is not None and path_length > 0:
        out["pos_err_rel_max"] = float(norm.max()) / path_length
    out["clamps"] = trk.clamps
    out["halted_steps"] = trk.halted_steps
    out["outside_steps"] = outside_steps(trk.q, region_status)
    return out


def path_length(robot: Robot, traj: Trajectory) -> float:
    """Length of the commanded path, Σ_k |x_d,k+1 − x_d,k| over the linear task rows (robot length unit)."""
    n_lin = sum(1 for i in robot.task_index if i < 3)
    return float(np.sum(np.linalg.norm(np.diff(traj.x_d[:, :n_lin], axis=0), axis=1)))


def outside_steps(q: np.ndarray, region_status: Callable[[np.ndarray], np.ndarray] | None) -> int:
    """Number of configurations q ``(K, dof)`` the guard ``region_status`` puts outside (status != 0);
    0 without a guard. One vectorised call."""
    if region_status is None:
        return 0
    return int(np.count_nonzero(np.asarray(region_status(q)) != 0))


def compare(model: dict[str, float], reference: dict[str, float]) -> dict[str, float]:
    """Model metrics, the DLS path's as ``dls_<name>`` (its J† errors are zero by definition, so left out),
    and ``<name>_ratio`` = model / DLS for :data:`RATIO_KEYS` where the DLS value is non-zero."""
    out = dict(model)
    for name, value in reference.items():
        if not name.startswith(("pinv_", "qdot_err")):
            out[f"dls_{name}"] = value
    for name in RATIO_KEYS:
        if name in model and reference.get(name, 0.0) > 0.0:
            out[f"{name}_ratio"] = model[name] / reference[name]
    return out


def _orientation_angle(pose: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """Angle (rad) of R_d·Rᵀ per step, from its trace (clipped against round-off)."""
    trace = np.einsum("kij,kij->k", R_d, pose[:, :3, :3])
    return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))


# -- timing (Table 6-4) ------------------------------------------------------------------------

def dls_svd(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """Conventional SVD-based DLS, J† = V diag(σ/(σ² + λ²)) Uᵀ (thesis eq. 2.25, the HLC's method of §3.3).

    jacobian ``(N, m, n)`` → ``(N, n, m)``.
    """
    u, s, vt = np.linalg.svd(np.asarray(jacobian, dtype=np.float64), full_matrices=False)
    return np.einsum("nia,ni,nbi->nab", vt, s / (s * s + damping * damping), u)


def time_ik(robot: Robot, predictor: Predictor, q: np.ndarray, xdot: np.ndarray, damping: float, *,
            repeats: int = 5) -> dict[str, float]:
    """Median per-step inverse-kinematics time (µs) of θ̇ = J†(θ)·ẋ, one configuration per call.

    q ``(S, dof)`` configurations and xdot ``(S, task)`` commands along a trajectory. Methods, timed in
    the same process and interleaved repeat by repeat (so machine load hits all alike):
    ``model`` (predictor), ``svd`` (Jacobian + :func:`dls_svd`), ``chol`` (Jacobian + Cholesky DLS).
    """
    dof, task = robot.dof, robot.task_dim
    rows = [q[k : k + 1] for k in range(len(q))]

    def model(qk, u):
        return predictor(qk).reshape(dof, task) @ u

    def svd(qk, u):
        return dls_svd(robot.jacobian(qk), damping)[0] @ u

    def chol(qk, u):
        return robot.dls(qk, damping)[0] @ u

    methods = {"model": model, "svd": svd, "chol": chol}
    samples: dict[str, list[float]] = {name: [] for name in methods}
    for _ in range(max(1, repeats)):
        for name, step in methods.items():
            start = time.perf_counter()
            for qk, u in zip(rows, xdot):
                step(qk, u)
            samples[name].append((time.perf_counter() - start) / len(rows) * 1e6)
    return {f"{name}_us": statistics.median(vals) for name, vals in samples.items()}


def timing_metrics(per_step_us: dict[str, float], steps: int) -> dict[str, float]:
    """Per-step times, totals over a ``steps``-sample trajectory in ms (Table 6-4 reports totals), and the
    speed-ups of the model over the SVD and Cholesky DLS."""
    out = dict(per_step_us)
    for name in ("model", "svd", "chol"):
        out[f"{name}_total_ms"] = per_step_us[f"{name}_us"] * steps / 1e3
    out["svd_over_model"] = per_step_us["svd_us"] / per_step_us["model_us"]
    out["chol_over_model"] = per_step_us["chol_us"] / per_step_us["model_us"]
    return out
