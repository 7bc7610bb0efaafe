"""Sampling a robot's joint space and labelling it with DLS pseudo-inverses (thesis
§5.2.1, §5.3, §6.4.2, Figure 6-16), stored as HDF5: file attributes
(``format``, ``format_version``, the robot file, damping, sampler, seed, split, region) and one
group per split (``train``, ``val``, ``test``) of the datasets ``q``, ``pose``, ``jacobian`` and
``pinv``. The singular values ``sigma`` of J are not stored: they are a function of the stored
Jacobian, and computing them (LAPACK, one small SVD per configuration) took about 70% of the
sampling time; :func:`read_split` derives them on request.

The file for given arguments is byte-identical from run to run: samples come from
one seeded stream consumed chunk by chunk, HDF5 object timestamps are off, and
attributes are written in a fixed order. Memory stays bounded at any N because
configurations are generated, labelled and written one chunk at a time into
preallocated datasets. Labelling runs on a thread pool a few chunks ahead of the
writes (numpy, LAPACK and h5py's writes release the GIL), so computing and writing
overlap; the draws and the writes stay in order in the calling thread, so the bytes
are those of a serial run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np

from . import DEFAULT_DAMPING, __version__, sampling
from .errors import IkpipeError
from .fileio import atomic_output, check_hdf5_attributes, check_regular_file, new_hdf5
from .kinematics import WORKERS, Robot, check_damping, singular_values
from .resources import check_memory
from .sampling import FIELDS, WRITE_CHUNK, JointSampler, RegionStream, TaskRegionStream

FORMAT = "ikpipe-dataset"
FORMAT_VERSION = 2
"""2: ``sigma`` is derived on reading, no longer stored (version 1 files stored it; they read the same)."""
SPLITS = ("train", "val", "test")
DERIVED = ("sigma",)
"""Fields :func:`read_split` computes from the stored ones: sigma ``(N, min(task, dof))`` = σ(J), descending."""
COMPRESSIONS = ("none", "gzip", "lzf")
"""HDF5 filters a dataset may be written with (lzf is h5py's own: readable with h5py only)."""
MAX_CHUNK_ROWS = WRITE_CHUNK
"""Most configurations per HDF5 chunk (a chunk is written whole, within one write step)."""
COMPRESSED_CHUNK_ROWS = 4_096
"""Configurations per HDF5 chunk when compressing without ``chunk_rows`` (HDF5 filters need chunks)."""
MAX_MAGNITUDE = 1e12
"""Largest |value| a dataset field may hold: far above any joint value, pose, Jacobian or DLS label
of a plausible robot, far below where squared errors overflow."""
CHECK_ROWS = 1 << 16
"""Rows per block when a stored field is checked but not kept (bounded memory for any split)."""


def split_sizes(n: int, split: tuple[float, float, float]) -> tuple[int, int, int]:
    """Sizes of train/val/test for ``n`` samples and fractions summing to 1.

    val and test are rounded down, train takes the rest, so train is never empty.
    """
    if len(split) != 3 or any(not math.isfinite(f) or f < 0 for f in split):
        raise IkpipeError(f"split must be three fractions >= 0 (train,val,test), got {split}")
    if abs(sum(split) - 1.0) > 1e-9:
        raise IkpipeError(f"split fractions must sum to 1, got {split} (sum {sum(split):g})")
    if split[0] <= 0:
        raise IkpipeError("the train fraction must be > 0")
    n_val, n_test = int(n * split[1]), int(n * split[2])
    return n - n_val - n_test, n_val, n_test


def check_storage(chunk_rows, compression, names=("chunk_rows", "compression")) -> None:
    """IkpipeError unless ``chunk_rows`` is None or a whole number from 1 to :data:`MAX_CHUNK_ROWS`
    and ``compression`` one of :data:`COMPRESSIONS`; ``names`` say where each came from."""
    if chunk_rows is not None and (isinstance(chunk_rows, bool) or not isinstance(chunk_rows, (int, np.integer))
                                   or not 1 <= chunk_rows <= MAX_CHUNK_ROWS):
        raise IkpipeError(f"{names[0]} must be a whole number of configurations per HDF5 chunk from 1 to "
                          f"{MAX_CHUNK_ROWS:,}, got {chunk_rows!r}; leave it out for contiguous storage (the fastest)")
    if compression not in COMPRESSIONS:
        raise IkpipeError(f"{names[1]} must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")


def _stream(robot: Robot, sampler: str, seed: int, damping: float, region, corners: bool) -> RegionStream:
    """The labelled configurations of the dataset: a ``task`` region's reached from its reference,
    else the joint stream (within the region's joint box) kept where it lies in the region."""
    if region is not None and region.method == "task":
        if sampler != "uniform":
            raise IkpipeError(f"sampler {sampler!r} draws joint configurations, but a task region (method: task) "
                              "reaches targets drawn uniformly in the task region; use sampler uniform, or "
                              "method: rejection")
        return TaskRegionStream(robot, seed, damping, region)
    box = None if region is None else (region.joint_lower, region.joint_upper)
    return RegionStream(robot, JointSampler(robot, sampler, seed, corners, box), damping, region)


def sample(robot: Robot, out: str | Path, *, n: int, seed: int = 0, damping: float = DEFAULT_DAMPING,
           sampler: str = "uniform", split=(0.7, 0.15, 0.15), corners: bool = True, region=None,
           chunk_rows: int | None = None, compression: str = "none",
           progress: Callable[[int, int], None] | None = None) -> Path:
    """Sample ``n`` configurations of ``robot``, label them and write the HDF5 dataset at ``out``.

    The first ``n_train`` configurations of the stream go to ``/train`` (the
    corner configurations among them), the next to ``/val``, the rest to
    ``/test``. With ``region`` (a :class:`ikpipe.region.Region`) configurations are
    drawn uniformly in its joint box and kept inside it (:class:`RegionStream`); the
    corners are then left out (they lie outside any task region). ``progress(done, n)``
    is called after each chunk is written. The file appears at ``out`` only when complete; its
    attributes ``region_draws``, ``region_kept``, ``region_acceptance`` and
    ``region_dropped_conditioning`` count what the region kept; a ``task`` region's configurations
    are reached from its reference (:class:`TaskRegionStream`: draws are targets) and its file also
    counts ``region_unreached`` and ``region_off_branch``.

    Storage: contiguous and uncompressed by default (the fastest to write and to read);
    ``chunk_rows`` configurations per HDF5 chunk and ``compression`` (``gzip`` or ``lzf``, with
    byte shuffling; chunks of :data:`COMPRESSED_CHUNK_ROWS` unless ``chunk_rows`` is given) change
    the layout only: the arrays read back are the same. HDF5 records both in each dataset.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise IkpipeError(f"n must be a whole number > 0, got {n!r}")
    corners = bool(corners) and region is None
    if corners and n < 2:
        raise IkpipeError("n must be >= 2 when the two corner configurations are included (or pass --no-corners)")
    check_damping(damping)
    check_storage(chunk_rows, compression)
    sizes = split_sizes(int(n), tuple(float(f) for f in split))
    if chunk_rows is None and compression != "none":
        chunk_rows = COMPRESSED_CHUNK_ROWS
    # a write step of whole chunks: each chunk is compressed and written once
    chunk = sampling.WRITE_CHUNK   # read here: the streams and the writer step together
    step = chunk if chunk_rows is None else max(1, chunk // chunk_rows) * chunk_rows
    stream = _stream(robot, sampler, seed, damping, region, corners)
    out = Path(out)
    with atomic_output(out, "dataset") as tmp:
        with new_hdf5(tmp, track_order=False) as h5:
            attrs = {
                "format": FORMAT, "format_version": FORMAT_VERSION, "robot": robot.name,
                "robot_yaml": robot.source_text, "kinematics_hash": robot.kinematics_hash, "damping": float(damping), "inverse": "dls",
                "sampler": sampler, "seed": int(seed), "n": int(n), "corners": bool(corners),
                "split": np.array(split, dtype=np.float64), "ikpipe_version": __version__,
                "region": json.dumps(None if region is None else region.to_dict(), sort_keys=True),
            }
            for key, value in attrs.items():
                h5.attrs[key] = value
            pool = ThreadPoolExecutor(WORKERS, thread_name_prefix="ikpipe-label")
            try:
                batches = stream.batches([min(step, size - lo) for size in sizes for lo in range(0, size, step)],
                                         int(n), pool)
                done, dsets = 0, {}
                for name, size in zip(SPLITS, sizes):
                    written, dsets = dsets, _create_fields(h5.create_group(name), robot, size, chunk_rows,
                                                           compression)
                    for dset in written.values():   # a failed write here is raised, not lost in __del__
                        dset.id.flush()
                    del written
                    for lo in range(0, size, step):
                        fields = next(batches)
                        k = len(fields["q"])
                        for key in FIELDS:   # h5py releases the GIL: the pool labels on meanwhile
                            dsets[key][lo:lo + k] = fields[key]
                        done += k
                        if progress:
                            progress(done, int(n))
            finally:
                # an error or interrupt: drop the chunks not yet labelled, wait for the running ones
                pool.shutdown(cancel_futures=True)
            counts = {"draws": stream.draws, "kept": stream.kept, "acceptance": stream.kept / stream.draws,
                      **stream.counts}
            for key, value in counts.items():
                h5.attrs[f"region_{key}"] = value
    return out


def _field_shapes(robot: Robot) -> dict[str, tuple[int, ...]]:
    """The shape of one configuration's entry of each field."""
    return {"q": (robot.dof,), "pose": (4, 4), "jacobian": (robot.task_dim, robot.dof),
            "pinv": (robot.dof, robot.task_dim)}


def _create_fields(group: h5py.Group, robot: Robot, size: int, chunk_rows: int | None,
                   compression: str) -> dict[str, h5py.Dataset]:
    """The split's datasets of ``size`` configurations: contiguous when ``chunk_rows`` is None (and
    when empty: HDF5 chunks cannot be empty), else in chunks of ``chunk_rows`` configurations."""
    shapes = _field_shapes(robot)
    dsets = {}
    for key in FIELDS:
        storage = {} if chunk_rows is None or size == 0 else {
            "chunks": (min(chunk_rows, size), *shapes[key]),
            **({} if compression == "none" else {"compression": compression, "shuffle": True})}
        dsets[key] = group.create_dataset(key, shape=(size, *shapes[key]), dtype="f8", track_times=False, **storage)
    return dsets


# -- reading ---------------------------------------------------------------------------------

def _open(path: str | Path) -> h5py.File:
    path = check_regular_file(path, "dataset", None, kind="the HDF5 file `ikpipe sample` wrote",
                              missing="create it with `ikpipe sample`")
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise IkpipeError(f"dataset {path} is not a readable HDF5 file ({exc}); recreate it with `ikpipe sample`") from exc
    try:
        check_hdf5_attributes(h5, path, "dataset", "it is damaged or from another tool: resample it with "
                                                   "`ikpipe sample`")
    except BaseException:
        h5.close()
        raise
    if h5.attrs.get("format") != FORMAT:
        h5.close()
        raise IkpipeError(f"{path} is not an ikpipe dataset (no format={FORMAT!r} attribute); "
                          "create it with `ikpipe sample`")
    version = h5.attrs.get("format_version")
    if not isinstance(version, (int, np.integer)) or isinstance(version, (bool, np.bool_)) or version < 1:
        h5.close()
        raise IkpipeError(f"dataset {path} has format_version {version!r}, not a whole number >= 1; it is damaged: "
                          "resample it with `ikpipe sample`")
    if version > FORMAT_VERSION:
        h5.close()
        raise IkpipeError(f"dataset {path} has format version {int(version)}, newer than this ikpipe's "
                          f"{FORMAT_VERSION}; upgrade ikpipe to read it")
    return h5


def read_attrs(path: str | Path) -> dict:
    """The dataset's root attributes as plain Python values."""
    with _open(path) as h5:
        return {key: (value.tolist() if isinstance(value, np.ndarray) else
                      value.item() if isinstance(value, np.generic) else value)
                for key, value in h5.attrs.items()}


def read_split(path: str | Path, split: str, fields=("q", "pinv")) -> dict[str, np.ndarray]:
    """Arrays of one split (``train``, ``val`` or ``test``), e.g. q ``(n, dof)``, pinv ``(n, dof, task)``,
    each checked: float64, the shape of the dataset's robot with one n for all fields (n may be 0),
    every value finite and at most MAX_MAGNITUDE in size; IkpipeError naming the split and field.
    ``sigma`` (:data:`DERIVED`) is computed from the stored jacobian."""
    if split not in SPLITS:
        raise IkpipeError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    unknown = [key for key in fields if key not in FIELDS + DERIVED]
    if unknown:
        raise IkpipeError(f"unknown dataset field {unknown[0]!r}; choose from {', '.join(FIELDS + DERIVED)}")
    if "sigma" in fields:
        stored = _read_stored(path, split, tuple(dict.fromkeys(key for key in (*fields, "jacobian") if key in FIELDS)))
        stored["sigma"] = singular_values(stored["jacobian"])
        return {key: stored[key] for key in fields}
    return _read_stored(path, split, fields)


def _read_stored(path: str | Path, split: str, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The stored ``fields`` of one split, checked as :func:`read_split` says; the split's other
    stored fields are checked too (in row blocks, not kept), so that no stage uses a dataset part of
    which is corrupt."""
    redo = "resample it with `ikpipe sample`"
    with _open(path) as h5:
        shapes = _field_shapes(_stored_robot(h5, path))
        try:
            group = h5[split]
            n = group["q"].shape[0] if group["q"].ndim else None
            out = {}
            for key in dict.fromkeys((*fields, *FIELDS)):   # the kept ones first: a huge split is refused at once
                dset = group[key]
                where = f"dataset {path}: {split}/{key}"
                if dset.dtype != np.float64:
                    raise IkpipeError(f"{where} holds {dset.dtype}, not float64; it is damaged or from another "
                                      f"tool: {redo}")
                if dset.shape != (n, *shapes[key]):
                    raise IkpipeError(f"{where} has shape {dset.shape}, not ({n}, {', '.join(map(str, shapes[key]))})"
                                      f" of its robot; it is damaged or from another tool: {redo}")
                if key in fields:
                    check_memory(8 * dset.size, f"reading {where} ({n:,} rows)",
                                 f"it declares more rows than this machine holds: it is damaged, or {redo} "
                                 "with fewer configurations")
                if _unwritten(dset):   # HDF5 would read the fill value there: rows of zeros
                    raise IkpipeError(f"{where} declares {n:,} rows, part of which were never written; it is "
                                      f"incomplete or damaged: {redo}")
                if key in fields:
                    out[key] = _checked(dset[()], where, redo)
                else:
                    for start in range(0, n, CHECK_ROWS):
                        _checked(dset[start:start + CHECK_ROWS], where, redo)
            return out
        except KeyError as exc:
            raise IkpipeError(f"dataset {path} lacks {split}/{exc.args[0] if exc.args else ''}; "
                              f"it is incomplete or from another tool: {redo}") from exc
        except OSError as exc:
            raise IkpipeError(f"dataset {path} is corrupt ({exc}); {redo}") from exc


def _unwritten(dset: h5py.Dataset) -> bool:
    """Whether storage of ``dset`` was never allocated: chunks missing, or contiguous storage
    smaller than the data (``ikpipe sample`` writes every row)."""
    if dset.size == 0:
        return False
    if dset.chunks is None:
        return dset.id.get_storage_size() < dset.nbytes
    return dset.id.get_num_chunks() < math.prod(-(-size // chunk) for size, chunk in zip(dset.shape, dset.chunks))


def _checked(values: np.ndarray, where: str, redo: str) -> np.ndarray:
    """``values`` ``(n, ...)``, unless one is not finite or above :data:`MAX_MAGNITUDE` in size
    (IkpipeError). Checked in row blocks: the temporaries stay small beside the array the memory
    bound counted."""
    count, first = 0, None
    for start in range(0, len(values), CHECK_ROWS):
        block = values[start:start + CHECK_ROWS]
        bad = ~(np.abs(block) <= MAX_MAGNITUDE)   # NaN compares False: counted too
        if bad.any():
            count += int(np.count_nonzero(bad))
            first = float(block[bad].flat[0]) if first is None else first
    if count:
        raise IkpipeError(f"{where} holds {count} value(s) that are not finite or larger than "
                          f"{MAX_MAGNITUDE:g} in size (e.g. {first!r}); the dataset is corrupt: {redo}")
    return values


def dataset_region(path: str | Path, dof: int):
    """The working region a dataset of a ``dof``-joint robot was drawn from
    (:class:`ikpipe.region.Region`), or None for the whole joint box (and for datasets written
    before regions existed)."""
    from .region import Region

    text = read_attrs(path).get("region")
    try:
        doc = json.loads(text) if text else None
    except (TypeError, ValueError, RecursionError) as exc:
        raise IkpipeError(f"dataset {path}: its stored region is damaged ({type(exc).__name__}); resample "
                          "it with `ikpipe sample`") from None
    try:
        return None if doc is None else Region.from_dict(doc, dof)
    except ValueError as exc:
        raise IkpipeError(f"dataset {path}: its stored region is damaged ({exc}); resample it with "
                          "`ikpipe sample`") from None


def dataset_robot(path: str | Path) -> Robot:
    """The robot a dataset was sampled for, rebuilt from its stored robot file text."""
    with _open(path) as h5:
        return _stored_robot(h5, path)


def _stored_robot(h5: h5py.File, path) -> Robot:
    text = h5.attrs.get("robot_yaml")
    if not isinstance(text, str):
        raise IkpipeError(f"dataset {path} has no robot_yaml attribute (the robot file it was sampled with); "
                          "it is damaged or from another tool: resample it with `ikpipe sample`")
    return Robot.from_yaml_text(text, f"{path}:robot_yaml")
