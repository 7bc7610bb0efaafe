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

import collections
import functools
import itertools
import json
import math
import warnings
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np

from . import DEFAULT_DAMPING, __version__, taskspace
from .errors import IkpipeError
from .fileio import atomic_output, check_hdf5_attributes, check_regular_file, new_hdf5
from .kinematics import WORKERS, Robot, check_damping, singular_values
from .resources import check_memory

FORMAT = "ikpipe-dataset"
FORMAT_VERSION = 2
"""2: ``sigma`` is derived on reading, no longer stored (version 1 files stored it; they read the same)."""
SPLITS = ("train", "val", "test")
FIELDS = ("q", "pose", "jacobian", "pinv")
"""The datasets each split stores."""
DERIVED = ("sigma",)
"""Fields :func:`read_split` computes from the stored ones: sigma ``(N, min(task, dof))`` = σ(J), descending."""
SAMPLERS = ("uniform", "sobol")
WRITE_CHUNK = 65_536
"""Configurations generated, labelled and written per step (bounds memory at any N)."""
LOOKAHEAD = WORKERS + 1
"""Chunks labelled ahead of the one being written: every worker stays busy while a chunk is
written; memory holds about LOOKAHEAD + 1 chunks (~50 MB each for titan2)."""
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


def check_seed(seed, what: str = "seed", bits: int = 63) -> None:
    """IkpipeError unless ``seed`` is a whole number from 0 to 2^``bits`` − 1: by default what numpy and
    an HDF5 attribute both take; a consumer of fewer bits (Optuna's sampler: 32) says so."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**bits:
        raise IkpipeError(f"{what} must be a whole number from 0 to 2**{bits} - 1, got {seed!r}")


class JointSampler:
    """Seeded stream of joint configurations within the robot's limits.

    With ``corners`` the first two configurations are the all-minimum and
    all-maximum ones, as the thesis adds them "for the exact universe of
    discourse" (§5.2.1: 10,000 random + 2 = 10,002). ``uniform`` draws iid
    uniform values; ``sobol`` a scrambled Sobol' sequence (lower discrepancy).
    Drawing in chunks gives exactly the same stream as one large draw.
    """

    def __init__(self, robot: Robot, sampler: str, seed: int, corners: bool = True, box=None):
        if sampler not in SAMPLERS:
            raise IkpipeError(f"unknown sampler {sampler!r}; choose one of {', '.join(SAMPLERS)}")
        check_seed(seed)
        self.robot = robot
        self.lower, self.upper = (robot.lower, robot.upper) if box is None else (np.asarray(b, np.float64)
                                                                                 for b in box)
        self._pending = [self.lower[None, :], self.upper[None, :]] if corners else []
        if sampler == "uniform":
            rng = np.random.default_rng(seed)
            self._unit = lambda k: rng.random((k, robot.dof))
        else:
            from scipy.stats import qmc  # slow to import; only the sobol sampler needs it

            engine = qmc.Sobol(d=robot.dof, scramble=True, seed=seed)
            self._unit = functools.partial(_sobol_draw, engine)

    def draw(self, k: int) -> np.ndarray:
        """The next ``k`` configurations, ``(k, dof)`` float64."""
        head = []
        while self._pending and k - sum(len(h) for h in head) > 0:
            head.append(self._pending.pop(0))
        rest = k - sum(len(h) for h in head)
        unit = self._unit(rest) if rest else np.empty((0, self.robot.dof))
        body = self.lower + unit * (self.upper - self.lower)
        return np.concatenate(head + [body]) if head else body


def _sobol_draw(engine, k: int) -> np.ndarray:
    # scipy warns unless every draw is a power of two; the prefix of a Sobol'
    # sequence is still low-discrepancy, which is all the sampler promises.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return engine.random(k)


def label(robot: Robot, q: np.ndarray, damping: float) -> dict[str, np.ndarray]:
    """All dataset fields for configurations q ``(N, dof)``.

    Returns q, pose ``(N, 4, 4)``, jacobian ``(N, task, dof)`` and pinv
    ``(N, dof, task)`` = Jᵀ(JJᵀ + λ²I)⁻¹ (eq. 2.24).
    """
    pose, jac, pinv = robot.fk_jacobian_dls(q, damping)
    return {"q": q, "pose": pose, "jacobian": jac, "pinv": pinv}


MIN_ACCEPTANCE = 1e-4
"""A region that keeps fewer of its draws than this is refused: it is (almost) empty."""

MAX_DRAWS = 500_000_000
"""A region whose acceptance would need more draws than this for ``n`` samples is refused."""


class RegionStream:
    """Labelled configurations of ``stream`` kept where they lie in ``region`` (None: all kept).

    Without a region every draw is kept and drawn exactly as requested (the dataset's bytes
    do not depend on the chunking). With one, draws come in chunks of WRITE_CHUNK; a draw is
    kept when its pose satisfies the task region (FK first: cheaper than labelling) and its
    σ_min(J) the conditioning rule. Counts: ``draws``, ``kept``, ``dropped_conditioning``.
    """

    def __init__(self, robot: Robot, stream: JointSampler, damping: float, region=None):
        self.robot, self.stream, self.damping, self.region = robot, stream, damping, region
        self.draws = self.kept = 0
        self.counts = {"dropped_conditioning": 0}
        self._buffer: list[dict[str, np.ndarray]] = []
        self._buffered = 0

    def _draw(self, k: int) -> np.ndarray:
        """The next ``k`` draws of the stream (in the calling thread, in order)."""
        return self.stream.draw(k)

    def _draw_chunk(self) -> int:
        """Draws per chunk filtered on the pool."""
        return WRITE_CHUNK

    def batches(self, sizes: Iterable[int], n_total: int, pool: Executor) -> Iterator[dict[str, np.ndarray]]:
        """The fields (see :func:`label`) of the next kept configurations, one batch of each size in
        ``sizes``. Drawn chunks are filtered and labelled on ``pool``, up to :data:`LOOKAHEAD` chunks
        ahead; the draws happen here, in order, and the counts follow what was consumed, so the result
        is that of one thread."""
        if self.region is None:
            sizes = list(sizes)
            labelled = _ahead(pool, functools.partial(label, self.robot, damping=self.damping),
                              (self.stream.draw(k) for k in sizes))
            for k, fields in zip(sizes, labelled):
                self.draws += k
                self.kept += k
                yield fields
            return
        kept = _ahead(pool, self._keep, map(self._draw, itertools.repeat(self._draw_chunk())))
        for k in sizes:
            while self._buffered < k:
                self._add(*next(kept), n_total)
            joined = {key: np.concatenate([b[key] for b in self._buffer]) for key in FIELDS}
            rest = {key: v[k:] for key, v in joined.items()}
            self._buffer, self._buffered = [rest], len(rest["q"])
            yield {key: v[:k] for key, v in joined.items()}

    def _keep(self, q: np.ndarray) -> tuple[int, dict[str, np.ndarray], dict[str, int]]:
        """The draws q ``(WRITE_CHUNK, dof)`` → their count, the kept ones' fields, the counts of the
        dropped ones (on a pool thread: reads nothing that changes)."""
        draws = len(q)
        q = q[self.region.task_inside(self.robot, self.robot.fk(q))] if self.region.has_task_region else q
        fields, dropped = self._condition(label(self.robot, q, self.damping))
        return draws, fields, {"dropped_conditioning": dropped}

    def _condition(self, fields: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
        """The fields of the configurations the conditioning rule keeps, and how many it dropped."""
        if self.region.min_sigma is None:
            return fields, 0
        good = singular_values(fields["jacobian"])[:, -1] >= self.region.min_sigma
        return {key: v[good] for key, v in fields.items()}, int(np.count_nonzero(~good))

    def _add(self, draws: int, fields: dict[str, np.ndarray], counts: dict[str, int], n_total: int) -> None:
        self.draws += draws
        for key, value in counts.items():
            self.counts[key] += value
        self.kept += len(fields["q"])
        self._buffer.append(fields)
        self._buffered += len(fields["q"])
        rate = self.kept / self.draws
        if rate < MIN_ACCEPTANCE or n_total / rate > MAX_DRAWS:
            raise IkpipeError(
                f"the working region keeps {self.kept:,} of {self.draws:,} draws (acceptance {rate:.2%}); "
                f"{n_total:,} samples need an acceptance of at least {max(MIN_ACCEPTANCE, n_total / MAX_DRAWS):.2g} "
                f"(at most {MAX_DRAWS:,} draws); widen radius/box or cone_deg, lower min_sigma, or narrow "
                "joints_deg around the reference")


TASK_CHUNK = 4_096
"""Targets a task region reaches per chunk (each costs ~100 Newton steps)."""


class TaskRegionStream(RegionStream):
    """A ``task`` region's configurations (:mod:`ikpipe.taskspace`): each chunk's targets drawn from
    one seeded uniform stream in the calling thread, reached and labelled on the pool. Counts also
    ``unreached`` and ``off_branch``."""

    def __init__(self, robot: Robot, seed: int, damping: float, region):
        check_seed(seed)
        taskspace.check_reference(robot, region)
        super().__init__(robot, None, damping, region)
        self.counts.update(unreached=0, off_branch=0)
        self._rng = np.random.default_rng(seed)

    def _draw(self, k: int) -> np.ndarray:
        return self._rng.random((k, taskspace.draw_width(self.robot)))

    def _draw_chunk(self) -> int:
        # most targets are reached, so a chunk ~ its kept samples: small chunks keep the work the
        # pool does ahead (LOOKAHEAD chunks) from dwarfing a small dataset
        return min(WRITE_CHUNK, TASK_CHUNK)

    def _keep(self, u: np.ndarray) -> tuple[int, dict[str, np.ndarray], dict[str, int]]:
        made = taskspace.generate(self.robot, self.region, u)
        fields, dropped = self._condition(label(self.robot, made.q, self.damping))
        return len(u), fields, {"dropped_conditioning": dropped, "unreached": made.unreached,
                                "off_branch": made.off_branch}


def _ahead(pool: Executor, fn: Callable, items: Iterator) -> Iterator:
    """``fn(item)`` of each item in order, computed on ``pool`` up to :data:`LOOKAHEAD` items ahead
    (``items`` is advanced in the calling thread). Work still queued when the caller stops is
    cancelled with the pool (``shutdown(cancel_futures=True)``)."""
    pending = collections.deque()
    for item in items:
        pending.append(pool.submit(fn, item))
        if len(pending) > LOOKAHEAD:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()


def check_storage(chunk_rows, compression, names=("chunk_rows", "compression")) -> None:
    """IkpipeError unless ``chunk_rows`` is None or a whole number from 1 to :data:`MAX_CHUNK_ROWS`
    and ``compression`` one of :data:`COMPRESSIONS`; ``names`` say where each came from."""
    if chunk_rows is not None and (isinstance(chunk_rows, bool) or not isinstance(chunk_rows, (int, np.integer))
                                   or not 1 <= chunk_rows <= MAX_CHUNK_ROWS):
        raise IkpipeError(f"{names[0]} must be a whole number of configurations per HDF5 chunk from 1 to "
                          f"{MAX_CHUNK_ROWS:,}, got {chunk_rows!r}; leave it out for contiguous storage (the fastest)")
    if compression not in COMPRESSIONS:
        raise IkpipeError(f"{names[1]} must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")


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
    step = WRITE_CHUNK if chunk_rows is None else max(1, WRITE_CHUNK // chunk_rows) * chunk_rows
    if region is not None and region.method == "task":
        if sampler != "uniform":
            raise IkpipeError(f"sampler {sampler!r} draws joint configurations, but a task region (method: task) "
                              "reaches targets drawn uniformly in the task region; use sampler uniform, or "
                              "method: rejection")
        stream = TaskRegionStream(robot, seed, damping, region)
    else:
        box = None if region is None else (region.joint_lower, region.joint_upper)
        stream = RegionStream(robot, JointSampler(robot, sampler, seed, corners, box), damping, region)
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
