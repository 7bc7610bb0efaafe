"""Numerics and hyper-parameters the Gaussian-kernel families (``rbf``, ``grnn``) share
(thesis §4.2.3-4.2.4, §6.3.2).

A neuron with centre c_j answers a_j(x) = exp(−(b·‖x − c_j‖)²) with
b = √(ln 2)/spread = 0.8326/spread, so a_j = 0.5 at distance ``spread`` (MATLAB
radbas/newrbe/newgrnn). Kernel sums are evaluated in blocks of query rows, so memory
stays bounded for any number of queries.

Inputs are the raw features by default (``input_scaling: none``, as MATLAB's
radial-basis networks have no input processing); outputs are not normalised (an
affine map per output commutes with both families' output layers). ``spread_search``
picks the spread from ``spread_grid`` by the validation-split MSE, or with
``spread_metric: median_abs`` by the median absolute error: the few near-singular
labels (|J†| up to 1/(2λ)) dominate any mean of squares and pull the choice to
spreads that are poor on every well-conditioned configuration (on planar3r the
MSE picks 0.05, whose circle J† error is 300× that of the median's 0.12).

With ``spread_unit: spacing`` the spread and the grid count in units of the training
inputs' median nearest-neighbour distance h (:func:`median_spacing`) rather than in input
units: a Gaussian's width relative to the sample spacing is what sets both the exact design's
conditioning and the estimate's smoothness, and h follows the robot's input count, its
region's size and the number of samples, so one grid serves every robot.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from typing import Annotated, Literal

from pydantic import Field

from ..errors import IkpipeError
from ..settings import Positive
from .base import Model
from .hyper import Hyper

B_FACTOR = math.sqrt(math.log(2.0))
"""b·spread: radbas(b·spread) = 0.5 (MATLAB writes 0.8326)."""

CHUNK_ELEMENTS = 1 << 16
"""Kernel entries evaluated per block (512 kB of float64): bounds prediction memory at any N, and
blocks that stay in cache ran ~2x faster than 32 MB ones (planar3r grnn, 10,002 neurons)."""

DEFAULT_SPREAD_GRID = (0.05, 0.07, 0.1, 0.14, 0.2, 0.28, 0.4, 0.56, 0.8, 1.0, 1.4, 2.0)
INPUT_SCALINGS = ("none", "minmax")
SPREAD_UNITS = ("input", "spacing")


class IllConditionedError(IkpipeError):
    """The exact RBF system is numerically singular for this spread and data."""


# -- kernel ----------------------------------------------------------------------------------------

def kernel_b(spread: float) -> float:
    """Hidden-layer bias b = √(ln 2)/spread (newrbe, newgrnn)."""
    return B_FACTOR / spread


def sq_distances(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances ``(M, Q)`` between ``x (M, d)`` and ``centres (Q, d)``.

    Summed dimension by dimension as (x_k − c_k)², not as ‖x‖² + ‖c‖² − 2x·c, so a
    sample's distance to itself is exactly 0 and the C export computes the same sums.
    SciPy's cdist does exactly that in one compiled pass (6× faster than a numpy loop over
    the dimensions, which streams an (M, Q) temporary per dimension).
    """
    return cdist(np.asarray(x, np.float64), np.asarray(centres, np.float64), "sqeuclidean")


def gaussian(x: np.ndarray, centres: np.ndarray, b: float) -> np.ndarray:
    """Hidden-layer outputs a = exp(−b²‖x − c‖²) ``(M, Q)`` for ``x (M, d)``, ``centres (Q, d)``."""
    out = sq_distances(x, centres)
    out *= -(b * b)
    return np.exp(out, out=out)


