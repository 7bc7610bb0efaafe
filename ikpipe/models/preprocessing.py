"""What a model does around its family's regressor (thesis §5.3, §6.3.1): input features,
the joints they use, base-joint equivariance, output groups and ``mapminmax`` scaling.

- input features: joint angles as in the thesis, or sin/cos of revolute angles, of the
  joints J† depends on (q₁ is left out with base_rotation, and joints the Jacobian is
  invariant to are detected and left out, such as the Titan II's roll); or the task-row
  Jacobian (thesis Figure 5-4);
- base-joint equivariance: J†(q) = J†(q with q₁=0)·R(s·q₁)ᵀ with R = blockdiag(Rz(s·q₁))
  over the task rows, s = ±1 the sign of joint 1's axis (0, 0, s) in the base frame (−1 where
  the base transform flips z, as in Kinova URDFs), so the regressor sees q₂…qₙ only;
- output groups: which J† elements each sub-model learns (thesis Figure 6-17: the
  Titan II used four networks, columns 1–3, 4, 5 and 6);
- MATLAB ``mapminmax`` normalisation of inputs and of each group's outputs to [−1, 1].

J† is flattened row-major ``(N, dof*task)``, element ``r*task + c`` being J†[r, c].
"""

from __future__ import annotations

import numpy as np

from ..errors import IkpipeError
from ..kinematics import invariant_joints

FEATURES = ("angles", "sincos", "jacobian")


# -- normalisation (MATLAB mapminmax) --------------------------------------------------------------

