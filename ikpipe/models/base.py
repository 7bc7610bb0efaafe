"""The model interface every family implements, and the family registry.

A model learns q ↦ J†(q) (thesis §5.3, §6.3.1): input joint values ``q (N, dof)``,
output the DLS pseudo-inverse flattened row-major ``y (N, dof*task)``, element
``r*task + c`` being J†[r, c]. :class:`Model` handles everything that is not the
family's own regression, composing

- :mod:`.preprocessing`: input features (``input_joints_``: q₁ left out with
  base_rotation, joints J† is invariant to left out), base-joint equivariance
  (``base_rotation``, joint 1 about the base's +z or −z axis), output groups (thesis
  Figure 6-17) and MATLAB ``mapminmax`` normalisation of inputs and of each group's
  outputs to [−1, 1];
- the working region of the training data (:mod:`ikpipe.region`), whose
  :meth:`Model.region_status` tells when a configuration lies outside it;
- :mod:`.persistence`: save/load as ``model.json`` + ``arrays.npz`` (no pickle) with the
  dataset hash.

A family subclasses :class:`Model`, decorates itself with :func:`register_family`,
declares ``family`` and its ``Hyper`` (a :class:`.hyper.Hyper` subclass: the family's
hyper-parameters, typed and validated when the model is made), and implements two hooks on
normalised arrays (a third is optional)::

    _fit_core(self, x, y, *, val, callback, seed, group) -> (state: dict, info: dict)
    _predict_core(self, prepared, x) -> y
    _prepare_group(self, state) -> prepared                  # default: the state itself

``state`` holds the group's learned arrays (numpy arrays, lists of arrays, or
JSON-able scalars/lists); it is stored per group in ``self.submodels_`` together
with the normalisation (``x_min x_max y_min y_max``) and ``outputs``.
``_prepare_group`` derives, once per group when the model is fitted or loaded, what
``_predict_core`` evaluates, so that ``predict`` never changes the model.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np

from .. import __version__
from ..errors import IkpipeError
from ..fileio import ensure_writable_dir
from ..kinematics import Robot, joint_batch
from ..region import Region, full_region
from .hyper import Hyper, make_hyper
from .parallel import run_jobs
from .persistence import jsonable, join_groups, read_arrays, read_model_json, split_groups, write_model_folder
from .preprocessing import (apply_base_rotation, check_base_rotation, dls_cost_metric,
                            group_output_map, input_features, mapminmax, mapminmax_reverse, output_groups,
                            regressor_joints, remove_base_rotation, scaling_range, self_motion_penalty)

INPUT_PROBES = 16
"""Configurations :meth:`Model.input_count` tests the joints' invariance at."""

FAMILIES: dict[str, type] = {}
"""Registry family name → class, filled by :func:`register_family`."""

Callback = Callable[[int, dict], None]


def register_family(cls: type) -> type:
    """Class decorator: add a :class:`Model` subclass to :data:`FAMILIES` under ``cls.family``."""
    FAMILIES[cls.family] = cls
    return cls


# -- the base class --------------------------------------------------------------------------------

