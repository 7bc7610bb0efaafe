"""Batched serial-arm kinematics in float64: DH forward kinematics, the geometric
Jacobian and the three inverses of thesis §2.5.

Shapes are batched first everywhere: q ``(N, dof)``, pose ``(N, 4, 4)``, frames
``(N, dof+1, 4, 4)``, Jacobian ``(N, task, dof)`` restricted to the robot's task
rows, pseudo-inverse ``(N, dof, task)``. Angles are radians, lengths are the
robot file's unit.

Internally the hot path works on "structure of arrays": every matrix element is
a contiguous vector over a chunk of configurations, so each DH step, cross
product and Cholesky update is one numpy operation on ~32k numbers rather than
a batched call on tiny 4x4 or 6x6 matrices (which is dominated by per-matrix
overhead). That is what makes labelling run at millions of configurations per
second. A batch of a few configurations (a controller's one per call) takes a
per-configuration path instead (:data:`SMALL_BATCH`), which those fixed numpy
costs would otherwise dominate.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import IkpipeError
from .urdf import transform, urdf_to_robot_yaml
from .yamlio import load_yaml, read_yaml_text

TASK_ROWS = ("x", "y", "z", "wx", "wy", "wz")
"""Rows of the 6-D geometric Jacobian: linear velocity, then angular velocity (eq. 2.10)."""

CHUNK = 8192
"""Configurations per vectorised chunk: large enough to amortise numpy's call
overhead, small enough that a chunk's working set stays in cache."""

SMALL_BATCH = 4
"""Batches of at most this many configurations take the per-configuration path in ``fk``,
``jacobian`` and ``fk_jacobian_dls`` (:meth:`Robot._one_chain`): plain float arithmetic, without the structure-of-
arrays path's ~400 numpy calls per batch, which cost ~0.5 ms however few configurations
there are. That is a controller's one-configuration-per-call J† (thesis Table 6-4)."""

WORKERS = min(4, os.cpu_count() or 1)
"""Threads over chunks: numpy releases the GIL in every vector op, and chunks are
independent, so results are identical for any thread count."""


def _for_each_chunk(n: int, work) -> None:
    """Call ``work(slice)`` for consecutive chunks of ``range(n)``, on WORKERS threads."""
    slices = [slice(lo, min(lo + CHUNK, n)) for lo in range(0, n, CHUNK)]
    if len(slices) <= 1 or WORKERS == 1:
        for sl in slices:
            work(sl)
        return
    with ThreadPoolExecutor(WORKERS) as pool:
        for _ in pool.map(work, slices):
            pass


@dataclass(frozen=True)
class Joint:
    """One standard-DH link (thesis §2.3, eq. 2.6): A = Rz(θ) · Tz(d) · Tx(a) · Rx(α).

    For a revolute joint θ = q + offset and ``d`` is fixed; for a prismatic joint
    d = q + offset and ``theta`` is fixed. ``lower``/``upper`` bound q (rad or
    length unit); a continuous joint's limits are used for sampling only.
    """

    kind: str
    a: float
    alpha: float
    d: float
    theta: float
    offset: float
    lower: float
    upper: float
    continuous: bool = False

    @property
    def revolute(self) -> bool:
        return self.kind == "revolute"


