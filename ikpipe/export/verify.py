"""Self-verification shared by every exporter: test configurations, the error
measure, and the failure that stops an export.

An export reports success only after its artifact reproduced the Python
reference on ``N_VERIFY`` seeded, in-limit configurations, and,
for a model trained on a working region that part of them leaves, up to
``N_VERIFY / 2`` more drawn inside the region (:func:`model_configurations`), so
that both outcomes of the region guard are checked.

Error measure. For configuration n with reference output vector b_n (the J†
elements, or the joint values after one step) and exported output a_n,

    err[n, e] = |a[n, e] − b[n, e]| / max(1, max_e' |b[n, e']|)

i.e. the error of each element relative to the largest magnitude of that
configuration's output (the matrix-norm notion of relative error; a plain
elementwise ratio is meaningless for elements that are zero or the product of
cancellation), and absolute where the whole output is below 1. Non-finite
values in either output count as infinite error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sampling import JointSampler
from ..kinematics import Robot
from ..region import OUTSIDE_JOINT_BOX, OUTSIDE_TASK_REGION

N_VERIFY = 1000
"""Configurations every export is checked on (at least 1,000)."""

MAX_VERIFY = 1_000_000
"""Most configurations an export may be checked on: the configurations, the outputs compared and
the C harness's text files stay within about 2 GB for a 6 x 6 J†."""

C_TOLERANCE = 1e-12
"""Largest accepted error of float64 C against Python."""

ONNX_TOLERANCE = 1e-5
"""Largest accepted error of the float32 ONNX graph against Python."""


class VerificationError(Exception):
    """An exported artifact does not reproduce the Python reference.

    Not an IkpipeError: the input was fine, the artifact is wrong, and the CLI
    exits 1 (not 2). The message says which output element and configuration.
    """


@dataclass(frozen=True)
class Check:
    """Outcome of one comparison: worst error, worst error / allowed error, and where."""

    what: str
    max_error: float
    tolerance: float
    max_ratio: float
    n: int
    worst_config: int
    worst_element: int
    note: str = ""
    outside: int | None = None   # status checks: configurations outside the model's region

    def as_dict(self) -> dict:
        out = {"what": self.what, "max_relative_error": self.max_error, "tolerance": self.tolerance,
               "max_error_over_allowed": self.max_ratio, "configurations": self.n,
               "worst_configuration": self.worst_config, "worst_element": self.worst_element}
        if self.outside is not None:
            out["outside_region"] = self.outside
        return {**out, "note": self.note} if self.note else out


def configurations(robot: Robot, n: int = N_VERIFY, seed: int = 0) -> np.ndarray:
    """``(n, dof)`` seeded in-limit configurations: the all-minimum and all-maximum
    corners, then uniform draws (the dataset sampler's stream)."""
    return JointSampler(robot, "uniform", seed, corners=True).draw(n)


INSIDE_DRAWS = 200
"""Draws per wanted configuration :func:`model_configurations` spends looking inside a region."""


