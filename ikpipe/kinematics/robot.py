"""The serial arm: batched DH forward kinematics (thesis §2.3) and the geometric Jacobian (§2.4.1)
in float64, with the DLS J† in the same pass for labelling.

Shapes are batched first: q ``(N, dof)``, pose ``(N, 4, 4)``, frames ``(N, dof+1, 4, 4)``, Jacobian
``(N, task, dof)`` restricted to the robot's task rows, pseudo-inverse ``(N, dof, task)``. Angles are
radians, lengths the robot file's unit. Large batches take the structure-of-arrays path
(:mod:`~ikpipe.kinematics.soa`); a batch of a few configurations (a controller's one per call) takes
a per-configuration path (:data:`SMALL_BATCH`) that gives the same bits.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from ..errors import IkpipeError
from ..yamlio import load_yaml
from .inverses import check_damping, singular_values
from .robotfile import TASK_ROWS, Joint, robot_fields
from .soa import dls_one, dls_soa, for_each_chunk, pose_from_soa

SMALL_BATCH = 4
"""Batches of at most this many configurations take the per-configuration path in ``fk``,
``jacobian`` and ``fk_jacobian_dls`` (:meth:`Robot._one_chain`): plain float arithmetic, without the structure-of-
arrays path's ~400 numpy calls per batch, which cost ~0.5 ms however few configurations
there are. That is a controller's one-configuration-per-call J† (thesis Table 6-4)."""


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
        """Parse and validate a robot file (fields: see :func:`~ikpipe.kinematics.robotfile.robot_fields`;
        the format is described in docs/architecture.md); errors name the field and the fix."""
        robot = cls(**robot_fields(load_yaml(text, source), source), source_text=text)
        _check_task_reachable(robot, source)
        return robot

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
                pose_from_soa(rot[k], pos[k], out[sl, k])

        for_each_chunk(len(q), work)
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
            pose_from_soa(rot[-1], pos[-1], out[sl])

        for_each_chunk(len(q), work)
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

        for_each_chunk(len(q), work)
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
            pose_from_soa(rot[-1], pos[-1], pose[sl])
            jac = self._jacobian_soa(rot, pos)[self.task_index]
            jac_out[sl] = jac.transpose(2, 0, 1)
            pinv_out[sl] = dls_soa(jac, damping).transpose(2, 0, 1)

        for_each_chunk(n, work)
        return pose, jac_out, pinv_out

    def dls(self, q, damping: float) -> np.ndarray:
        """DLS pseudo-inverse of the task Jacobian at q: ``(N, dof)`` → ``(N, dof, task)``."""
        return self.fk_jacobian_dls(q, damping)[2]

    def _one_configuration(self, q: np.ndarray, damping: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose ``(4, 4)``, task Jacobian ``(task, dof)`` and DLS J† ``(dof, task)`` at one
        configuration ``q (dof,)`` (:meth:`_one_chain`, then :func:`dls_one`)."""
        pose, full = self._one_chain(q)
        jac = full[self.task_index]
        return pose, jac, dls_one(jac, damping)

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
            ca, sa = folded_cos_sin(joint.alpha)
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
            ca, sa = folded_cos_sin(joint.alpha)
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


def folded_cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin of a constant DH angle with the 1e-17 residues of ±90°, 180° snapped to 0."""
    c, s = math.cos(angle), math.sin(angle)
    return (0.0 if abs(c) < 1e-15 else c), (0.0 if abs(s) < 1e-15 else s)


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
