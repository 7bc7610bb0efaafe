"""The configurations a dataset holds, drawn and labelled (thesis §5.2.1, §5.3): a seeded joint
stream (uniform or Sobol'), the labels of eq. 2.24, and the streams that keep only what lies in the
working region (a joint/task region by rejection, a ``task`` region by reaching targets,
:mod:`ikpipe.taskspace`). The stream is consumed chunk by chunk in the calling thread and labelled
on a thread pool a few chunks ahead, so the result is that of one thread.
"""

from __future__ import annotations

import collections
import functools
import itertools
import warnings
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor

import numpy as np

from . import taskspace
from .errors import IkpipeError
from .kinematics import WORKERS, Robot, singular_values

FIELDS = ("q", "pose", "jacobian", "pinv")
"""The datasets each split stores."""
SAMPLERS = ("uniform", "sobol")
WRITE_CHUNK = 65_536
"""Configurations generated, labelled and written per step (bounds memory at any N)."""
LOOKAHEAD = WORKERS + 1
"""Chunks labelled ahead of the one being written: every worker stays busy while a chunk is
written; memory holds about LOOKAHEAD + 1 chunks (~50 MB each for titan2)."""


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
            labelled = ahead(pool, functools.partial(label, self.robot, damping=self.damping),
                              (self.stream.draw(k) for k in sizes))
            for k, fields in zip(sizes, labelled):
                self.draws += k
                self.kept += k
                yield fields
            return
        kept = ahead(pool, self._keep, map(self._draw, itertools.repeat(self._draw_chunk())))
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


def ahead(pool: Executor, fn: Callable, items: Iterator) -> Iterator:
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
