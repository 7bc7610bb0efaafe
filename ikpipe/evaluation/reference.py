"""The exact DLS reference every family imitates and is judged by (:class:`DLSReference`: λ and the
working region), and its own tracks of a robot's evaluation paths, computed once per robot.

Every evaluation compares a predictor's tracks with the exact DLS's along the same paths: each named
trajectory in each mode and each kept suite path (thesis chapter 6; :mod:`.suite`). Those reference
tracks depend on the robot, the damping λ, the eval settings and the working region, never on the
family, so ``ikpipe eval-dls ROBOT`` writes them to ``reference.h5`` and every family's evaluation
reads them instead of tracking the DLS again (on the Titan II that was a third of each evaluation).

The file carries a fingerprint of its inputs (:func:`fingerprint`); a file made for other inputs is
not used (:func:`load` returns None and the evaluation tracks the DLS itself), so a stale file can cost
time but never change a number. Layout (HDF5): attribute ``fingerprint``; ``named/<trajectory>/<mode>/``
and ``suite/<mode>/<i>/`` groups holding one :class:`~.rollout.Track` each (datasets ``q``, ``pinv``,
``command``, ``qdot``, ``clamped``; attribute ``gain``); ``suite`` attributes ``kept`` (candidate
indices of the kept paths) and ``dropped``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import h5py
import numpy as np

from .. import REFERENCE
from ..errors import IkpipeError
from ..fileio import atomic_output, check_hdf5_attributes, new_hdf5
from ..kinematics import Robot
from ..region import Region
from ..settings import EvalSettings
from .rollout import Predictor, Track, dls_predictor

FORMAT_VERSION = 1
_FIELDS = ("q", "pinv", "command", "qdot", "clamped")


@dataclass(frozen=True)
class DLSReference:
    """The exact DLS J† = Jᵀ(JJᵀ + λ²I)⁻¹ of ``robot`` (thesis §2.5.3, eq. 2.24), the yardstick of every
    family: the damping λ (robot length unit) and the working region (None: the whole joint box, no
    step counted outside) where the suite draws its paths and the reference's own steps are counted.

    Not a model family: it is not trained, exported as C only (:func:`ikpipe.export.export_dls`) and
    evaluated by its own stage (``ikpipe eval-dls``), whose tracks every family's evaluation reuses."""

    robot: Robot
    damping: float
    region: Region | None = None
    name: ClassVar[str] = REFERENCE
    """What its folder (``data/<robot>/dls``), its MLflow run and its figures are called."""

    @property
    def predictor(self) -> Predictor:
        """J†(q) ``(N, dof)`` → ``(N, dof, task_dim)`` flattened as every predictor's labels."""
        return dls_predictor(self.robot, self.damping)

    @property
    def region_status(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """q ``(N, dof)`` → ``(N,)`` int, 0 inside :attr:`region`; None without a region."""
        region, robot = self.region, self.robot
        return None if region is None else (lambda q: region.status(robot, q))

    def fingerprint(self, settings: EvalSettings) -> str:
        """:func:`fingerprint` of this reference under the complete eval ``settings``."""
        return fingerprint(self.robot, settings, self.damping, self.region)


@dataclass
class ReferenceTracks:
    """The DLS's tracks: ``named[(trajectory, mode)]``; the suite's kept candidate indices (in order),
    the number of candidates dropped and ``suite[mode]``, one track per kept path."""

    fingerprint: str
    named: dict[tuple[str, str], Track]
    suite_kept: list[int]
    suite_dropped: int
    suite: dict[str, list[Track]]


def fingerprint(robot: Robot, settings: EvalSettings, damping: float, region: Region | None) -> str:
    """SHA-256 of everything the reference tracks depend on: the robot file's text, λ, the complete
    eval settings and the working region (None: the whole joint box)."""
    doc = {"format_version": FORMAT_VERSION, "robot": robot.source_text or robot.name, "damping": repr(float(damping)),
           "settings": settings.fingerprint_doc(), "region": None if region is None else region.to_dict()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


def _write_track(group: h5py.Group, trk: Track) -> None:
    for name in _FIELDS:
        group.create_dataset(name, data=getattr(trk, name))
    group.attrs["gain"] = trk.gain


def _read_track(group: h5py.Group, mode: str) -> Track:
    return Track(mode=mode, gain=float(group.attrs["gain"]), **{name: group[name][()] for name in _FIELDS})


def save(path: Path, ref: ReferenceTracks) -> None:
    """Write ``ref`` to ``path`` (HDF5, atomically)."""
    with atomic_output(path) as tmp:
        with new_hdf5(tmp) as f:
            f.attrs["fingerprint"] = ref.fingerprint
            f.attrs["format_version"] = FORMAT_VERSION
            for (name, mode), trk in ref.named.items():
                _write_track(f.create_group(f"named/{name}/{mode}"), trk)
            suite = f.create_group("suite")
            suite.attrs["kept"] = np.asarray(ref.suite_kept, dtype=np.int64)
            suite.attrs["dropped"] = ref.suite_dropped
            for mode, tracks in ref.suite.items():
                for i, trk in enumerate(tracks):
                    _write_track(suite.create_group(f"{mode}/{i}"), trk)


def load(path: Path, expected: str) -> ReferenceTracks | None:
    """The reference in ``path`` if its fingerprint is ``expected``, else None (made for other inputs).

    IkpipeError when the file cannot be read as a reference."""
    try:
        with h5py.File(path, "r") as f:
            check_hdf5_attributes(f, path, "DLS reference", "rerun `ikpipe eval-dls ROBOT` to rewrite it, or "
                                                            "leave out --reference")
            if "fingerprint" not in f.attrs or "named" not in f:
                raise IkpipeError(f"{path} is not a DLS reference (the reference.h5 that `ikpipe eval-dls ROBOT` "
                                  "writes); give that file as --reference, or leave it out")
            if f.attrs["fingerprint"] != expected:
                return None
            named = {(name, mode): _read_track(f[f"named/{name}/{mode}"], mode)
                     for name in f.get("named", {}) for mode in f[f"named/{name}"]}
            suite = f["suite"]
            tracks = {mode: [_read_track(suite[f"{mode}/{i}"], mode) for i in range(len(suite[mode]))]
                      for mode in suite}
            return ReferenceTracks(expected, named, [int(i) for i in suite.attrs["kept"]], int(suite.attrs["dropped"]),
                             tracks)
    except (OSError, KeyError, ValueError) as exc:
        raise IkpipeError(f"cannot read the DLS reference {path}: {exc}; rerun `ikpipe eval-dls ROBOT` "
                          "to rewrite it, or leave out --reference") from exc