class Model:
    """Base of every family: ``fit``, ``predict`` (q ``(N, dof)`` → flattened J† ``(N, dof*task)``),
    ``region_status``, ``save``/``load``; a family supplies only its regressor.

    ``__init__(**hyper)`` validates the hyper-parameters into ``self.hyper`` (the family's
    :attr:`Hyper`, frozen); :meth:`check_hyper` checks them against a robot (``fit`` calls it, and
    the CLI calls it before creating an MLflow run). Fitted attributes end
    in ``_``: ``robot_name_ dof_ task_dim_ task_ revolute_ features_ base_rotation_
    base_rotation_sign_`` (s = ±1: joint 1 turns about (0, 0, s) of the base frame; 1 without
    base_rotation) ``invariant_joints_ input_joints_ groups_ dataset_hash_ submodels_ fit_info_ robot_``
    (the training Robot, None when fitted without one) ``kinematics_hash_`` (its
    :attr:`~ikpipe.kinematics.Robot.kinematics_hash`, None without a robot) ``feature_robot_`` (the Robot whose
    Jacobian is the input with features "jacobian", else None) and ``region_`` (the
    training data's :class:`ikpipe.region.Region`, None without a robot).
    """

    family: ClassVar[str] = ""
    Hyper: ClassVar[type[Hyper]] = Hyper
    normalise_inputs: ClassVar[bool] = True    # False: stored range (−1, 1) makes mapminmax the identity
    normalise_outputs: ClassVar[bool] = True
    # one sample has no input range to normalise and cannot show which joints J† depends on (the
    # invariant-joint test moves each joint of it once), so no family learns from fewer
    min_train_samples: ClassVar[int] = 2
    memory_advice: ClassVar[str] = ""
    """What to change when a fit would not fit in memory (families whose :meth:`fit_memory_bytes` is > 0)."""
    parallel_groups: ClassVar[bool] = False
    """Whether the output groups are fitted side by side in ``hyper.workers`` processes (:meth:`_fit_groups`)."""

    def __init__(self, **hyper):
        self.hyper = make_hyper(self.Hyper, self.family, hyper)

    def fit_memory_bytes(self, robot, n_train: int) -> int:
        """A lower bound of the bytes fitting on ``n_train`` samples for ``robot`` allocates at once, for
        the families whose memory grows beyond the data; 0 for the others."""
        return 0

    def input_count(self, robot) -> int:
        """How many regressor inputs a fit for ``robot`` gets, before any data are read: the features of the
        input joints, invariant joints found at :data:`INPUT_PROBES` configurations drawn within the limits."""
        h = self.hyper
        q = np.random.default_rng(h.seed).uniform(robot.lower, robot.upper, (INPUT_PROBES, robot.dof))
        _, joints = regressor_joints(robot, q, features=h.features, base_rotation=h.base_rotation,
                                     drop_invariant=h.drop_invariant_inputs, seed=h.seed)
        return input_features(q[:1], h.features, joints, [j.revolute for j in robot.joints], robot).shape[1]

    def without_validation(self) -> str | None:
        """Prepare a fit without a validation split (no early stopping); returns what else that turns
        off, as a note for the user, or None."""
        return None

    # -- validation ------------------------------------------------------------------------------
    def check_hyper(self, dof: int | None = None, task_dim: int | None = None, robot=None) -> None:
        """Raise IkpipeError where the hyper-parameters (valid in themselves: :attr:`Hyper`) do not fit the
        J† of ``dof`` joints and ``task_dim`` rows, or ``robot`` (its sizes; whether base_rotation applies)."""
        if robot is not None:
            dof, task_dim = robot.dof, robot.task_dim
            if self.hyper.base_rotation:
                check_base_rotation(tuple(robot.task), robot.joints[0].revolute, robot.base[:3, 2])
        if dof is not None and task_dim is not None:
            self.resolve_groups(dof, task_dim)

    def learns_dls_cost(self) -> bool:
        """Family hook: whether the fit weighs errors by the DLS cost
        (:func:`~.preprocessing.dls_cost_metric`); then ``_fit_core`` also gets
        ``output_map = (L_train (N, K, K), L_val or None)``, the group's residual maps."""
        return False

    def resolve_groups(self, dof: int, task_dim: int) -> list[list[int]]:
        """Element groups from ``groups`` / ``group_columns`` (default: one group of all elements)."""
        return output_groups(self.hyper.groups, self.hyper.group_columns, dof, task_dim)

    # -- features ---------------------------------------------------------------------------------
    def input_features(self, q: np.ndarray) -> np.ndarray:
        """Regressor input ``(N, n_in)`` from ``q (N, dof)``: the joints of ``input_joints_``
        (q₁ dropped with base_rotation, invariant joints dropped), angles as they are, or (sincos) sin and cos of each revolute angle (prismatic kept),
        or (jacobian, thesis §5.2 Figure 5-4) the task-row Jacobian J(q) of the training
        robot flattened row-major ``[task row][joint]`` (n_in = task·dof; J in the robot's
        length unit per radian)."""
        return input_features(self._as_q(q), self.features_, self.input_joints_, self.revolute_,
                              self.feature_robot_)

    def normalised_inputs(self, q) -> Iterator[tuple[dict, np.ndarray]]:
        """Per group, its state and the regressor input of ``q (N, dof)`` mapped by the group's
        mapminmax, ``(N, n_in)``."""
        self._check_fitted()
        x = self.input_features(q)
        for sub in self.submodels_:
            yield sub, mapminmax(x, sub["x_min"], sub["x_max"])

    def _as_q(self, q) -> np.ndarray:
        return joint_batch(q, self.dof_, self.family)

    # -- fit / predict --------------------------------------------------------------------------------
    def fit(self, q, y, *, val=None, callback: Callback | None = None, robot=None,
            dataset_hash: str | None = None, region=None, damping: float | None = None) -> "Model":
        """Learn J† from ``q (N, dof)`` and ``y (N, dof*task)``; ``val = (q_val, y_val)`` optional.

        ``robot`` (a kinematics.Robot) gives the name, task rows and joint kinds; without
        it task_dim = y.shape[1] / dof and all joints count as revolute. ``callback(step,
        metrics)`` receives the family's progress; ``metrics["group"]`` is the group index.
        ``region`` (an :class:`ikpipe.region.Region`, with ``robot``) is where the data were
        drawn; default the robot's whole joint box. ``damping`` is the labels' λ, which a family
        whose loss is the DLS cost (:meth:`learns_dls_cost`) needs, with the robot.
        """
        q, y, task, revolute, name = self._checked_fit_data(q, y, robot, damping)
        dof = q.shape[1]
        self.feature_robot_ = robot if self.hyper.features == "jacobian" else None
        self.robot_ = robot
        self.kinematics_hash_ = None if robot is None else robot.kinematics_hash
        self.region_ = None if robot is None else (region if region is not None else full_region(robot))
        self.robot_name_, self.dof_, self.task_dim_, self.task_ = name, dof, len(task), list(task)
        self.revolute_ = revolute
        self.features_, self.base_rotation_ = self.hyper.features, self.hyper.base_rotation
        self.base_rotation_sign_ = (check_base_rotation(tuple(robot.task), robot.joints[0].revolute, robot.base[:3, 2])
                                    if self.base_rotation_ else 1)
        self.invariant_joints_, self.input_joints_ = regressor_joints(
            robot, q, features=self.features_, base_rotation=self.base_rotation_,
            drop_invariant=self.hyper.drop_invariant_inputs, seed=self.hyper.seed)
        self.groups_ = self.resolve_groups(dof, len(task))
        self.dataset_hash_ = dataset_hash
        x, y = self.input_features(q), self._to_regressor_labels(q, y)
        if val is not None:
            qv = self._as_q(val[0])
            xv, yv = self.input_features(qv), self._to_regressor_labels(qv, np.asarray(val[1], np.float64))
        x_min, x_max = scaling_range(x, self.normalise_inputs)
        xn = mapminmax(x, x_min, x_max)
        xvn = mapminmax(xv, x_min, x_max) if val is not None else None
        if self.learns_dls_cost():
            metric = loss_metric(robot, q, damping)
            metric_val = None if val is None else loss_metric(robot, qv, damping)
        jobs, scaling = [], []
        for g, outputs in enumerate(self.groups_):
            yg = y[:, outputs]
            y_min, y_max = scaling_range(yg, self.normalise_outputs)
            vg = None if val is None else (xvn, mapminmax(yv[:, outputs], y_min, y_max))
            extra = {}
            if self.learns_dls_cost():
                scale = (y_max - y_min) / 2.0
                extra["output_map"] = (group_output_map(metric, outputs, len(task), scale),
                                       None if val is None else group_output_map(metric_val, outputs, len(task), scale))
            jobs.append({"family": self.family, "hyper": self.hyper.as_dict(), "x": xn, "y": mapminmax(yg, y_min, y_max),
                         "val": vg, "seed": self.hyper.seed + g, "group": g, "extra": extra})
            scaling.append({"x_min": x_min, "x_max": x_max, "y_min": y_min, "y_max": y_max, "outputs": list(outputs)})
        results = self._fit_groups(jobs, callback)
        self._set_groups([{**state, **scaled} for (state, _), scaled in zip(results, scaling)])
        self.fit_info_ = [info for _, info in results]
        return self

    def _fit_groups(self, jobs: list[dict], callback: Callback | None) -> list[tuple[dict, dict]]:
        """``(state, info)`` of every group's job, in group order. A family with :attr:`parallel_groups`
        fits several groups as :func:`.parallel.run_jobs` jobs in ``hyper.workers`` processes, each
        on one BLAS thread (its LM gains nothing from a second one), in the parent too when there is
        one worker, so that the model is the same for any number of workers."""
        def forward(k, step, metrics):
            if callback is not None:
                _group_callback(callback, k)(step, metrics)

        if self.parallel_groups and len(jobs) > 1:
            return run_jobs(fit_group_job, jobs, self.hyper.workers, forward)
        return [_fit_job(self, job, None if callback is None else _group_callback(callback, job["group"]))
                for job in jobs]

    def _checked_fit_data(self, q, y, robot, damping) -> tuple[np.ndarray, np.ndarray, tuple, list, str]:
        """q ``(N, dof)`` and y ``(N, dof*task)`` as float64, checked against each other, the robot and
        the hyper-parameters; with the task rows, the joints' kinds and the robot's name."""
        q = np.asarray(q, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if q.ndim != 2 or y.ndim != 2 or len(q) != len(y) or len(q) < self.min_train_samples:
            raise IkpipeError(f"fit needs q (N, dof) and y (N, dof*task) with the same N >= "
                              f"{self.min_train_samples} (the fewest samples {self.family} learns from), "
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
        if self.learns_dls_cost() and (robot is None or damping is None):
            raise IkpipeError(f"{self.family}: loss dls_cost needs the robot and the labels' damping λ; "
                              "pass robot= and damping=")
        if self.hyper.base_rotation and robot is None:
            raise IkpipeError("base_rotation needs the robot (its task rows); pass robot=")
        if self.hyper.features == "jacobian" and robot is None:
            raise IkpipeError("features: jacobian needs the robot (its kinematics); pass robot=")
        return q, y, task, revolute, name

    def _to_regressor_labels(self, q: np.ndarray, y: np.ndarray) -> np.ndarray:
        """With base_rotation the regressor learns J†(q₁=0) = J†(q)·R(s·q₁)."""
        if not self.base_rotation_:
            return y
        return remove_base_rotation(y, q, tuple(self.task_), sign=self.base_rotation_sign_)

    def _set_groups(self, submodels: list[dict]) -> None:
        """Store the group states and, for each, what :meth:`predict` evaluates."""
        self.submodels_ = submodels
        self._prepared = [self._prepare_group(sub) for sub in submodels]

    def predict(self, q) -> np.ndarray:
        """J† estimate flattened ``(N, dof*task)`` float64 for ``q (N, dof)``; changes nothing in the model."""
        self._check_fitted()
        q = self._as_q(q)
        out = np.empty((len(q), self.dof_ * self.task_dim_))
        for (sub, xn), prepared in zip(self.normalised_inputs(q), self._prepared):
            yn = self._predict_core(prepared, xn)
            out[:, sub["outputs"]] = mapminmax_reverse(yn, sub["y_min"], sub["y_max"])
        if self.base_rotation_:
            out = apply_base_rotation(out, q, tuple(self.task_), sign=self.base_rotation_sign_)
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

    def _predict_core(self, prepared, x: np.ndarray) -> np.ndarray:
        """Normalised ``x (N, n_in)`` → normalised ``y (N, n_out)`` for one group
        (``prepared`` = :meth:`_prepare_group` of its state)."""
        raise NotImplementedError

    def _prepare_group(self, state: dict):
        """What :meth:`_predict_core` evaluates for a group ``state``; called once when the
        model is fitted or loaded."""
        return state

    def _array_shapes(self, state: dict, group: int, n_in: int, n_out: int) -> dict[str, tuple]:
        """The shape every array of group ``group``'s ``state`` must have for ``n_in`` inputs and
        ``n_out`` outputs, keyed as in arrays.npz after ``g<group>.`` (a list's items: ``key.<i>``): the
        scaling ranges here, each family adds its own arrays."""
        return {"x_min": (n_in,), "x_max": (n_in,), "y_min": (n_out,), "y_max": (n_out,)}

    def _check_arrays(self, path, submodels: list[dict]) -> None:
        """IkpipeError naming the first array of ``path/arrays.npz`` whose shape does not fit the model
        or type, or that holds NaN or infinity (an edited or damaged file would otherwise fail deep
        inside a prediction, as a bug, or predict NaN for every input)."""
        n_in = self.input_features(np.zeros((1, self.dof_))).shape[1]
        for g, (state, outputs) in enumerate(zip(submodels, self.groups_)):
            found = {}
            for key, value in state.items():
                if isinstance(value, np.ndarray):
                    found[key] = value
                elif isinstance(value, list) and value and all(isinstance(v, np.ndarray) for v in value):
                    found.update((f"{key}.{i}", v) for i, v in enumerate(value))
            needed = self._array_shapes(state, g, n_in, len(outputs))
            for key, want in needed.items():   # the family's order: what others derive from first
                shape = found[key].shape if key in found else None
                if shape != want:
                    held = "is missing" if shape is None else f"has shape {shape}, not the {want} the model needs"
                    raise IkpipeError(f"model folder {path} is damaged: array g{g}.{key} of arrays.npz {held}; "
                                      "retrain with ikpipe train")
            for key, value in found.items():
                if value.dtype not in STORED_DTYPES:   # strings, objects, complex, float16: never written
                    raise IkpipeError(f"model folder {path} is damaged: array g{g}.{key} of arrays.npz holds "
                                      f"{value.dtype} values, not float64; retrain with ikpipe train")
                if value.dtype.kind == "f" and not np.isfinite(self._stored_values(state, key, value)).all():
                    raise IkpipeError(f"model folder {path} is damaged: array g{g}.{key} of arrays.npz holds NaN "
                                      "or infinite values; retrain with ikpipe train")

    def _stored_values(self, state: dict, key: str, value: np.ndarray) -> np.ndarray:
        """Family hook: the values of array ``key`` (shape already checked) that must be finite;
        all of them unless the family pads the array."""
        return value

    # -- persistence ----------------------------------------------------------------------------------
    def save(self, path) -> None:
        """Write ``path/model.json`` and ``path/arrays.npz`` (atomically; other files are kept)."""
        self._check_fitted()
        folder = ensure_writable_dir(Path(path))
        subs, arrays = split_groups(self.submodels_)
        doc = {
            "hyper": self.hyper.as_dict(), "robot": self.robot_name_, "dof": self.dof_,
            "task_dim": self.task_dim_, "task": self.task_, "revolute": self.revolute_,
            "features": self.features_, "base_rotation": self.base_rotation_,
            # only for joint 1 about −z: models of +z robots keep their bytes
            **({"base_rotation_sign": -1} if self.base_rotation_sign_ == -1 else {}),
            "groups": self.groups_,
            "invariant_joints": self.invariant_joints_, "input_joints": self.input_joints_,
            "region": None if self.region_ is None else self.region_.to_dict(),
            "dataset_hash": self.dataset_hash_, "ikpipe_version": __version__, "numpy_version": np.__version__,
            "submodels": subs, "fit_info": jsonable(self.fit_info_),
        }
        if self.robot_ is not None:   # the kinematics of the region guard and of jacobian features
            doc["robot_yaml"] = self.robot_.source_text
            doc["kinematics_hash"] = self.kinematics_hash_
        write_model_folder(folder, self.family, doc, arrays)

    @classmethod
    def load(cls, path) -> "Model":
        """Read a folder written by :meth:`save` (no pickle)."""
        doc = read_model_json(path)
        if doc["family"] != cls.family:
            raise IkpipeError(f"{path} holds a {doc['family']!r} model, not {cls.family!r}; use models.load_model")
        try:
            arrays = read_arrays(path)
            model = cls(**doc["hyper"])
            model.robot_name_, model.dof_, model.task_dim_ = doc["robot"], doc["dof"], doc["task_dim"]
            model.task_, model.revolute_ = list(doc["task"]), list(doc["revolute"])
            model.features_, model.base_rotation_ = doc["features"], doc["base_rotation"]
            model.base_rotation_sign_ = doc.get("base_rotation_sign", 1)
            if model.base_rotation_sign_ not in (1, -1) or isinstance(model.base_rotation_sign_, bool):
                raise ValueError(f"base_rotation_sign {model.base_rotation_sign_!r} is neither 1 nor -1")
            model.groups_, model.dataset_hash_ = doc["groups"], doc["dataset_hash"]
            model.fit_info_ = doc.get("fit_info", [])
            model.invariant_joints_ = [int(j) for j in doc.get("invariant_joints", [])]
            model.input_joints_ = [int(j) for j in doc.get("input_joints", range(int(model.base_rotation_),
                                                                                 model.dof_))]
            model.robot_ = None
            robot_yaml = doc.get("robot_yaml", doc.get("feature_robot_yaml"))   # the latter: format 1
            if robot_yaml is not None:
                model.robot_ = Robot.from_yaml_text(robot_yaml, f"{path}/model.json")
            model.kinematics_hash_ = doc.get("kinematics_hash")
            if model.kinematics_hash_ is not None and (
                    model.robot_ is None or model.kinematics_hash_ != model.robot_.kinematics_hash):
                raise ValueError("its kinematics_hash does not match its robot_yaml")
            model.feature_robot_ = model.robot_ if model.features_ == "jacobian" else None
            model.region_ = None
            if model.robot_ is not None:
                model.region_ = full_region(model.robot_) if doc.get("region") is None else Region.from_dict(
                    doc["region"], model.robot_.dof)
            submodels = join_groups(doc["submodels"], arrays)
            model._check_arrays(path, submodels)
            model._set_groups(submodels)
        except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile) as exc:
            raise IkpipeError(f"model folder {path} is damaged ({exc}); retrain with ikpipe train") from exc
        return model


STORED_DTYPES = (np.dtype(np.float64), np.dtype(np.int64))
"""The array types a model folder holds (int64: the GA's chromosomes)."""


def loss_metric(robot: Robot, q: np.ndarray, damping: float) -> np.ndarray:
    """The metric ``(N, dof, dof)`` of loss dls_cost at ``q (N, dof)``: the DLS cost's JᵀJ + λ²I plus
    the self-motion penalty (:func:`~.preprocessing.self_motion_penalty`; none for dof ≤ task rows)."""
    jac = robot.jacobian(q)
    return dls_cost_metric(jac, damping) + self_motion_penalty(jac)


def fit_group_job(job: dict, report: Callable[[int, dict], None]) -> tuple[dict, dict]:
    """One output group's ``_fit_core`` as a job of :func:`.parallel.run_jobs`, on one BLAS thread: the family
    is rebuilt from its name and hyper-parameters, so that a worker process needs only the job."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _fit_job(FAMILIES[job["family"]](**job["hyper"]), job, report)


def _fit_job(model: Model, job: dict, callback: Callback | None) -> tuple[dict, dict]:
    """``model._fit_core`` on one group's job (its normalised arrays, seed, group index and extras)."""
    return model._fit_core(job["x"], job["y"], val=job["val"], callback=callback, seed=job["seed"],
                           group=job["group"], **job["extra"])


def _group_callback(callback: Callback, group: int) -> Callback:
    return lambda step, metrics: callback(step, {**metrics, "group": group})
