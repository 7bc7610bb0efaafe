"""The model folder: ``model.json`` (format, family, hyper-parameters, metadata such as the
robot's ``kinematics_hash``, the JSON parts of each group's state) and ``arrays.npz`` (its arrays), written without pickle and
byte-stable, so that DVC sees an unchanged model as unchanged.
"""

from __future__ import annotations

import io
import math
import zipfile
from pathlib import Path

import numpy as np

from ..errors import IkpipeError
from ..fileio import atomic_output, check_npz_members, load_json_bounded, write_json_atomic

MODEL_FORMAT = "ikpipe-model"
MODEL_FORMAT_VERSION = 2


def write_model_folder(folder: Path, family: str, fields: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write ``folder/arrays.npz`` and then ``folder/model.json`` = format header, ``family``
    and ``fields`` (each file atomically; other files in ``folder`` are kept)."""
    doc = {"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "family": family, **fields}
    write_npz(folder / "arrays.npz", arrays)
    write_json_atomic(folder / "model.json", doc)


def read_model_json(path) -> dict:
    """Parse and sanity-check ``path/model.json``; IkpipeError if missing or not an ikpipe model."""
    file = Path(path) / "model.json"
    doc = load_json_bounded(file, "model file", "retrain with ikpipe train",
                            missing="give a model folder written by ikpipe train")
    if not isinstance(doc, dict) or doc.get("format") != MODEL_FORMAT or "family" not in doc:
        raise IkpipeError(f"{file} is not an ikpipe model file")
    version = doc.get("format_version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise IkpipeError(f"{file} has format_version {version!r}, not a whole number; it is damaged: retrain "
                          "with ikpipe train")
    if version > MODEL_FORMAT_VERSION:
        raise IkpipeError(f"{file} has format version {version}; upgrade ikpipe to read it")
    return doc


def read_arrays(path) -> dict[str, np.ndarray]:
    """The arrays of ``path/arrays.npz`` by key (no pickle), their declared sizes checked first."""
    file = Path(path) / "arrays.npz"
    check_npz_members(file, "model arrays", "retrain with ikpipe train")
    with np.load(file, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an uncompressed .npz readable by ``np.load`` with fixed timestamps (stable bytes)."""
    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0)), buf.getvalue())


def split_groups(states: list[dict]) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Group states → (their JSON parts for ``model.json``, the npz arrays, keyed ``g<index>.<key>``)."""
    metas, arrays = [], {}
    for g, state in enumerate(states):
        meta, arr = _split_state(f"g{g}.", state)
        metas.append(meta)
        arrays.update(arr)
    return metas, arrays


def join_groups(metas: list[dict], arrays: dict[str, np.ndarray]) -> list[dict]:
    """The inverse of :func:`split_groups`."""
    return [_join_state(meta, arrays) for meta in metas]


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
            meta[key] = {"value": jsonable(value)}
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


def jsonable(value):
    """``value`` with numpy scalars as Python ones, tuples as lists and non-finite floats as strings."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
