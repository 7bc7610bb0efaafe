"""The model interface every family implements, and the plumbing they share.

A model learns q ↦ J†(q) (thesis §5.3, §6.3.1): input joint values ``q (N, dof)``,
output the DLS pseudo-inverse flattened row-major ``y (N, dof*task)``, element
``r*task + c`` being J†[r, c]. :class:`Model` handles everything that is not the
family's own regression:

- input features: joint angles as in the thesis, or sin/cos of revolute angles, of the
  joints J† depends on (``input_joints_``: q₁ is left out with base_rotation, and joints
  the Jacobian is invariant to are detected and left out, such as the Titan II's roll);
- base-joint equivariance (``base_rotation``): J†(q) = J†(q with q₁=0)·R(q₁)ᵀ with
  R = blockdiag(Rz(q₁)) over the task rows, so the regressor sees q₂…qₙ only;
- output groups: which J† elements each sub-model learns (thesis Figure 6-17:
  the Titan II used four networks, columns 1–3, 4, 5 and 6);
- MATLAB ``mapminmax`` normalisation of inputs and of each group's outputs to [−1, 1];
- the working region of the training data (:mod:`ikpipe.region`), whose
  :meth:`Model.region_status` tells when a configuration lies outside it;
- save/load as ``model.json`` + ``arrays.npz`` (no pickle) with the dataset hash.

A family subclasses :class:`Model`, decorates itself with :func:`register_family`,
declares ``family`` and ``hyper_defaults``, and implements three hooks on
normalised arrays::

    _check_family_hyper(self) -> None                       # raise IkpipeError on bad values
    _fit_core(self, x, y, *, val, callback, seed, group) -> (state: dict, info: dict)
    _predict_core(self, state, x) -> y

``state`` holds the group's learned arrays (numpy arrays, lists of arrays, or
JSON-able scalars/lists); it is stored per group in ``self.submodels_`` together
with the normalisation (``x_min x_max y_min y_max``) and ``outputs``.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np

from .. import __version__
from ..errors import IkpipeError
from ..kinematics import Robot, invariant_joints, joint_batch
from ..region import Region, full_region
from ..fileio import atomic_output, ensure_writable_dir, write_json_atomic

MODEL_FORMAT = "ikpipe-model"
MODEL_FORMAT_VERSION = 2
FEATURES = ("angles", "sincos", "jacobian")
COMMON_DEFAULTS: dict[str, Any] = {
    "features": "angles",      # "angles" (thesis §6.2.1), "sincos", or "jacobian" (Figure 5-4)
    "base_rotation": False,    # learn on q2..qn and apply the exact base-joint rotation
    "groups": None,            # list of lists of flattened J† element indices (0-based)
    "group_columns": None,     # or: list of lists of 1-based J† column numbers (Figure 6-17)
    "drop_invariant_inputs": True,   # leave out joints J† does not depend on (kinematics.invariant_joints)
    "seed": 0,
}

FAMILIES: dict[str, type] = {}
"""Registry family name → class, filled by :func:`register_family`."""

Callback = Callable[[int, dict], None]


def register_family(cls: type) -> type:
    """Class decorator: add a :class:`Model` subclass to :data:`FAMILIES` under ``cls.family``."""
    FAMILIES[cls.family] = cls
    return cls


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


def mapminmax(x: np.ndarray, x_min: np.ndarray, x_max: np.ndarray) -> np.ndarray:
    """x_n = 2(x − x_min)/(x_max − x_min) − 1, column-wise; ``x (N, d)``."""
    return 2.0 * (x - x_min) / (x_max - x_min) - 1.0


def mapminmax_reverse(y_n: np.ndarray, y_min: np.ndarray, y_max: np.ndarray) -> np.ndarray:
    """y = (y_n + 1)(y_max − y_min)/2 + y_min, the inverse of :func:`mapminmax`."""
    return (y_n + 1.0) * (y_max - y_min) / 2.0 + y_min


# -- output groups ----------------------------------------------------------------------------------

def groups_from_columns(cols, dof: int, task: int) -> list[list[int]]:
    """Element groups from lists of 1-based J† column numbers (thesis Figure 6-17).

    ``cols`` e.g. ``[[1, 2, 3], [4], [5], [6]]`` for the Titan II; each group gets
    every element ``r*task + (c-1)`` of its columns, sorted. The columns must cover
    1..task exactly once.
    """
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

def task_rotation(task: tuple[str, ...], q1: np.ndarray) -> np.ndarray:
    """blockdiag(Rz(q₁)) restricted to the task rows: ``(N, task, task)``.

    Rows x, y (and wx, wy) rotate about the base z axis; z and wz are fixed.
    """
    m = len(task)
    c, s = np.cos(q1), np.sin(q1)
    rot = np.zeros((len(q1), m, m))
    rot[:, range(m), range(m)] = 1.0
    for a, b in (("x", "y"), ("wx", "wy")):
        if a in task:
            i, j = task.index(a), task.index(b)
            rot[:, i, i], rot[:, i, j], rot[:, j, i], rot[:, j, j] = c, -s, s, c
    return rot


def check_base_rotation(task: tuple[str, ...], first_revolute: bool) -> None:
    """Raise IkpipeError unless the base-rotation identity applies (DESIGN.md "Facts")."""
    if not first_revolute:
        raise IkpipeError("base_rotation needs a revolute first joint (rotating about the base z axis); "
                          "set base_rotation: false")
    for a, b in (("x", "y"), ("wx", "wy")):
        if (a in task) != (b in task):
            raise IkpipeError(f"base_rotation needs task rows {a} and {b} together (task is {list(task)}); "
                              "set base_rotation: false")


# -- npz without pickle, byte-stable ------------------------------------------------------------------

def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an uncompressed .npz readable by ``np.load`` with fixed timestamps (stable bytes)."""
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0)), buf.getvalue())