def minmax_range(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column (min, max) of ``x (N, d)`` for :func:`mapminmax`.

    A constant column gets max = min + 2, so it maps to x − min − 1 (MATLAB's
    mapminmax passes such rows with unit gain) and the plain formula stays valid
    for exporters (no division by zero). Constant means a range within 1e-12 of the
    column's magnitude: Jacobian elements that are zero analytically vary by ~1e-14
    of round-off, which a full-range map would blow up into noise inputs.
    """
    lo, hi = x.min(axis=0), x.max(axis=0)
    scale = np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    hi = np.where(hi - lo > 1e-12 * scale, hi, lo + 2.0)
    return lo.astype(np.float64), hi.astype(np.float64)


def scaling_range(x: np.ndarray, normalise: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`minmax_range` of ``x (N, d)``, or with ``normalise`` False the range (−1, 1),
    which makes :func:`mapminmax` the identity (up to its rounding)."""
    if normalise:
        return minmax_range(x)
    return -np.ones(x.shape[1]), np.ones(x.shape[1])


def mapminmax(x: np.ndarray, x_min: np.ndarray, x_max: np.ndarray) -> np.ndarray:
    """x_n = 2(x − x_min)/(x_max − x_min) − 1, column-wise; ``x (N, d)``."""
    return 2.0 * (x - x_min) / (x_max - x_min) - 1.0


def mapminmax_reverse(y_n: np.ndarray, y_min: np.ndarray, y_max: np.ndarray) -> np.ndarray:
    """y = (y_n + 1)(y_max − y_min)/2 + y_min, the inverse of :func:`mapminmax`."""
    return (y_n + 1.0) * (y_max - y_min) / 2.0 + y_min


# -- output groups ----------------------------------------------------------------------------------

EACH_COLUMN = "each"
"""``group_columns`` value for one group per J† column (one per task row), whatever the task."""


def output_groups(groups, group_columns, dof: int, task_dim: int) -> list[list[int]]:
    """Element groups from ``groups`` (element indices) or ``group_columns`` (J† columns, or
    :data:`EACH_COLUMN`); default one group of all ``dof*task_dim`` elements."""
    if group_columns == EACH_COLUMN:
        return groups_from_columns([[c] for c in range(1, task_dim + 1)], dof, task_dim)
    if group_columns is not None:
        return groups_from_columns(group_columns, dof, task_dim)
    if groups is not None:
        return check_groups(groups, dof * task_dim)
    return [list(range(dof * task_dim))]


def groups_from_columns(cols, dof: int, task: int) -> list[list[int]]:
    """Element groups from lists of 1-based J† column numbers (thesis Figure 6-17).

    ``cols`` e.g. ``[[1, 2, 3], [4], [5], [6]]`` for the Titan II; each group gets
    every element ``r*task + (c-1)`` of its columns, sorted. The columns must cover
    1..task exactly once.
    """
    if isinstance(cols, str):
        raise IkpipeError(f"group_columns must be a non-empty list of lists of J† column numbers 1..{task} "
                          f"or {EACH_COLUMN!r}, got {cols!r}")
    cols = _check_partition(cols, 1, task, "group_columns", "J† column numbers")
    return [sorted(r * task + (c - 1) for c in g for r in range(dof)) for g in cols]


def check_groups(groups, n_out: int) -> list[list[int]]:
    """Validate element groups: non-empty lists of integers covering 0..n_out−1 exactly once."""
    return _check_partition(groups, 0, n_out - 1, "groups", "J† element indices")


def _check_partition(groups, lo: int, hi: int, name: str, what: str) -> list[list[int]]:
    """``groups`` as lists of ints that together hold every integer lo..hi exactly once."""
    if not isinstance(groups, (list, tuple)) or not groups:
        raise IkpipeError(f"{name} must be a non-empty list of lists of {what} {lo}..{hi}")
    for g in groups:
        if not isinstance(g, (list, tuple)) or not g:
            raise IkpipeError(f"{name}: every group must be a non-empty list of {what}, got {g!r}")
        for e in g:
            if isinstance(e, bool) or not isinstance(e, (int, np.integer)) or not lo <= e <= hi:
                raise IkpipeError(f"{name}: {e!r} is not an integer in {lo}..{hi}")
    if sorted(int(e) for g in groups for e in g) != list(range(lo, hi + 1)):
        raise IkpipeError(f"{name} {groups} must cover every one of the {what} {lo}..{hi} exactly once")
    return [[int(e) for e in g] for g in groups]


# -- base-joint equivariance -------------------------------------------------------------------------

def task_rotation(task: tuple[str, ...], angle: np.ndarray) -> np.ndarray:
    """blockdiag(Rz(angle)) restricted to the task rows: ``(N, task, task)`` for ``angle (N,)``
    (the base rotation's angle s·q₁, see :func:`check_base_rotation`).

    Rows x, y (and wx, wy) rotate about the base z axis; z and wz are fixed.
    """
    m = len(task)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((len(angle), m, m))
    rot[:, range(m), range(m)] = 1.0
    for a, b in (("x", "y"), ("wx", "wy")):
        if a in task:
            i, j = task.index(a), task.index(b)
            rot[:, i, i], rot[:, i, j], rot[:, j, i], rot[:, j, j] = c, -s, s, c
    return rot


def check_base_rotation(task: tuple[str, ...], first_revolute: bool, first_axis) -> int:
    """The sign s = ±1 of joint 1's axis (0, 0, s) in the base frame (``first_axis``, 3 values),
    after checking that the base-rotation identity J†(q) = J†(q₁=0)·R(s·q₁)ᵀ applies; raise
    IkpipeError unless joint 1 is revolute about the base z axis (+z or −z) and the task has x
    with y and wx with wy (rows R mixes).

    Why it holds: turning joint 1 by q₁ about (0, 0, s) turns every later frame by Rz(s·q₁), so
    the base-frame Jacobian (thesis §2.4.1, eqs. 2.11–2.12) is J(q) = R(s·q₁)·J(q₁=0) on these
    rows, and the DLS (thesis §2.5.3, eq. 2.24) J†(q) = (JᵀJ + λ²I)⁻¹Jᵀ = J†(q₁=0)·R(s·q₁)ᵀ.
    """
    if not first_revolute:
        raise IkpipeError("base_rotation needs a revolute first joint (rotating about the base z axis); "
                          "set base_rotation: false")
    sign = next((s for s in (1, -1) if np.allclose(first_axis, (0.0, 0.0, s), rtol=0, atol=1e-12)), None)
    if sign is None:
        raise IkpipeError(f"base_rotation needs joint 1 to turn about the base z axis, but its axis is "
                          f"{np.round(np.asarray(first_axis, float), 6).tolist()} in the base frame (a tilted "
                          "base transform); set base_rotation: false")
    for a, b in (("x", "y"), ("wx", "wy")):
        if (a in task) != (b in task):
            raise IkpipeError(f"base_rotation needs task rows {a} and {b} together (task is {list(task)}); "
                              "set base_rotation: false")
    return sign


def remove_base_rotation(y: np.ndarray, q: np.ndarray, task: tuple[str, ...], *, sign: int) -> np.ndarray:
    """J†(q₁=0) = J†(q)·R(s·q₁): the labels a base-rotation regressor learns, ``y (N, dof*task)``
    flattened J†(q) at ``q (N, dof)`` → the same shape; ``sign`` is s of :func:`check_base_rotation`."""
    pinv = y.reshape(len(q), q.shape[1], len(task))
    return (pinv @ task_rotation(task, sign * q[:, 0])).reshape(len(q), -1)


def apply_base_rotation(y: np.ndarray, q: np.ndarray, task: tuple[str, ...], *, sign: int) -> np.ndarray:
    """J†(q) = J†(q₁=0)·R(s·q₁)ᵀ from a regressor's flattened J†(q₁=0) ``y (N, dof*task)`` at
    ``q (N, dof)``; ``sign`` is s of :func:`check_base_rotation`."""
    pinv = y.reshape(len(q), q.shape[1], len(task))
    return (pinv @ task_rotation(task, sign * q[:, 0]).transpose(0, 2, 1)).reshape(len(q), -1)


# -- input features -------------------------------------------------------------------------------------

def regressor_joints(robot, q: np.ndarray, *, features: str, base_rotation: bool, drop_invariant: bool,
                     seed: int) -> tuple[list[int], list[int]]:
    """(invariant joints, input joints), 0-based, for training data ``q (N, dof)``.

    The invariant joints (:func:`ikpipe.kinematics.invariant_joints`, detected only with a
    ``robot``, joint-value features and ``drop_invariant``) and, with ``base_rotation``,
    q₁ are left out of the input joints.
    """
    detect = robot is not None and features != "jacobian" and drop_invariant
    invariant = invariant_joints(robot, q, seed=seed) if detect else []
    return invariant, [j for j in range(1 if base_rotation else 0, q.shape[1]) if j not in invariant]


def input_features(q: np.ndarray, features: str, input_joints: list[int], revolute: list[bool],
                   feature_robot=None) -> np.ndarray:
    """Regressor input ``(N, n_in)`` from ``q (N, dof)``: the ``input_joints``' angles as they
    are, or (sincos) sin and cos of each revolute angle (prismatic kept), or (jacobian,
    thesis §5.2 Figure 5-4) the task-row Jacobian J(q) of ``feature_robot`` flattened
    row-major ``[task row][joint]`` (n_in = task·dof; J in the robot's length unit per radian)."""
    if features == "jacobian":
        return feature_robot.jacobian(q).reshape(len(q), -1)
    if features == "angles":
        return q[:, input_joints].copy()
    parts = []
    for j in input_joints:
        if revolute[j]:
            parts += [np.sin(q[:, j]), np.cos(q[:, j])]
        else:
            parts.append(q[:, j])
    return np.stack(parts, axis=1)


def dls_cost_metric(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """JᵀJ + λ²I ``(N, dof, dof)`` from the task Jacobian ``(N, task, dof)`` and λ.

    The DLS joint velocity θ̇* minimises ‖ẋ − Jθ̇‖² + λ²‖θ̇‖² (thesis §2.5.3, eq. 2.20); any other
    θ̇* + e costs eᵀ(JᵀJ + λ²I)e more. A J† column's error e, for a unit velocity along that task
    row, is thus weighed by what it adds to the DLS's own cost: its task-space error ‖Je‖²
    plus λ² times its joint-space size. The metric is unchanged by a base rotation (an orthogonal
    map of the task rows), so it holds for the regressor labels of base_rotation too.
    """
    return np.einsum("nki,nkj->nij", jacobian, jacobian) + damping ** 2 * np.eye(jacobian.shape[2])


def self_motion_penalty(jacobian: np.ndarray) -> np.ndarray:
    """ν·P_N ``(N, dof, dof)``: the projector onto the null space of J ``(N, task, dof)`` (a redundant
    arm's self-motion; zero when dof ≤ task rows) weighed by ν = tr(JᵀJ)/task, the mean squared
    singular value of J at the sample.

    The DLS labels have no self-motion component, and eq. 2.20 charges one only λ²: a J† error
    there leaves the tool in place but drifts the arm along its self-motion, which neither the
    open nor the closed loop corrects, and a drifted arm tracks with another J. The penalty
    makes a unit of self-motion error cost what a unit of typical task-space error costs.
    """
    n, task, dof = jacobian.shape
    if dof <= task:
        return np.zeros((n, dof, dof))
    _, _, vt = np.linalg.svd(jacobian)          # rows task.. of Vᵀ span the null space
    null = vt[:, task:, :]
    nu = np.einsum("nki,nki->n", jacobian, jacobian) / task
    return nu[:, None, None] * np.einsum("nki,nkj->nij", null, null)


def group_output_map(metric: np.ndarray, outputs: list[int], task_dim: int, scale: np.ndarray) -> np.ndarray:
    """Residual map L ``(N, K, K)`` of one output group, K = len(outputs), such that
    ‖L·e_n‖² = Σ_columns e_cᵀ·metric·e_c over the group's elements, for an error e_n in the
    group's mapminmax units (``scale (K,)`` = (y_max − y_min)/2 turns them into J† units).

    ``outputs`` are flattened J† indices r·task + c: two elements interact through
    ``metric[n, r, r']`` when they share the column c, and not otherwise.
    """
    rows, cols = np.divmod(np.asarray(outputs), task_dim)
    block = metric[:, rows[:, None], rows[None, :]] * (cols[:, None] == cols[None, :])
    upper = np.linalg.cholesky(block).transpose(0, 2, 1)    # UᵀU = block
    return upper * scale