def model_configurations(model, robot: Robot, n: int = N_VERIFY, seed: int = 0) -> np.ndarray:
    """Configurations ``(n + m, dof)`` a model's exports are checked on: the ``n`` of
    :func:`configurations` (the whole joint box), then, when some of them lie outside the
    model's region (``model.region_status != 0``), ``m <= n // 2`` drawn uniformly in the
    region's joint box (seed ``seed + 2``) and kept where the status is 0 (m = 0 when at most
    INSIDE_DRAWS · n // 2 draws find none)."""
    q = configurations(robot, n, seed)
    region, want = getattr(model, "region_", None), n // 2
    if region is None or want == 0 or not np.any(model.region_status(q)):
        return q
    sampler = JointSampler(robot, "uniform", seed + 2, corners=False, box=(region.joint_lower, region.joint_upper))
    kept, found = [], 0
    for _ in range(INSIDE_DRAWS // 10):
        draw = sampler.draw(10 * want)
        kept.append(draw[model.region_status(draw) == 0])
        found += len(kept[-1])
        if found >= want:
            break
    return np.concatenate([q, *kept])[:n + want]


def relative_error(actual: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """``err (N, k)`` of the module docstring for ``actual``, ``expected`` of shape ``(N, k)``."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    scale = np.maximum(1.0, np.max(np.abs(expected), axis=1, keepdims=True))
    err = np.abs(actual - expected) / scale
    bad = ~(np.isfinite(actual) & np.isfinite(expected))
    return np.where(bad, np.inf, err)


def check(what: str, actual: np.ndarray, expected: np.ndarray, tolerance: float, q: np.ndarray,
          element_name=None, allowed: np.ndarray | None = None, note: str = "") -> Check:
    """Compare ``actual`` with ``expected`` (both ``(N, k)``) at configurations ``q (N, dof)``.

    The allowed error is ``tolerance``, or per configuration ``allowed (N,)`` (for a
    computation whose conditioning varies, see :mod:`.dls_c`). Returns the
    :class:`Check`; raises :class:`VerificationError` naming the element
    (``element_name(e)`` if given) and configuration where the error most exceeds
    the allowed one.
    """
    if np.shape(actual) != np.shape(expected):
        raise VerificationError(f"{what}: output shape {np.shape(actual)} differs from the "
                                f"Python reference's {np.shape(expected)}")
    err = relative_error(actual, expected)
    limit = np.full(len(err), float(tolerance)) if allowed is None else np.asarray(allowed, np.float64)
    ratio = err / limit[:, None]
    n, e = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    result = Check(what, float(err.max()), float(tolerance), float(ratio[n, e]), len(err), int(n), int(e), note)
    if not result.max_ratio <= 1.0:
        name = element_name(int(e)) if element_name else f"element {e}"
        raise VerificationError(
            f"{what} differs from Python at configuration #{n} q = {np.array2string(q[n], precision=17)}, "
            f"{name}: exported {float(actual[n, e])!r}, Python {float(expected[n, e])!r}, relative error "
            f"{float(err[n, e]):.3g} > allowed {float(limit[n]):.3g} "
            f"(error = |a - b| / max(1, max |b| of that configuration){'; ' + note if note else ''})")
    return result


def status_check(what: str, actual: np.ndarray, expected: np.ndarray, q: np.ndarray) -> Check:
    """Compare region statuses ``(N,)`` (int; 0 inside, else OUTSIDE_* bits) exactly at ``q (N, dof)``.

    Returns a :class:`Check` whose ``outside`` counts the configurations with a non-zero
    expected status; raises :class:`VerificationError` naming the first mismatching one.
    """
    actual, expected = np.asarray(actual), np.asarray(expected, np.int64)
    if actual.shape != expected.shape:
        raise VerificationError(f"{what}: {actual.shape} statuses, expected {expected.shape}")
    wrong = np.flatnonzero(actual != expected)
    if len(wrong):
        k = int(wrong[0])
        raise VerificationError(
            f"{what} differs from Python at configuration #{k} q = {np.array2string(q[k], precision=17)}: "
            f"exported status {int(actual[k])}, Python {int(expected[k])} ({OUTSIDE_JOINT_BOX}: outside the "
            f"joint box, {OUTSIDE_TASK_REGION}: outside the task region); {len(wrong)} of {len(expected)} "
            "configurations differ")
    bits = [int(np.count_nonzero(expected & bit)) for bit in (OUTSIDE_JOINT_BOX, OUTSIDE_TASK_REGION)]
    outside = int(np.count_nonzero(expected))
    note = (f"{outside} of {len(expected)} configurations outside the region ({bits[0]} outside the joint box, "
            f"{bits[1]} outside the task region); statuses equal exactly")
    return Check(what, 0.0, 0.0, 0.0, len(expected), 0, 0, note, outside)


SUM_ROUNDING = 16
"""Ulps of the summed terms' magnitude allowed where a model's outputs are long cancelling sums."""


def rbf_output_sum_scale(model, q: np.ndarray) -> np.ndarray:
    """Per configuration ``q (N, dof)`` of an rbf model, the largest Σ_j |a_j·w_jk| + |bias_k|
    over the outputs, in J† units ``(N,)``: the size of the terms whose cancellation an
    exact design's large weights rely on."""
    # lazy: the DLS export verifies with this module and needs no model family
    from ..models.rbf import rbf_predict

    scale = np.zeros(len(q))
    for sub, u in model.normalised_inputs(q):
        half = (np.asarray(sub["y_max"]) - np.asarray(sub["y_min"])) / 2.0
        # a_j ≥ 0, so the network with |weights| and |bias| sums the magnitudes of the terms
        terms = rbf_predict(u, sub["centres"], np.abs(sub["weights"]), np.abs(sub["bias"]), float(sub["b"]))
        scale = np.maximum(scale, (terms * half).max(axis=1))
    return scale


OUTPUT_SUM_SCALES = {"rbf": rbf_output_sum_scale}
"""Family → ``scale(model, q) -> (N,)`` for the families whose outputs are long cancelling sums."""


def model_allowed_error(model, q: np.ndarray, pinv: np.ndarray, tolerance: float) -> tuple[np.ndarray | None, str]:
    """Per-configuration allowed error for ``model``'s exports, ``(N,)``, and a note; (None, "")
    when the fixed ``tolerance`` applies.

    A family whose output is a sum of large, cancelling terms (the exact RBF: weights up
    to ~1e5 for outputs of ~1) has an entry in :data:`OUTPUT_SUM_SCALES` giving the largest
    Σ|term| of an output in label units. Two correct float64 evaluations that sum in
    different orders (BLAS in Python, index order in C) differ by up to a few ulps of
    that sum, so the allowed error is max(tolerance, SUM_ROUNDING·ε·Σ|term| / max(1, |J†|)).
    A wrong weight or index still gives errors of order one.
    """
    sum_scale = OUTPUT_SUM_SCALES.get(model.family)
    if sum_scale is None:
        return None, ""
    scale = np.maximum(1.0, np.max(np.abs(pinv), axis=1))
    allowed = np.maximum(tolerance, SUM_ROUNDING * np.finfo(np.float64).eps * sum_scale(model, q) / scale)
    return allowed, f"allowed error max({tolerance:g}, {SUM_ROUNDING}·eps·sum|terms|/max(1,|J†|)) per configuration"


def pinv_element_name(task_dim: int):
    """``e ↦ "J†[r+1, c+1] (pinv[e])"``: names a flattened J† element 1-based like the thesis."""
    return lambda e: f"J†[{e // task_dim + 1},{e % task_dim + 1}] (pinv[{e}])"


def step_reference(q: np.ndarray, pinv: np.ndarray, xdot: np.ndarray, dt: float) -> np.ndarray:
    """One step of Figure 6-24 (steps 4-5): q + dt · J†·ẋ. ``q (N, dof)``, ``pinv (N, dof*task)``,
    ``xdot (N, task)`` → ``(N, dof)``."""
    dof = q.shape[1]
    jp = pinv.reshape(len(q), dof, -1)
    return q + dt * np.einsum("nrc,nc->nr", jp, xdot)