def row_blocks(n_rows: int, n_cols: int) -> Iterator[slice]:
    """Row slices of at most ``CHUNK_ELEMENTS / n_cols`` rows covering ``range(n_rows)``."""
    step = max(1, CHUNK_ELEMENTS // max(1, n_cols))
    for start in range(0, n_rows, step):
        yield slice(start, min(start + step, n_rows))


def median_spacing(x: np.ndarray) -> float:
    """Median over the rows of ``x (N, d)`` of the distance to the nearest other row (input units).

    IkpipeError if it is 0 (more than half the inputs repeat), which leaves no spacing to count in.
    """
    distance = cKDTree(x).query(x, k=2)[0][:, 1]
    spacing = float(np.median(distance))
    if not spacing > 0:
        raise IkpipeError("spread_unit spacing: most training inputs repeat (median nearest-neighbour "
                          "distance 0); sample a dataset without duplicates or set spread_unit: input")
    return spacing


# -- spread search -------------------------------------------------------------------------------------

def search_spread(grid, fit: Callable[[float], object], val_error: Callable[[object], float],
                  key: str = "val_mse"):
    """Pick the spread of ``grid`` whose fitted state has the smallest validation error.

    ``fit(spread) -> state`` may raise :class:`IllConditionedError` (that spread is
    skipped, its error recorded as inf). Returns (best spread, its state, table of
    {"spread", key} for every candidate). IkpipeError if no spread worked.
    """
    best, table = None, []
    for spread in grid:
        try:
            state = fit(float(spread))
        except IllConditionedError:
            table.append({"spread": float(spread), key: math.inf})
            continue
        err = float(val_error(state))
        table.append({"spread": float(spread), key: err})
        if best is None or err < best[1]:
            best = (float(spread), err, state)
    if best is None:
        raise IkpipeError(f"spread search: every spread of {list(grid)} gave an ill-conditioned design; "
                          "try smaller spreads or regularization > 0")
    return best[0], best[2], table


def mse(pred: np.ndarray, target: np.ndarray) -> float:
    """Mean squared error over all samples and outputs."""
    return float(np.mean((pred - target) ** 2))


def median_abs(pred: np.ndarray, target: np.ndarray) -> float:
    """Median absolute error over all samples and outputs."""
    return float(np.median(np.abs(pred - target)))


SPREAD_METRICS = {"mse": mse, "median_abs": median_abs}


# -- the shared base class ---------------------------------------------------------------------------

class KernelHyper(Hyper):
    """The Gaussian-kernel families' shared hyper-parameters: the ``spread`` (or, with ``spread_search``,
    the ``spread_grid`` scored on the validation split by ``spread_metric``), in units of ``spread_unit``
    (``input``, or ``spacing``: the inputs' median nearest-neighbour distance), and ``input_scaling``."""

    spread: Positive = 1.0
    spread_search: bool = False
    spread_grid: Annotated[tuple[Positive, ...], Field(strict=False, min_length=1)] = DEFAULT_SPREAD_GRID
    spread_metric: Literal[tuple(SPREAD_METRICS)] = "mse"
    spread_unit: Literal[SPREAD_UNITS] = "input"
    input_scaling: Literal[INPUT_SCALINGS] = "none"


class KernelModel(Model):
    """Hyper-parameters and input scaling shared by the Gaussian-kernel families (rbf, grnn)."""

    normalise_outputs = False    # affine output maps commute with both output layers
    Hyper = KernelHyper

    @property
    def normalise_inputs(self) -> bool:
        return self.hyper.input_scaling == "minmax"

    def without_validation(self) -> str | None:
        """A spread search scores its spreads on the val split: without one the given spread is used."""
        if not self.hyper.spread_search:
            return None
        self.hyper = self.hyper.model_copy(update={"spread_search": False})
        return f"no spread search (spread {self.hyper.spread})"

    def _spreads(self, x: np.ndarray, val, info: dict) -> list[float]:
        """The spreads to try, in input units, for training inputs ``x (N, n_in)``: the grid when
        searching (needs a validation split), else the one spread; with ``spread_unit: spacing``
        both are multiples of :func:`median_spacing` (recorded as ``info["input_spacing"]``)."""
        unit = 1.0
        if self.hyper.spread_unit == "spacing":
            unit = info["input_spacing"] = median_spacing(x)
        if not self.hyper.spread_search:
            return [unit * float(self.hyper.spread)]
        if val is None:
            raise IkpipeError(f"{self.family}: spread_search needs a validation split; sample the dataset "
                              "with a non-zero val fraction or set spread_search: false")
        return [unit * float(s) for s in self.hyper.spread_grid]

    def _search(self, spreads, fit, predict, val):
        """search_spread scoring ``predict(state, x_val)`` against ``val = (x_val, y_val)`` by ``spread_metric``."""
        metric = self.hyper.spread_metric
        error = SPREAD_METRICS[metric]
        return search_spread(spreads, fit, lambda s: error(predict(s, val[0]), val[1]), f"val_{metric}")