def joint_batch(q, dof: int, who: str) -> np.ndarray:
    """``q`` as a float64 ``(N, dof)`` array (a single ``(dof,)`` becomes N = 1); IkpipeError
    naming ``who`` (a robot or model family) for any other shape."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dof:
        raise IkpipeError(f"{who}: joint values must have shape (N, {dof}), got {np.shape(q)}")
    return arr


class Robot:
    """A serial arm described by a standard-DH table and the task rows it controls.

    ``base`` (4×4) places DH frame 0 in the robot's base frame and ``tool`` (4×4) the tool in the
    last DH frame (identity by default; a URDF robot's conversion sets them): poses and the
    Jacobian are of the tool, in the base frame. Build one with :func:`load_robot` (a bundled
    name or a path to a YAML or URDF file) or :meth:`Robot.from_yaml_text`.
    """

    def __init__(self, name: str, joints: list[Joint], task: list[str], *, home=None,
                 length_unit: str = "m", description: str = "", source_text: str = "", base=None, tool=None):
        if not joints:
            raise IkpipeError(f"robot {name!r} has no joints; list at least one under 'joints:'")
        self.name = name
        self.joints = tuple(joints)
        self.task = tuple(task)
        self.length_unit = length_unit
        self.description = description
        self.source_text = source_text
        self.source_path: Path | None = None   # the robot file read, when not a bundled robot
        self.task_index = np.array([TASK_ROWS.index(row) for row in self.task])
        self.lower = np.array([j.lower for j in joints], dtype=np.float64)
        self.upper = np.array([j.upper for j in joints], dtype=np.float64)
        self.continuous = np.array([j.continuous for j in joints])
        self.home = np.zeros(self.dof) if home is None else np.asarray(home, dtype=np.float64)
        self.base = np.eye(4) if base is None else np.array(base, dtype=np.float64)
        self.tool = np.eye(4) if tool is None else np.array(tool, dtype=np.float64)
        # an identity tool is skipped: the bundled robots' arithmetic stays exactly the DH chain's
        self._tool = None if np.array_equal(self.tool, np.eye(4)) else self.tool

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_yaml_text(cls, text: str, source: str = "<robot file>") -> "Robot":
        """Parse and validate a robot file (fields: see :func:`_robot_from_spec`; the format is described
        in docs/architecture.md); errors name the field and the fix."""
        return _robot_from_spec(load_yaml(text, source), source, text)

    # -- sizes ----------------------------------------------------------------------
    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def task_dim(self) -> int:
        return len(self.task)

    @property
    def label_dim(self) -> int:
        """Number of J† elements a model predicts: dof · task."""
        return self.dof * self.task_dim

    @property
    def kinematics_hash(self) -> str:
        """SHA-256 (hex) of the kinematic model: every joint's kind, DH numbers, limits and
        continuity, the task rows, the length unit, the home configuration and the base and tool
        transforms (entered only when not the identity, so robots without them keep their hash).
        The name, the description, comments and layout of the robot file do not enter it, so it
        identifies what a dataset or model was made for."""
        def exact(x) -> str:
            return float(x + 0.0).hex()   # exact, and -0.0 counts as 0.0
        doc = {"length_unit": self.length_unit, "task": list(self.task), "home": [exact(v) for v in self.home],
               "joints": [[j.kind, *(exact(getattr(j, k)) for k in ("a", "alpha", "d", "theta", "offset",
                                                                    "lower", "upper")), bool(j.continuous)]
                          for j in self.joints]}
        for key, t in (("base", self.base), ("tool", self.tool)):
            if not np.array_equal(t, np.eye(4)):
                doc[key] = [exact(v) for v in t[:3].ravel()]
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode("utf-8")).hexdigest()

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, dof={self.dof}, task={list(self.task)}, unit={self.length_unit})"

    # -- input checking ---------------------------------------------------------------
    def as_batch(self, q) -> np.ndarray:
        """Return ``q`` as a float64 ``(N, dof)`` array (a single ``(dof,)`` becomes N = 1)."""
        return joint_batch(q, self.dof, self.name)

    # -- kinematics -------------------------------------------------------------------
    def frames(self, q) -> np.ndarray:
        """All joint frames T_0^0, T_1^0, …, T_n^0 (eq. 2.7) in the base frame: T_0^0 is the base
        transform (I for a DH robot file without one), T_n^0 carries the tool transform (so it is the
        pose :meth:`fk` returns).

        q ``(N, dof)`` → ``(N, dof+1, 4, 4)``.
        """
        q = self.as_batch(q)
        out = np.empty((len(q), self.dof + 1, 4, 4))

        def work(sl):
            rot, pos = self._chain_soa(q[sl].T)
            for k in range(self.dof + 1):
                _pose_from_soa(rot[k], pos[k], out[sl, k])

        _for_each_chunk(len(q), work)
        return out

    def fk(self, q) -> np.ndarray:
        """End-effector pose T_n^0 (eq. 2.8). q ``(N, dof)`` → ``(N, 4, 4)``."""
        q = self.as_batch(q)
        out = np.empty((len(q), 4, 4))
        if len(q) <= SMALL_BATCH:
            for k in range(len(q)):
                out[k] = self._one_chain(q[k])[0]
            return out

        def work(sl):
            rot, pos = self._chain_soa(q[sl].T)
            _pose_from_soa(rot[-1], pos[-1], out[sl])

        _for_each_chunk(len(q), work)
        return out

    def jacobian(self, q, *, full: bool = False) -> np.ndarray:
        """Geometric Jacobian (§2.4.1, eqs. 2.11–2.12) in the base frame.

        q ``(N, dof)`` → ``(N, task, dof)`` (the robot's task rows), or
        ``(N, 6, dof)`` with ``full=True``.
        """
        q = self.as_batch(q)
        rows = np.arange(6) if full else self.task_index
        out = np.empty((len(q), len(rows), self.dof))
        if len(q) <= SMALL_BATCH:
            for k in range(len(q)):
                out[k] = self._one_chain(q[k])[1][rows]
            return out

        def work(sl):
            rot, pos = self._chain_soa(q[sl].T)
            out[sl] = self._jacobian_soa(rot, pos)[rows].transpose(2, 0, 1)

        _for_each_chunk(len(q), work)
        return out

    def fk_jacobian_dls(self, q, damping: float):
        """Pose, task Jacobian and DLS pseudo-inverse in one pass (the labelling hot path).

        q ``(N, dof)`` → pose ``(N, 4, 4)``, jacobian ``(N, task, dof)``,
        pinv ``(N, dof, task)`` = Jᵀ(JJᵀ + λ²I)⁻¹ (eq. 2.24).
        """
        q = self.as_batch(q)
        check_damping(damping)
        n = len(q)
        pose = np.empty((n, 4, 4))
        jac_out = np.empty((n, self.task_dim, self.dof))
        pinv_out = np.empty((n, self.dof, self.task_dim))
        if n <= SMALL_BATCH:
            for k in range(n):
                pose[k], jac_out[k], pinv_out[k] = self._one_configuration(q[k], damping)
            return pose, jac_out, pinv_out

        def work(sl):
            rot, pos = self._chain_soa(q[sl].T)
            _pose_from_soa(rot[-1], pos[-1], pose[sl])
            jac = self._jacobian_soa(rot, pos)[self.task_index]
            jac_out[sl] = jac.transpose(2, 0, 1)
            pinv_out[sl] = _dls_soa(jac, damping).transpose(2, 0, 1)

        _for_each_chunk(n, work)
        return pose, jac_out, pinv_out

    def dls(self, q, damping: float) -> np.ndarray:
        """DLS pseudo-inverse of the task Jacobian at q: ``(N, dof)`` → ``(N, dof, task)``."""
        return self.fk_jacobian_dls(q, damping)[2]

    def _one_configuration(self, q: np.ndarray, damping: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose ``(4, 4)``, task Jacobian ``(task, dof)`` and DLS J† ``(dof, task)`` at one
        configuration ``q (dof,)`` (:meth:`_one_chain`, then :func:`_dls_one`)."""
        pose, full = self._one_chain(q)
        jac = full[self.task_index]
        return pose, jac, _dls_one(jac, damping)

    def _one_chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose ``(4, 4)`` and the full 6-row geometric Jacobian ``(6, dof)`` at one configuration
        ``q (dof,)``.

        The structure-of-arrays path's equations (eqs. 2.7, 2.11, 2.12) with the same operations
        and branches in the same order on Python floats, so the results are the same bits: per
        configuration several times faster than the vectorised path's fixed numpy overhead
        (bench/per_call.py).
        """
        (x0, y0, z0, p0), (x1, y1, z1, p1), (x2, y2, z2, p2) = self.base[:3].tolist()
        frames = []                                   # (z axis, origin) of the frame each joint moves about
        for joint, qi in zip(self.joints, q.tolist()):
            frames.append((z0, z1, z2, p0, p1, p2))
            if joint.revolute:
                theta, d = (qi + joint.offset if joint.offset else qi), joint.d
            else:
                theta, d = joint.theta, qi + joint.offset
            ct, st = math.cos(theta), math.sin(theta)
            ca, sa = _folded_cos_sin(joint.alpha)
            u0, u1, u2 = ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2
            x0, x1, x2 = ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2
            # the vectorised path's branches exactly, down to the sign of a zero
            zp0, zp1, zp2 = z0, z1, z2
            if sa == 0.0:
                if ca != 1.0:
                    u0, u1, u2, z0, z1, z2 = ca * u0, ca * u1, ca * u2, ca * z0, ca * z1, ca * z2
                y0, y1, y2 = u0, u1, u2
            elif ca == 0.0:
                y0, y1, y2, z0, z1, z2 = sa * z0, sa * z1, sa * z2, -sa * u0, -sa * u1, -sa * u2
            else:
                y0, y1, y2, z0, z1, z2 = (ca * u0 + sa * z0, ca * u1 + sa * z1, ca * u2 + sa * z2,
                                          ca * z0 - sa * u0, ca * z1 - sa * u1, ca * z2 - sa * u2)
            if joint.a:
                p0, p1, p2 = p0 + joint.a * x0, p1 + joint.a * x1, p2 + joint.a * x2
            if d or not joint.revolute:
                p0, p1, p2 = p0 + d * zp0, p1 + d * zp1, p2 + d * zp2
        if self._tool is not None:       # _chain_soa's tool step, term by term
            tool = self._tool.tolist()
            axes = ((x0, x1, x2), (y0, y1, y2), (z0, z1, z2))
            tip = [p0, p1, p2]
            new_axes = []
            for c in range(3):
                new_axes.append(tuple(axes[0][r] * tool[0][c] + axes[1][r] * tool[1][c] + axes[2][r] * tool[2][c]
                                      for r in range(3)))
                if tool[c][3]:
                    tip = [tip[r] + axes[c][r] * tool[c][3] for r in range(3)]
            (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = new_axes
            p0, p1, p2 = tip
        pose = np.array([[x0, y0, z0, p0], [x1, y1, z1, p1], [x2, y2, z2, p2], [0.0, 0.0, 0.0, 1.0]])
        columns = []
        for joint, (a0, a1, a2, o0, o1, o2) in zip(self.joints, frames):
            if joint.revolute:
                r0, r1, r2 = p0 - o0, p1 - o1, p2 - o2
                columns.append((a1 * r2 - a2 * r1, a2 * r0 - a0 * r2, a0 * r1 - a1 * r0, a0, a1, a2))
            else:
                columns.append((a0, a1, a2, 0.0, 0.0, 0.0))
        return pose, np.array(columns).T

    # -- structure-of-arrays core ---------------------------------------------------------
    def _chain_soa(self, qt: np.ndarray):
        """Frames for a chunk. qt ``(dof, M)`` → rot ``(dof+1, 3, 3, M)``, pos ``(dof+1, 3, M)``.

        rot[k, :, c] is column c (x, y or z axis) of frame k in base coordinates; frame 0 is the
        base transform, frame dof the tool's.
        """
        m = qt.shape[1]
        rot = np.empty((self.dof + 1, 3, 3, m))
        pos = np.empty((self.dof + 1, 3, m))
        rot[0] = self.base[:3, :3, None]
        pos[0] = self.base[:3, 3, None]
        for i, joint in enumerate(self.joints):
            if joint.revolute:
                theta = qt[i] + joint.offset if joint.offset else qt[i]
                ct, st = np.cos(theta), np.sin(theta)
                d = joint.d
            else:
                ct, st = math.cos(joint.theta), math.sin(joint.theta)
                d = qt[i] + joint.offset
            ca, sa = _folded_cos_sin(joint.alpha)
            x_prev, y_prev, z_prev = rot[i, :, 0], rot[i, :, 1], rot[i, :, 2]
            x_new, y_new, z_new = rot[i + 1, :, 0], rot[i + 1, :, 1], rot[i + 1, :, 2]
            # Columns of R_prev · Rz(θ) · Rx(α), written as a few vector ops each; DH
            # twists of 0 and ±90° drop their zero terms (constants folded).
            np.multiply(ct, x_prev, out=x_new)
            x_new += st * y_prev
            u = ct * y_prev
            u -= st * x_prev
            if sa == 0.0:
                np.multiply(ca, u, out=y_new) if ca != 1.0 else np.copyto(y_new, u)
                np.multiply(ca, z_prev, out=z_new) if ca != 1.0 else np.copyto(z_new, z_prev)
            elif ca == 0.0:
                np.multiply(sa, z_prev, out=y_new)
                np.multiply(-sa, u, out=z_new)
            else:
                np.multiply(ca, u, out=y_new)
                y_new += sa * z_prev
                np.multiply(ca, z_prev, out=z_new)
                z_new -= sa * u
            np.copyto(pos[i + 1], pos[i])
            if joint.a:
                pos[i + 1] += joint.a * x_new
            if joint.revolute:
                if d:
                    pos[i + 1] += d * z_prev
            else:
                pos[i + 1] += d * z_prev
        if self._tool is not None:
            # the tool frame replaces frame n: the Jacobian needs frames 0..n-1 and the tool point
            last_rot = rot[-1].copy()
            for c in range(3):
                np.multiply(last_rot[:, 0], self._tool[0, c], out=rot[-1, :, c])
                rot[-1, :, c] += last_rot[:, 1] * self._tool[1, c]
                rot[-1, :, c] += last_rot[:, 2] * self._tool[2, c]
                if self._tool[c, 3]:
                    pos[-1] += last_rot[:, c] * self._tool[c, 3]
        return rot, pos

    def _jacobian_soa(self, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Full 6-row geometric Jacobian for a chunk: ``(6, dof, M)`` (eqs. 2.11, 2.12)."""
        m = rot.shape[-1]
        jac = np.zeros((6, self.dof, m))
        tip = pos[-1]
        for i, joint in enumerate(self.joints):
            z = rot[i, :, 2]
            if joint.revolute:
                r = tip - pos[i]
                jac[0, i] = z[1] * r[2] - z[2] * r[1]
                jac[1, i] = z[2] * r[0] - z[0] * r[2]
                jac[2, i] = z[0] * r[1] - z[1] * r[0]
                jac[3:, i] = z
            else:
                jac[:3, i] = z
        return jac


# -- inverses of §2.5 ------------------------------------------------------------------------

def dls(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares J† = Jᵀ(JJᵀ + λ²I)⁻¹ = (JᵀJ + λ²I)⁻¹Jᵀ (thesis §2.5.3, eq. 2.24).

    jacobian ``(N, m, n)`` → ``(N, n, m)``. Solved by a Cholesky factorisation of
    the smaller Gram matrix (m×m for a redundant arm, n×n otherwise). With
    ``damping = 0`` this is the exact right/left pseudo-inverse (eq. 2.14) and a
    singular Jacobian is an error: use :func:`pinv_svd` there.
    """
    jacobian = np.asarray(jacobian, dtype=np.float64)
    if jacobian.ndim != 3:
        raise IkpipeError(f"jacobian must have shape (N, m, n), got {jacobian.shape}")
    check_damping(damping)
    n_conf, m, n = jacobian.shape
    out = np.empty((n_conf, n, m))

    def work(sl):
        soa = np.ascontiguousarray(jacobian[sl].transpose(1, 2, 0))
        out[sl] = _dls_soa(soa, damping).transpose(2, 0, 1)

    _for_each_chunk(n_conf, work)
    return out


def pinv_svd(jacobian: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Exact pseudo-inverse by SVD, J† = V Σ† Uᵀ (thesis §2.5.2, eqs. 2.16–2.18).

    Singular values below ``rcond · σ_max`` count as zero (their 1/σ is replaced
    by 0, as eq. 2.17 prescribes). jacobian ``(N, m, n)`` → ``(N, n, m)``.
    """
    u, s, vt = np.linalg.svd(np.asarray(jacobian, dtype=np.float64), full_matrices=False)
    keep = s > rcond * s[:, :1]
    inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    return np.einsum("nia,ni,nbi->nab", vt, inv, u)


def pcr(jacobian: np.ndarray, max_condition: float) -> np.ndarray:
    """Principal component regression (thesis §2.5.2): the SVD pseudo-inverse with every
    singular value σ_i for which σ_max/σ_i exceeds ``max_condition`` dropped.

    jacobian ``(N, m, n)`` → ``(N, n, m)``.
    """
    if not max_condition >= 1.0:
        raise IkpipeError(f"max_condition must be >= 1, got {max_condition}")
    return pinv_svd(jacobian, rcond=1.0 / max_condition)


def singular_values(jacobian: np.ndarray) -> np.ndarray:
    """Singular values of J, descending: ``(N, m, n)`` → ``(N, min(m, n))``."""
    return np.linalg.svd(np.asarray(jacobian, dtype=np.float64), compute_uv=False)


def _folded_cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin of a constant DH angle with the 1e-17 residues of ±90°, 180° snapped to 0."""
    c, s = math.cos(angle), math.sin(angle)
    return (0.0 if abs(c) < 1e-15 else c), (0.0 if abs(s) < 1e-15 else s)


MAX_DAMPING = 1e6
"""Largest damping λ accepted (robot length unit): far beyond any useful value (J† ≈ Jᵀ/λ² there),
and small enough that λ² and the C export's constants stay finite."""


def check_damping(damping: float) -> None:
    """IkpipeError unless ``damping`` is a number in [0, :data:`MAX_DAMPING`]."""
    if isinstance(damping, bool) or not (isinstance(damping, (int, float)) and math.isfinite(damping)
                                         and 0 <= damping <= MAX_DAMPING):
        raise IkpipeError(f"damping λ must be a number from 0 to {MAX_DAMPING:g} (robot length unit), got {damping!r}")


def _dls_soa(jac: np.ndarray, damping: float) -> np.ndarray:
    """DLS on a structure-of-arrays chunk: J ``(m, n, M)`` → J† ``(n, m, M)``."""
    m, n = jac.shape[:2]
    lam2 = float(damping) ** 2
    if m <= n:
        # (JJᵀ + λ²I) X = J  ⇒  J† = Xᵀ
        return _cholesky_solve_soa(_gram_soa(jac, lam2), jac).transpose(1, 0, 2)
    # (JᵀJ + λ²I) J† = Jᵀ for an arm with fewer joints than task rows
    jac_t = np.ascontiguousarray(jac.transpose(1, 0, 2))
    return _cholesky_solve_soa(_gram_soa(jac_t, lam2), jac_t)


def _dls_one(jac: np.ndarray, damping: float) -> np.ndarray:
    """:func:`_dls_soa` for one Jacobian ``(m, n)`` → J† ``(n, m)``, on Python floats with the same
    operations in the same order (so a configuration's J† does not depend on its batch's size)."""
    m, n = jac.shape
    lam2 = float(damping) ** 2
    a = (jac if m <= n else jac.T).tolist()      # the smaller Gram matrix's factor, (k, r)
    k, r = len(a), len(a[0])
    gram = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            total = 0.0
            for u, v in zip(a[i], a[j]):
                total += u * v
            gram[i][j] = total
        gram[i][i] += lam2
    low = [[0.0] * k for _ in range(k)]
    inv_diag = [0.0] * k
    for j in range(k):
        pivot = gram[j][j]
        for t in range(j):
            pivot -= low[j][t] * low[j][t]
        if not pivot > 0:
            raise IkpipeError("J Jᵀ + λ²I is singular at 1 configuration(s); use a damping λ > 0 "
                              "(or the SVD pseudo-inverse) for configurations at or near a singularity")
        low[j][j] = math.sqrt(pivot)
        inv_diag[j] = 1.0 / low[j][j]
        for i in range(j + 1, k):
            acc = gram[i][j]
            for t in range(j):
                acc -= low[i][t] * low[j][t]
            low[i][j] = acc * inv_diag[j]
    y = [[0.0] * r for _ in range(k)]
    for i in range(k):
        for c in range(r):
            acc = a[i][c]
            for t in range(i):
                acc -= low[i][t] * y[t][c]
            y[i][c] = acc * inv_diag[i]
    x = [[0.0] * r for _ in range(k)]
    for i in reversed(range(k)):
        for c in range(r):
            acc = y[i][c]
            for t in range(i + 1, k):
                acc -= low[t][i] * x[t][c]
            x[i][c] = acc * inv_diag[i]
    out = np.array(x)
    return out.T if m <= n else out


def _gram_soa(a: np.ndarray, shift: float) -> np.ndarray:
    """A Aᵀ + shift·I for a chunk, a ``(k, r, M)`` → ``(k, k, M)`` (lower triangle filled only)."""
    k = a.shape[0]
    gram = np.empty((k, k, a.shape[2]))
    for i in range(k):
        for j in range(i + 1):
            np.einsum("rM,rM->M", a[i], a[j], out=gram[i, j])
        gram[i, i] += shift
    return gram


def _cholesky_solve_soa(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve G X = B for SPD G ``(k, k, M)`` (lower triangle read) and B ``(k, r, M)``
    by Cholesky, vectorised over M. The inner sums are explicit multiply-subtracts:
    for k <= 7 that is about twice as fast as einsum on these shapes."""
    k = gram.shape[0]
    low = np.empty_like(gram)
    inv_diag = np.empty((k, gram.shape[2]))
    for j in range(k):
        pivot = gram[j, j].copy()
        for t in range(j):
            pivot -= low[j, t] * low[j, t]
        if not np.all(pivot > 0):
            bad = int(np.count_nonzero(~(pivot > 0)))
            raise IkpipeError(
                f"J Jᵀ + λ²I is singular at {bad} configuration(s); use a damping λ > 0 "
                "(or the SVD pseudo-inverse) for configurations at or near a singularity")
        np.sqrt(pivot, out=low[j, j])
        np.divide(1.0, low[j, j], out=inv_diag[j])
        for i in range(j + 1, k):
            acc = gram[i, j].copy()
            for t in range(j):
                acc -= low[i, t] * low[j, t]
            np.multiply(acc, inv_diag[j], out=low[i, j])
    y = np.empty_like(rhs)
    for i in range(k):
        acc = rhs[i].copy()
        for t in range(i):
            acc -= low[i, t] * y[t]
        np.multiply(acc, inv_diag[i], out=y[i])
    x = np.empty_like(rhs)
    for i in reversed(range(k)):
        acc = y[i].copy()
        for t in range(i + 1, k):
            acc -= low[t, i] * x[t]
        np.multiply(acc, inv_diag[i], out=x[i])
    return x


def _pose_from_soa(rot: np.ndarray, pos: np.ndarray, out: np.ndarray) -> None:
    """Write one frame of a chunk, rot ``(3, 3, M)`` and pos ``(3, M)``, into out ``(M, 4, 4)``."""
    out[:, :3, :3] = rot.transpose(2, 0, 1)
    out[:, :3, 3] = pos.T
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0


# -- robot files ------------------------------------------------------------------------------

def bundled_robots() -> list[str]:
    """Names of the robot files shipped in ``ikpipe/robots``."""
    folder = resources.files("ikpipe") / "robots"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_robot(name_or_path: str | Path, *, base: str | None = None, tip: str | None = None, task=None,
               length_unit: str = "m", name: str | None = None) -> Robot:
    """Load a bundled robot by name (``planar3r``, ``titan2``, ``wam7``), a user's YAML file by path, or
    the serial chain of a URDF file (``.urdf``) from link ``base`` (default: the root link) to link
    ``tip`` (default: the only leaf link), with the task rows ``task`` (default all six) in
    ``length_unit`` (the URDF's metres converted; see :mod:`ikpipe.urdf`), named ``name`` (default
    the URDF's robot name)."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == ".urdf":
        if task is not None and (not isinstance(task, (list, tuple)) or not task):
            raise IkpipeError(f"task must be a non-empty list of rows from {list(TASK_ROWS)}, got {task!r}")
        for row in task or ():
            if row not in TASK_ROWS:
                raise IkpipeError(f"task row {row!r} is not one of {list(TASK_ROWS)}")
        if length_unit not in LENGTH_UNITS:
            raise IkpipeError(f"length_unit must be one of {', '.join(LENGTH_UNITS)}, got {length_unit!r}")
        robot = Robot.from_yaml_text(urdf_to_robot_yaml(path, base=base, tip=tip, task=task, length_unit=length_unit,
                                                        unit_m=LENGTH_UNITS[length_unit], name=name), f"URDF {path}")
        robot.source_path = path
        return robot
    if (base, tip, task, length_unit, name) != (None, None, None, "m", None):
        raise IkpipeError(f"robot {text!r}: base, tip, task, length_unit and name options apply to URDF files (.urdf) "
                          "only; a YAML robot file gives its task and unit itself")
    if path.suffix in (".yaml", ".yml") or path.exists() or "/" in text:
        missing = f"give a bundled name ({', '.join(bundled_robots())}) or a path to a YAML robot file"
        robot = Robot.from_yaml_text(read_yaml_text(path, "robot file", missing=missing), str(path))
        robot.source_path = path
        return robot
    known = bundled_robots()
    if text not in known:
        raise IkpipeError(f"unknown robot {text!r}; known robots: {', '.join(known)} "
                          "(or give a path to your own robot YAML file)")
    source = (resources.files("ikpipe") / "robots" / f"{text}.yaml").read_text(encoding="utf-8")
    return Robot.from_yaml_text(source, f"{text}.yaml")


LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "ft": 0.3048}
"""Length units a robot file may use, with their size in metres (for the magnitude check)."""

MAX_LENGTH_M = 100.0
"""Largest DH length (a, d, a prismatic offset or limit) a robot file may give, in metres."""

MAX_ANGLE_DEG = 720.0
"""Largest DH angle, joint limit or home angle a robot file may give, in degrees."""

NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")
"""A robot name: it names folders, MLflow experiments and artifact paths, so never a path."""

_TOP_KEYS = ("name", "description", "convention", "length_unit", "task", "home_deg", "base", "tool", "joints")
_TRANSFORM_KEYS = ("xyz", "rpy_deg")
_JOINT_KEYS = {"revolute": ("type", "a", "alpha_deg", "d", "offset_deg", "min_deg", "max_deg", "continuous"),
               "prismatic": ("type", "a", "alpha_deg", "theta_deg", "offset", "min", "max", "continuous")}


def _number(value, where: str, bound: float = math.inf, unit: str = "") -> float:
    """``value`` as a finite float with |value| <= ``bound`` (in ``unit``); IkpipeError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise IkpipeError(f"{where} must be a finite number, got {value!r}")
    number = float(value) if abs(value) < 1e308 else math.inf   # a huge int would overflow float()
    if not math.isfinite(number):
        raise IkpipeError(f"{where} must be a finite number, got {value!r}")
    if abs(number) > bound:
        raise IkpipeError(f"{where} = {value!r} is implausible (at most {bound:g} {unit} in size); "
                          "check the value and its unit")
    return number


def _unknown_keys(entry: dict, known, where: str) -> None:
    unknown = [k for k in entry if k not in known]
    if unknown:
        raise IkpipeError(f"{where}: unknown field {unknown[0]!r}; the fields are {', '.join(known)}")


def _robot_from_spec(spec, source: str, text: str) -> Robot:
    if not isinstance(spec, dict):
        raise IkpipeError(f"{source}: a robot file is a YAML mapping with name, task and joints")
    for key in ("name", "task", "joints"):
        if key not in spec:
            raise IkpipeError(f"{source}: missing field '{key}'")
    _unknown_keys(spec, _TOP_KEYS, source)
    name = spec["name"]
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise IkpipeError(f"{source}: 'name' must be a name such as planar3r (letters, digits, _ and -, starting "
                          f"with a letter, at most 64 characters), got {name!r}")
    description = spec.get("description", "")
    if not isinstance(description, str):
        raise IkpipeError(f"{source}: 'description' must be text, got a {type(description).__name__}")
    unit = spec.get("length_unit", "m")
    if not isinstance(unit, str) or unit not in LENGTH_UNITS:
        raise IkpipeError(f"{source}: 'length_unit' must be one of {', '.join(LENGTH_UNITS)}, got {unit!r}")
    max_length = MAX_LENGTH_M / LENGTH_UNITS[unit]
    convention = spec.get("convention", "standard-dh")
    if convention != "standard-dh":
        raise IkpipeError(f"{source}: convention {convention!r} is not supported; use 'standard-dh'")
    task = spec["task"]
    if not isinstance(task, list) or not task:
        raise IkpipeError(f"{source}: 'task' must be a non-empty list of rows from {list(TASK_ROWS)}")
    for row in task:
        if not isinstance(row, str) or row not in TASK_ROWS:
            raise IkpipeError(f"{source}: task row {row!r} is not one of {list(TASK_ROWS)}")
    if len(set(task)) != len(task):
        raise IkpipeError(f"{source}: task rows must not repeat, got {task}")
    task = [row for row in TASK_ROWS if row in task]  # canonical order: linear, then angular
    entries = spec["joints"]
    if not isinstance(entries, list) or not entries:
        raise IkpipeError(f"{source}: 'joints' must list at least one joint")
    joints = [_joint_from_entry(entry, f"{source}: joint {i + 1}", unit, max_length)
              for i, entry in enumerate(entries)]
    home = spec.get("home_deg")
    if home is not None:
        if not isinstance(home, list) or len(home) != len(joints):
            raise IkpipeError(f"{source}: 'home_deg' must list {len(joints)} values, one per joint")
        home = [_number(v, f"{source}: home_deg[{i}]", *((MAX_ANGLE_DEG, "degrees") if j.revolute else
                                                          (max_length, unit)))
                for i, (v, j) in enumerate(zip(home, joints))]
        home = [math.radians(v) if j.revolute else v for v, j in zip(home, joints)]
        for i, (v, j) in enumerate(zip(home, joints)):
            if not j.continuous and not (j.lower <= v <= j.upper):
                raise IkpipeError(f"{source}: home_deg[{i}] lies outside joint {i + 1}'s limits")
    frames = {key: _transform_from_entry(spec[key], f"{source}: {key}", unit, max_length)
              for key in ("base", "tool") if key in spec}
    robot = Robot(name, joints, task, home=home, length_unit=unit, description=description, source_text=text,
                  **frames)
    _check_task_reachable(robot, source)
    return robot


RANK_PROBES = 16
"""Seeded configurations at which a robot's Jacobian must reach full task rank at least once."""


def _check_task_reachable(robot: Robot, source: str) -> None:
    """IkpipeError when J has rank < min(task, dof) at every one of :data:`RANK_PROBES` seeded
    configurations in the limits: zero links, or a task row no joint moves (z of a planar arm).
    Such a robot's labels would be all zero or its DLS ill-posed everywhere."""
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (RANK_PROBES, robot.dof))
    sigma = singular_values(robot.jacobian(q))
    if np.all(sigma[:, -1] <= 1e-9 * np.maximum(sigma[:, 0], np.finfo(float).tiny)):
        raise IkpipeError(f"{source}: the joints cannot move the tool along every task row {list(robot.task)} "
                          f"anywhere (the Jacobian is rank-deficient at all {RANK_PROBES} probed configurations); "
                          "check the link lengths and drop the task rows no joint moves")


def _transform_from_entry(entry, where: str, unit: str, max_length: float) -> np.ndarray:
    """A ``base``/``tool`` field, {xyz: [x, y, z], rpy_deg: [roll, pitch, yaw]} (the URDF origin's
    convention: R = Rz(yaw)·Ry(pitch)·Rx(roll)), as a 4×4 transform."""
    if not isinstance(entry, dict):
        raise IkpipeError(f"{where} must be a mapping {{xyz: [x, y, z], rpy_deg: [roll, pitch, yaw]}}")
    _unknown_keys(entry, _TRANSFORM_KEYS, where)
    values = []
    for key, bound in (("xyz", (max_length, unit)), ("rpy_deg", (MAX_ANGLE_DEG, "degrees"))):
        vector = entry.get(key, [0, 0, 0])
        if not isinstance(vector, list) or len(vector) != 3:
            raise IkpipeError(f"{where}: '{key}' must list 3 numbers, got {vector!r}")
        values.append([_number(v, f"{where}: {key}[{i}]", *bound) for i, v in enumerate(vector)])
    return transform(values[0], [math.radians(v) for v in values[1]])


def _joint_from_entry(entry, where: str, unit: str, max_length: float) -> Joint:
    if not isinstance(entry, dict):
        raise IkpipeError(f"{where}: each joint is a mapping such as {{type: revolute, a: 1, alpha_deg: 0, ...}}")
    kind = entry.get("type", "revolute")
    if not isinstance(kind, str) or kind not in _JOINT_KEYS:
        raise IkpipeError(f"{where}: unknown joint type {kind!r}; use 'revolute' or 'prismatic'")
    _unknown_keys(entry, _JOINT_KEYS[kind], where)
    continuous = entry.get("continuous", False)
    if not isinstance(continuous, bool):
        raise IkpipeError(f"{where}: 'continuous' must be true or false (unquoted), got {continuous!r}")

    def field(key: str, default=None) -> float:
        if key not in entry:
            if default is None:
                raise IkpipeError(f"{where}: missing field '{key}'")
            return default
        bound = (MAX_ANGLE_DEG, "degrees") if key.endswith("_deg") else (max_length, unit)
        return _number(entry[key], f"{where}: '{key}'", *bound)

    a = field("a")
    alpha = math.radians(field("alpha_deg"))
    if kind == "revolute":
        d = field("d")
        offset = math.radians(field("offset_deg", 0.0))
        theta = 0.0
        default_limit = 180.0 if continuous else None
        lower = math.radians(field("min_deg", None if default_limit is None else -default_limit))
        upper = math.radians(field("max_deg", default_limit))
    else:
        theta = math.radians(field("theta_deg"))
        offset = field("offset", 0.0)
        d = 0.0
        if continuous:
            raise IkpipeError(f"{where}: a prismatic joint cannot be continuous")
        lower, upper = field("min"), field("max")
    if not lower < upper:
        raise IkpipeError(f"{where}: the minimum must be below the maximum")
    return Joint(kind, a, alpha, d, theta, offset, lower, upper, continuous)


def invariant_joints(robot: Robot, q: np.ndarray, *, seed: int = 0, rtol: float = 1e-9) -> list[int]:
    """Joints whose value the task Jacobian — and so every pseudo-inverse of it — does not depend on.

    Detected numerically: at configurations ``q (N, dof)`` (e.g. a training split), joint j is
    invariant when replacing q_j by seeded uniform values within its limits changes no element
    of J by more than ``rtol`` · max(1, max|J|). The Titan II's roll joint is one (its axis holds
    the TCP, and the base-frame Jacobian is blind to a rotation about the last axis); a planar
    arm has none. Returns 0-based joint indices.
    """
    q = robot.as_batch(q)
    rng = np.random.default_rng(seed)
    jac = robot.jacobian(q)
    scale = np.maximum(1.0, np.max(np.abs(jac), axis=(1, 2)))
    out = []
    for j in range(robot.dof):
        moved = q.copy()
        moved[:, j] = rng.uniform(robot.lower[j], robot.upper[j], len(q))
        change = np.max(np.abs(robot.jacobian(moved) - jac), axis=(1, 2)) / scale
        # a configuration whose new value is its own (the sampler's stream drawn again with the same
        # seed) shows nothing: a joint moved in none is not found invariant
        tried = moved[:, j] != q[:, j]
        if tried.any() and np.all(change[tried] <= rtol):
            out.append(j)
    return out