def _split_state(prefix: str, state: dict) -> tuple[dict, dict]:
    """Split a group state into JSON parts and npz arrays (lists of arrays become indexed keys)."""
    meta, arrays = {}, {}
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            arrays[f"{prefix}{key}"] = value
            meta[key] = {"array": f"{prefix}{key}"}
        elif isinstance(value, (list, tuple)) and value and all(isinstance(v, np.ndarray) for v in value):
            names = [f"{prefix}{key}.{i}" for i in range(len(value))]
            arrays.update(zip(names, value))
            meta[key] = {"arrays": names}
        else:
            meta[key] = {"value": _jsonable(value)}
    return meta, arrays


def _join_state(meta: dict, arrays) -> dict:
    state = {}
    for key, ref in meta.items():
        if "array" in ref:
            state[key] = arrays[ref["array"]]
        elif "arrays" in ref:
            state[key] = [arrays[name] for name in ref["arrays"]]
        else:
            state[key] = ref["value"]
    return state


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


# -- the base class --------------------------------------------------------------------------------

class Model:
    """Base of every family (protocol in DESIGN.md "Model interface").

    ``__init__(**hyper)`` only stores; :meth:`check_hyper` validates (``fit`` calls
    it, and the CLI calls it before creating an MLflow run). Fitted attributes end
    in ``_``: ``robot_name_ dof_ task_dim_ task_ revolute_ features_ base_rotation_
    invariant_joints_ input_joints_ groups_ dataset_hash_ submodels_ fit_info_ robot_``
    (the training Robot, None when fitted without one) ``feature_robot_`` (the Robot whose
    Jacobian is the input with features "jacobian", else None) and ``region_`` (the
    training data's :class:`ikpipe.region.Region`, None without a robot).
    """

    family: ClassVar[str] = ""
    hyper_defaults: ClassVar[dict[str, Any]] = {}
    normalise_inputs: ClassVar[bool] = True    # False: stored range (−1, 1) makes mapminmax the identity
    normalise_outputs: ClassVar[bool] = True

    def __init__(self, **hyper):
        known = {**COMMON_DEFAULTS, **self.hyper_defaults}
        unknown = sorted(set(hyper) - set(known))
        if unknown:
            raise IkpipeError(f"{self.family}: unknown hyper-parameter(s) {', '.join(unknown)}; "
                              f"known: {', '.join(sorted(known))}")
        self.hyper = {**known, **hyper}

    # -- validation ------------------------------------------------------------------------------
    def check_hyper(self, dof: int | None = None, task_dim: int | None = None, robot=None) -> None:
        """Raise IkpipeError on invalid hyper-parameters (groups checked when sizes are given;
        with ``robot`` also whether base_rotation applies to it)."""
        h = self.hyper
        if robot is not None:
            dof, task_dim = robot.dof, robot.task_dim
            if h["base_rotation"] is True:
                check_base_rotation(tuple(robot.task), robot.joints[0].revolute)
        if h["features"] not in FEATURES:
            raise IkpipeError(f"features must be one of {', '.join(FEATURES)}, got {h['features']!r}")
        if h["features"] == "jacobian" and h["base_rotation"] is True:
            raise IkpipeError("base_rotation applies to joint-value features; with features: jacobian "
                              "set base_rotation: false")
        if not isinstance(h["base_rotation"], bool):
            raise IkpipeError(f"base_rotation must be true or false, got {h['base_rotation']!r}")
        if isinstance(h["seed"], bool) or not isinstance(h["seed"], (int, np.integer)) or h["seed"] < 0:
            raise IkpipeError(f"seed must be a non-negative integer, got {h['seed']!r}")
        if h["groups"] is not None and h["group_columns"] is not None:
            raise IkpipeError("give either groups (element indices) or group_columns (J† columns), not both")
        if dof is not None and task_dim is not None:
            self.resolve_groups(dof, task_dim)
        self._check_family_hyper()

    def _check_family_hyper(self) -> None:
        """Family hook: raise IkpipeError on invalid family hyper-parameters."""

    def resolve_groups(self, dof: int, task_dim: int) -> list[list[int]]:
        """Element groups from ``groups`` / ``group_columns`` (default: one group of all elements)."""
        h = self.hyper
        if h["group_columns"] is not None:
            return groups_from_columns(h["group_columns"], dof, task_dim)
        if h["groups"] is not None:
            return check_groups(h["groups"], dof * task_dim)
        return [list(range(dof * task_dim))]

    # -- features ---------------------------------------------------------------------------------
    def input_features(self, q: np.ndarray) -> np.ndarray:
        """Regressor input ``(N, n_in)`` from ``q (N, dof)``: the joints of ``input_joints_``
        (q₁ dropped with base_rotation, invariant joints dropped), angles as they are, or (sincos) sin and cos of each revolute angle (prismatic kept),
        or (jacobian, thesis §5.2 Figure 5-4) the task-row Jacobian J(q) of the training
        robot flattened row-major ``[task row][joint]`` (n_in = task·dof; J in the robot's
        length unit per radian)."""
        q = self._as_q(q)
        if self.features_ == "jacobian":
            return self.feature_robot_.jacobian(q).reshape(len(q), -1)
        if self.features_ == "angles":
            return q[:, self.input_joints_].copy()
        parts = []
        for j in self.input_joints_:
            if self.revolute_[j]:
                parts += [np.sin(q[:, j]), np.cos(q[:, j])]
            else:
                parts.append(q[:, j])
        return np.stack(parts, axis=1)

    def _as_q(self, q) -> np.ndarray:
        return joint_batch(q, self.dof_, self.family)

    # -- fit / predict --------------------------------------------------------------------------------
    def fit(self, q, y, *, val=None, callback: Callback | None = None, robot=None,
            dataset_hash: str | None = None, region=None) -> "Model":
        """Learn J† from ``q (N, dof)`` and ``y (N, dof*task)``; ``val = (q_val, y_val)`` optional.

        ``robot`` (a kinematics.Robot) gives the name, task rows and joint kinds; without
        it task_dim = y.shape[1] / dof and all joints count as revolute. ``callback(step,
        metrics)`` receives the family's progress; ``metrics["group"]`` is the group index.
        ``region`` (an :class:`ikpipe.region.Region`, with ``robot``) is where the data were
        drawn; default the robot's whole joint box.
        """
        q = np.asarray(q, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if q.ndim != 2 or y.ndim != 2 or len(q) != len(y) or len(q) == 0:
            raise IkpipeError(f"fit needs q (N, dof) and y (N, dof*task) with the same N > 0, "
                              f"got {q.shape} and {y.shape}")
        dof = q.shape[1]
        if robot is not None:
            if robot.dof != dof or robot.label_dim != y.shape[1]:
                raise IkpipeError(f"data shapes {q.shape}, {y.shape} do not match robot {robot.name} "
                                  f"(dof {robot.dof}, {robot.label_dim} J† elements)")
            task, revolute, name = tuple(robot.task), [j.revolute for j in robot.joints], robot.name
        else:
            if y.shape[1] % dof:
                raise IkpipeError(f"y has {y.shape[1]} columns, not a multiple of dof = {dof}")
            task, revolute, name = tuple(f"t{i}" for i in range(y.shape[1] // dof)), [True] * dof, ""
        if not (np.isfinite(q).all() and np.isfinite(y).all()):
            raise IkpipeError("training data contain NaN or infinite values; regenerate the dataset")
        self.check_hyper(dof, len(task), robot)
        if self.hyper["base_rotation"] and robot is None:
            raise IkpipeError("base_rotation needs the robot (its task rows); pass robot=")
        if not isinstance(self.hyper["drop_invariant_inputs"], bool):
            raise IkpipeError(f"drop_invariant_inputs must be true or false, got {self.hyper['drop_invariant_inputs']!r}")
        if self.hyper["features"] == "jacobian" and robot is None:
            raise IkpipeError("features: jacobian needs the robot (its kinematics); pass robot=")
        self.feature_robot_ = robot if self.hyper["features"] == "jacobian" else None
        self.robot_ = robot
        self.region_ = None if robot is None else (region if region is not None else full_region(robot))
        self.robot_name_, self.dof_, self.task_dim_, self.task_ = name, dof, len(task), list(task)
        self.revolute_ = revolute
        self.features_, self.base_rotation_ = self.hyper["features"], self.hyper["base_rotation"]
        detect = robot is not None and self.features_ != "jacobian" and self.hyper["drop_invariant_inputs"]
        self.invariant_joints_ = invariant_joints(robot, q, seed=int(self.hyper["seed"])) if detect else []
        self.input_joints_ = [j for j in range(1 if self.base_rotation_ else 0, dof)
                              if j not in self.invariant_joints_]
        self.groups_ = self.resolve_groups(dof, len(task))
        self.dataset_hash_ = dataset_hash
        x, y = self.input_features(q), self._to_regressor_labels(q, y)
        if val is not None:
            qv = self._as_q(val[0])
            xv, yv = self.input_features(qv), self._to_regressor_labels(qv, np.asarray(val[1], np.float64))
        x_min, x_max = minmax_range(x) if self.normalise_inputs else _identity_range(x.shape[1])
        xn = mapminmax(x, x_min, x_max)
        xvn = mapminmax(xv, x_min, x_max) if val is not None else None
        self.submodels_, self.fit_info_ = [], []
        for g, outputs in enumerate(self.groups_):
            yg = y[:, outputs]
            y_min, y_max = minmax_range(yg) if self.normalise_outputs else _identity_range(len(outputs))
            vg = None if val is None else (xvn, mapminmax(yv[:, outputs], y_min, y_max))
            cb = None if callback is None else _group_callback(callback, g)
            state, info = self._fit_core(xn, mapminmax(yg, y_min, y_max), val=vg, callback=cb,
                                         seed=int(self.hyper["seed"]) + g, group=g)
            self.submodels_.append({**state, "x_min": x_min, "x_max": x_max, "y_min": y_min, "y_max": y_max,
                                    "outputs": list(outputs)})
            self.fit_info_.append(info)
        return self

    def _to_regressor_labels(self, q: np.ndarray, y: np.ndarray) -> np.ndarray:
        """With base_rotation the regressor learns J†(q₁=0) = J†(q)·R(q₁)."""
        if not self.base_rotation_:
            return y
        pinv = y.reshape(len(q), self.dof_, self.task_dim_)
        return (pinv @ task_rotation(tuple(self.task_), q[:, 0])).reshape(len(q), -1)

    def predict(self, q) -> np.ndarray:
        """J† estimate flattened ``(N, dof*task)`` float64 for ``q (N, dof)``."""
        self._check_fitted()
        q = self._as_q(q)
        x = self.input_features(q)
        out = np.empty((len(q), self.dof_ * self.task_dim_))
        for sub in self.submodels_:
            yn = self._predict_core(sub, mapminmax(x, sub["x_min"], sub["x_max"]))
            out[:, sub["outputs"]] = mapminmax_reverse(yn, sub["y_min"], sub["y_max"])
        if self.base_rotation_:
            pinv = out.reshape(len(q), self.dof_, self.task_dim_)
            out = (pinv @ task_rotation(tuple(self.task_), q[:, 0]).transpose(0, 2, 1)).reshape(len(q), -1)
        return out

    def region_status(self, q) -> np.ndarray:
        """Extrapolation guard ``(N,)`` for q ``(N, dof)``: 0 inside the training region, else the
        bits of :data:`ikpipe.region.OUTSIDE_JOINT_BOX` / ``OUTSIDE_TASK_REGION`` (the codes the
        C export's ``PREFIX_pinv`` returns). A model fitted without a robot knows no region: 0."""
        self._check_fitted()
        q = self._as_q(q)
        if self.region_ is None:
            return np.zeros(len(q), dtype=np.int64)
        return self.region_.status(self.robot_, q)

    def predict_pinv(self, q) -> np.ndarray:
        """J† estimate ``(N, dof, task)``."""
        return self.predict(q).reshape(-1, self.dof_, self.task_dim_)

    def _check_fitted(self) -> None:
        if not hasattr(self, "submodels_"):
            raise IkpipeError(f"{self.family} model is not trained; call fit or load a saved model")

    # -- family hooks ------------------------------------------------------------------------------------
    def _fit_core(self, x: np.ndarray, y: np.ndarray, *, val, callback, seed: int, group: int):
        """Fit one group on normalised ``x (N, n_in)``, ``y (N, n_out)``; return (state, info)."""
        raise NotImplementedError

    def _predict_core(self, state: dict, x: np.ndarray) -> np.ndarray:
        """Normalised ``x (N, n_in)`` → normalised ``y (N, n_out)`` for one group's ``state``."""
        raise NotImplementedError

    # -- persistence ----------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write ``path/model.json`` and ``path/arrays.npz`` (atomically; other files are kept)."""
        self._check_fitted()
        folder = ensure_writable_dir(Path(path))
        arrays, subs = {}, []
        for g, sub in enumerate(self.submodels_):
            meta, arr = _split_state(f"g{g}.", sub)
            subs.append(meta)
            arrays.update(arr)
        doc = {
            "format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "family": self.family,
            "hyper": _jsonable(self.hyper), "robot": self.robot_name_, "dof": self.dof_,
            "task_dim": self.task_dim_, "task": self.task_, "revolute": self.revolute_,
            "features": self.features_, "base_rotation": self.base_rotation_, "groups": self.groups_,
            "invariant_joints": self.invariant_joints_, "input_joints": self.input_joints_,
            "region": None if self.region_ is None else self.region_.to_dict(),
            "dataset_hash": self.dataset_hash_, "ikpipe_version": __version__, "numpy_version": np.__version__,
            "submodels": subs, "fit_info": _jsonable(self.fit_info_),
        }
        if self.robot_ is not None:   # the kinematics of the region guard and of jacobian features
            doc["robot_yaml"] = self.robot_.source_text
        write_npz(folder / "arrays.npz", arrays)
        write_json_atomic(folder / "model.json", doc)

    @classmethod
    def load(cls, path) -> "Model":
        """Read a folder written by :meth:`save` (no pickle)."""
        doc = read_model_json(path)
        if doc["family"] != cls.family:
            raise IkpipeError(f"{path} holds a {doc['family']!r} model, not {cls.family!r}; use models.load_model")
        try:
            with np.load(Path(path) / "arrays.npz", allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
            model = cls(**doc["hyper"])
            model.robot_name_, model.dof_, model.task_dim_ = doc["robot"], doc["dof"], doc["task_dim"]
            model.task_, model.revolute_ = list(doc["task"]), list(doc["revolute"])
            model.features_, model.base_rotation_ = doc["features"], doc["base_rotation"]
            model.groups_, model.dataset_hash_ = doc["groups"], doc["dataset_hash"]
            model.submodels_ = [_join_state(meta, arrays) for meta in doc["submodels"]]
            model.fit_info_ = doc.get("fit_info", [])
            model.invariant_joints_ = [int(j) for j in doc.get("invariant_joints", [])]
            model.input_joints_ = [int(j) for j in doc.get("input_joints", range(int(model.base_rotation_),
                                                                                 model.dof_))]
            model.robot_ = None
            robot_yaml = doc.get("robot_yaml", doc.get("feature_robot_yaml"))   # the latter: format 1
            if robot_yaml is not None:
                model.robot_ = Robot.from_yaml_text(robot_yaml, f"{path}/model.json")
            model.feature_robot_ = model.robot_ if model.features_ == "jacobian" else None
            model.region_ = None
            if model.robot_ is not None:
                model.region_ = full_region(model.robot_) if doc.get("region") is None else Region.from_dict(
                    doc["region"])
        except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile) as exc:
            raise IkpipeError(f"model folder {path} is damaged ({exc}); retrain with ikpipe train") from exc
        return model


def read_model_json(path) -> dict:
    """Parse and sanity-check ``path/model.json``; IkpipeError if missing or not an ikpipe model."""
    file = Path(path) / "model.json"
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise IkpipeError(f"{file} does not exist; give a model folder written by ikpipe train") from exc
    except (OSError, ValueError) as exc:
        raise IkpipeError(f"{file} is not readable JSON ({exc}); retrain with ikpipe train") from exc
    if not isinstance(doc, dict) or doc.get("format") != MODEL_FORMAT or "family" not in doc:
        raise IkpipeError(f"{file} is not an ikpipe model file")
    if doc.get("format_version", 0) > MODEL_FORMAT_VERSION:
        raise IkpipeError(f"{file} has format version {doc['format_version']}; upgrade ikpipe to read it")
    return doc


def _identity_range(d: int) -> tuple[np.ndarray, np.ndarray]:
    return -np.ones(d), np.ones(d)


def _group_callback(callback: Callback, group: int) -> Callback:
    return lambda step, metrics: callback(step, {**metrics, "group": group})
