"""What a working region holds, before any training: its configurations, their conditioning, the
nearest singularity and the solution branch (``ikpipe region``).

A region (:mod:`ikpipe.region`) is drawn here as :mod:`ikpipe.dataset` draws it, from one seeded
uniform stream (``numpy.random.default_rng(seed)``) in chunks of :data:`CHUNK` draws:

- ``method: task``: ``rng.random((k, taskspace.draw_width(robot)))`` per chunk, the configurations
  :func:`ikpipe.taskspace.generate` reaches from the reference (counts: unreached, off-branch);
- ``method: rejection`` (and no region at all, the whole joint box): ``rng.random((k, dof))`` mapped
  uniformly onto the region's joint box, kept where :meth:`Region.status` is 0 (count: outside);

then the conditioning rule (``min_sigma``) drops what the dataset would drop. Since the chunks come
from one stream and both generators work row by row, the result does not depend on :data:`CHUNK`.

The figures (thesis §2.5): σ_min(J), the smallest singular value of the task Jacobian (the distance
to a singularity, where J loses rank), and max|J†|, the largest element of the DLS inverse
J† = Jᵀ(JJᵀ + λ²I)⁻¹ (eq. 2.24), which at a singularity is bounded by 1/(2λ) instead of growing
without bound; a learned J† must fit what the data hold of both. The nearest singular configuration
is found by descending σ_min from the region's worst-conditioned configuration (:func:`descend`).

Units: joint values in rad (revolute) or the robot's length unit (prismatic); the report's
``scale`` turns them into degrees for display. J's linear rows are in length unit per rad (per
length unit for a prismatic joint), its angular rows in rad per rad, and σ_min with them.
Everything here takes values (a :class:`~ikpipe.kinematics.Robot`, a
:class:`~ikpipe.region.Region`) and prints nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import taskspace
from .errors import IkpipeError
from .kinematics import Robot, check_damping, singular_values
from .region import Region

CHUNK = 4096
"""Draws generated, labelled and reduced at a time (memory stays bounded for any ``n``)."""

MAX_DRAWS = 1_000_000
"""Most draws of one report (a task region reaches about 3,000 targets/s)."""

SINGULAR_SIGMA = 1e-6
"""σ_min(J) below which a configuration counts as singular (J's units, module docstring)."""

DESCENT_STEPS = 200
"""Default step budget of :func:`descend`."""

MAX_STEP = math.radians(5.0)
"""Longest joint-space step of the descent (rad, or length unit for a prismatic joint)."""

FD_STEP = 1e-6
"""Central-difference step of ∂J/∂q_i in the σ_min gradient (rad or length unit)."""

LINE_SEARCH_HALVINGS = 30
"""Halvings of a descent step tried before the descent counts as stalled."""

SIGMA_LEVELS = {"min": 0.0, "1%": 0.01, "5%": 0.05, "50%": 0.5}
"""σ_min(J) quantiles reported: the low tail, where the labels are worst conditioned."""

PINV_LEVELS = {"50%": 0.5, "95%": 0.95, "99%": 0.99, "max": 1.0}
"""max|J†| quantiles reported: the high tail, which rules a squared-error fit."""


@dataclass(frozen=True)
class Draws:
    """The configurations a region keeps of ``drawn`` draws: q ``(kept, dof)`` in draw order, and how
    many of the rest were ``unreached`` or ``off_branch`` (task method), ``outside`` the region
    (rejection) or ``dropped_conditioning`` (σ_min below the region's ``min_sigma``); with
    ``sigma_min`` ``(kept,)`` of their task Jacobians."""

    q: np.ndarray
    sigma_min: np.ndarray
    drawn: int
    unreached: int = 0
    off_branch: int = 0
    outside: int = 0
    dropped_conditioning: int = 0


@dataclass(frozen=True)
class Descent:
    """The end of :func:`descend`: q ``(dof,)``, σ_min(J) there, the steps taken of the ``budget``,
    whether σ_min fell below the tolerance (``found``), and the joints resting on a limit (0-based
    indices). Not found with ``steps < budget``: the descent stalled."""

    q: np.ndarray
    sigma: float
    steps: int
    budget: int
    found: bool
    at_limit: tuple[int, ...]


@dataclass(frozen=True)
class Singular:
    """The nearest singular configuration: the descent from the region's configuration ``start``
    (index into the report's q, the smallest σ_min), the region's configuration ``nearest`` (index)
    closest to where it ended, and the joint-space distances (deg for revolute joints, the length
    unit for prismatic ones, 2-norm over the joints; continuous joints wrapped) from it and from the
    reference."""

    descent: Descent
    start: int
    nearest: int
    distance_nearest: float
    distance_reference: float


@dataclass(frozen=True)
class Branch:
    """The solution branch. ``redundancy`` = dof − task rows (0: square J; > 0: redundant, no det J;
    < 0: fewer joints than task rows). For a square J: ``reference_sign`` of det J at the reference
    (−1, 0, +1) and ``same_share``, the share of the region's configurations with that sign."""

    redundancy: int
    reference_sign: int | None = None
    same_share: float | None = None


@dataclass(frozen=True)
class RegionReport:
    """Everything ``ikpipe region`` shows of a region (module docstring for units).

    ``draws``: the configurations and counts; ``span_lower``/``span_upper``, ``box_lower``/
    ``box_upper``, ``limit_lower``/``limit_upper`` ``(dof,)``: the range the configurations span,
    the region's joint box, the robot's limits; ``scale`` ``(dof,)``: display factor (180/π for a
    revolute joint, 1 for a prismatic one); ``pinv_max`` ``(kept,)``: max|J†| at ``damping`` λ;
    ``sigma_quantiles`` (:data:`SIGMA_LEVELS`) and ``pinv_quantiles`` (:data:`PINV_LEVELS`)."""

    method: str
    draws: Draws
    span_lower: np.ndarray
    span_upper: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray
    limit_lower: np.ndarray
    limit_upper: np.ndarray
    scale: np.ndarray
    damping: float
    pinv_max: np.ndarray
    sigma_quantiles: dict[str, float]
    pinv_quantiles: dict[str, float]
    singular: Singular
    branch: Branch


def display_scale(robot: Robot) -> np.ndarray:
    """``(dof,)``: 180/π for a revolute joint (rad → deg), 1 for a prismatic one (length unit)."""
    return np.array([180.0 / math.pi if j.revolute else 1.0 for j in robot.joints])


def check_draws(n, seed) -> None:
    """IkpipeError unless ``n`` is a whole number of draws in [1, :data:`MAX_DRAWS`] and ``seed`` one
    numpy takes (0 … 2⁶³ − 1)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_DRAWS:
        raise IkpipeError(f"n, the number of draws (--n), must be a whole number from 1 to {MAX_DRAWS:,}, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise IkpipeError(f"seed must be a whole number from 0 to 2**63 - 1, got {seed!r}")


def draw_configurations(robot: Robot, region: Region, n: int, seed: int,
                        progress: Callable[[int, int], None] | None = None) -> Draws:
    """The configurations ``region`` keeps of ``n`` draws of the stream seeded ``seed`` (module
    docstring), with their σ_min(J) ``(kept,)``; ``progress(done, n)`` after each chunk. IkpipeError
    for a singular reference of a task region (:func:`ikpipe.taskspace.check_reference`)."""
    check_draws(n, seed)
    if region.method == "task":
        taskspace.check_reference(robot, region)
    rng = np.random.default_rng(seed)
    parts, sigmas = [], []
    counts = dict.fromkeys(("unreached", "off_branch", "outside", "dropped_conditioning"), 0)
    done = 0
    while done < n:
        k = min(CHUNK, n - done)
        if region.method == "task":
            made = taskspace.generate(robot, region, rng.random((k, taskspace.draw_width(robot))))
            q = made.q
            counts["unreached"] += made.unreached
            counts["off_branch"] += made.off_branch
        else:
            q = region.joint_lower + rng.random((k, robot.dof)) * (region.joint_upper - region.joint_lower)
            inside = region.status(robot, q) == 0
            counts["outside"] += int(np.count_nonzero(~inside))
            q = q[inside]
        sigma = sigma_min(robot, q)
        if region.min_sigma is not None:
            good = sigma >= region.min_sigma
            counts["dropped_conditioning"] += int(np.count_nonzero(~good))
            q, sigma = q[good], sigma[good]
        parts.append(q)
        sigmas.append(sigma)
        done += k
        if progress is not None:
            progress(done, n)
    return Draws(np.concatenate(parts), np.concatenate(sigmas), n, **counts)


def sigma_min(robot: Robot, q: np.ndarray) -> np.ndarray:
    """σ_min(J) of configurations q ``(N, dof)``: ``(N,)``, the smallest singular value of the task
    Jacobian (0 at a singularity, thesis §2.5)."""
    if len(q) == 0:
        return np.empty(0)
    return singular_values(robot.jacobian(q))[:, -1]


def pinv_max(robot: Robot, q: np.ndarray, damping: float) -> np.ndarray:
    """max|J†| of configurations q ``(N, dof)``: ``(N,)``, the largest element magnitude of the DLS
    inverse at damping λ (thesis §2.5.3, eq. 2.24; at most about 1/(2λ) near a singularity)."""
    out = np.empty(len(q))
    for start in range(0, len(q), CHUNK):
        chunk = q[start:start + CHUNK]
        out[start:start + len(chunk)] = np.abs(robot.dls(chunk, damping)).max(axis=(1, 2))
    return out


def quantiles(values: np.ndarray, levels: dict[str, float]) -> dict[str, float]:
    """``numpy.quantile`` of ``values`` at each level (default linear interpolation): name → value."""
    found = np.quantile(values, list(levels.values()))
    return {name: float(v) for name, v in zip(levels, found)}


def rank_residual(robot: Robot, q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """σ_min(J) at one configuration q ``(dof,)``, its gradient ``(dof,)``, and the derivative
    ``(c, dof)`` of the rank residual whose first entry is σ_min.

    The gradient is the SVD's analytic derivative of a simple singular value,
    dσ/dq_i = u_minᵀ (∂J/∂q_i) v_min, with u_min, v_min the singular vectors of σ_min and ∂J/∂q_i by
    central differences of the geometric Jacobian (step :data:`FD_STEP`; the 2·dof Jacobians in one
    batch). J (m × n) losing one rank is a condition of codimension c = |n − m| + 1 in joint space,
    so for a redundant arm σ_min is a cone around
    the singular set, not a plane; the residual r = u_minᵀ J [v_min, V₀] (V₀ the right null vectors,
    m ≤ n), or [u_min, U₀]ᵀ J v_min (m > n), is r = (σ_min, 0, …) at q and its derivative rows are
    u_minᵀ (∂J/∂q_i) v for each such pair, the first of them the gradient.
    """
    jac = robot.jacobian(q[None, :])[0]
    u, s, vt = np.linalg.svd(jac, full_matrices=True)
    m, n = jac.shape
    rank = min(m, n)
    shifts = FD_STEP * np.eye(robot.dof)
    probes = robot.jacobian(np.concatenate([q + shifts, q - shifts]))
    d_jac = (probes[:robot.dof] - probes[robot.dof:]) / (2 * FD_STEP)      # (dof, task, dof)
    if m <= n:
        left, right = u[:, rank - 1:rank], np.concatenate([vt[rank - 1:rank], vt[rank:]]).T
    else:
        left, right = np.concatenate([u[:, rank - 1:rank], u[:, rank:]], axis=1), vt[rank - 1:rank].T
    derivative = np.einsum("ia,kij,jb->abk", left, d_jac, right).reshape(-1, robot.dof)
    return float(s[rank - 1]), derivative[0], derivative


def sigma_gradient(robot: Robot, q: np.ndarray) -> tuple[float, np.ndarray]:
    """σ_min(J) at one configuration q ``(dof,)`` and its analytic gradient ``(dof,)`` (:func:`rank_residual`)."""
    sigma, gradient, _ = rank_residual(robot, q)
    return sigma, gradient


def _clip(robot: Robot, q: np.ndarray) -> np.ndarray:
    """q inside the robot's joint limits (continuous joints exempt)."""
    return np.where(robot.continuous, q, np.clip(q, robot.lower, robot.upper))


def _blocked(robot: Robot, q: np.ndarray, step: np.ndarray) -> np.ndarray:
    """bool ``(dof,)``: the joints at a limit that ``step`` would push past it."""
    return (((q <= robot.lower) & (step < 0)) | ((q >= robot.upper) & (step > 0))) & ~robot.continuous


def _candidate_steps(robot: Robot, q: np.ndarray, sigma: float, gradient: np.ndarray,
                     derivative: np.ndarray) -> list[np.ndarray]:
    """The descent's steps to try at q: the Gauss–Newton step to the singular set, Δq = −A⁺r with
    r = (σ_min, 0, …) and A the residual's derivative, then the Newton step along the gradient,
    Δq = −σ·g/|g|²; each with the joints it would push past a limit held, and at most
    :data:`MAX_STEP` long."""
    residual = np.zeros(len(derivative))
    residual[0] = sigma
    out = []
    for matrix in (derivative, gradient[None, :]):
        free = np.ones(robot.dof, dtype=bool)
        for _ in range(robot.dof):
            step = np.zeros(robot.dof)
            if free.any():
                step[free] = -np.linalg.lstsq(matrix[:, free], residual[:len(matrix)], rcond=None)[0]
            blocked = _blocked(robot, q, step) & free
            if not blocked.any():
                break
            free &= ~blocked
        length = float(np.linalg.norm(step))
        if length > 0 and np.isfinite(length):
            out.append(step * min(1.0, MAX_STEP / length))
    return out


def descend(robot: Robot, q0: np.ndarray, *, max_steps: int = DESCENT_STEPS,
            tolerance: float = SINGULAR_SIGMA) -> Descent:
    """Descend σ_min(J) from q0 ``(dof,)`` within the joint limits until σ_min < ``tolerance`` or
    ``max_steps`` accepted steps.

    Each step is the first of :func:`_candidate_steps` (Gauss–Newton on the rank residual of
    :func:`rank_residual`, then the Newton step along the analytic gradient of σ_min) that, halved
    up to :data:`LINE_SEARCH_HALVINGS` times, decreases σ_min; joints at a limit that a step would
    push past it are held. With no decreasing step (the limits, a flat σ_min) the descent has
    stalled: ``found`` is False and the result is where it stopped.
    """
    q = _clip(robot, np.asarray(q0, dtype=np.float64).copy())
    sigma, gradient, derivative = rank_residual(robot, q)
    steps = 0
    while sigma >= tolerance and steps < max_steps:
        accepted = None
        for step in _candidate_steps(robot, q, sigma, gradient, derivative):
            for _ in range(LINE_SEARCH_HALVINGS):
                trial = _clip(robot, q + step)
                if float(sigma_min(robot, trial[None, :])[0]) < sigma:
                    accepted = trial
                    break
                step = step / 2
            if accepted is not None:
                break
        if accepted is None:
            break
        q, steps = accepted, steps + 1
        sigma, gradient, derivative = rank_residual(robot, q)
    at_limit = tuple(int(i) for i in np.flatnonzero(((q <= robot.lower) | (q >= robot.upper)) & ~robot.continuous))
    return Descent(q, sigma, steps, max_steps, sigma < tolerance, at_limit)


def joint_distance(robot: Robot, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Joint-space distances from q ``(N, dof)`` to ``target`` ``(dof,)``: ``(N,)``, the 2-norm of
    the difference in degrees (revolute) and the length unit (prismatic); a continuous joint's
    difference is wrapped into [−180°, 180°)."""
    diff = np.asarray(q, dtype=np.float64) - target
    wrapped = (diff + math.pi) % (2 * math.pi) - math.pi
    diff = np.where(robot.continuous, wrapped, diff)
    return np.linalg.norm(diff * display_scale(robot), axis=1)


def nearest_singular(robot: Robot, region: Region, draws: Draws, *, max_steps: int = DESCENT_STEPS) -> Singular:
    """The descent (:func:`descend`) from the region's configuration with the smallest σ_min, and its
    distances to the region's nearest configuration and to the reference (:class:`Singular`). A
    local search: it finds a singularity near the region's worst-conditioned corner, not a proven
    global nearest one."""
    start = int(np.argmin(draws.sigma_min))
    descent = descend(robot, draws.q[start], max_steps=max_steps)
    distances = joint_distance(robot, draws.q, descent.q)
    nearest = int(np.argmin(distances))
    reference = float(joint_distance(robot, region.reference_q[None, :], descent.q)[0])
    return Singular(descent, start, nearest, float(distances[nearest]), reference)


def branch(robot: Robot, region: Region, q: np.ndarray) -> Branch:
    """The branch of configurations q ``(N, dof)`` (:class:`Branch`): for a square task Jacobian the
    sign of det J at the region's reference and the share of q with the same sign."""
    redundancy = robot.dof - robot.task_dim
    if redundancy:
        return Branch(redundancy)
    sign = int(np.sign(np.linalg.det(robot.jacobian(region.reference_q[None, :])[0])))
    signs = np.concatenate([np.sign(np.linalg.det(robot.jacobian(q[i:i + CHUNK])))
                            for i in range(0, len(q), CHUNK)])
    return Branch(0, sign, float(np.mean(signs == sign)))


def region_report(robot: Robot, region: Region, *, n: int, seed: int, damping: float,
                  max_steps: int = DESCENT_STEPS, progress: Callable[[int, int], None] | None = None) -> RegionReport:
    """Draw ``n`` configurations of ``region`` (seed ``seed``) and gather the report's figures at DLS
    damping λ = ``damping`` (robot length unit); the descent takes at most ``max_steps`` steps.
    IkpipeError for bad values or a region that keeps none of its draws."""
    check_damping(damping)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 0:
        raise IkpipeError(f"the descent's step budget (--steps) must be a whole number >= 0, got {max_steps!r}")
    draws = draw_configurations(robot, region, n, seed, progress)
    if not len(draws.q):
        raise IkpipeError(f"the working region kept none of {n:,} draws ({draws.unreached:,} unreached, "
                          f"{draws.off_branch:,} off the reference's branch, {draws.outside:,} outside, "
                          f"{draws.dropped_conditioning:,} below min_sigma); widen it or draw more (--n)")
    largest = pinv_max(robot, draws.q, damping)
    return RegionReport(
        method=region.method, draws=draws,
        span_lower=draws.q.min(axis=0), span_upper=draws.q.max(axis=0),
        box_lower=region.joint_lower.copy(), box_upper=region.joint_upper.copy(),
        limit_lower=robot.lower.copy(), limit_upper=robot.upper.copy(), scale=display_scale(robot),
        damping=float(damping), pinv_max=largest,
        sigma_quantiles=quantiles(draws.sigma_min, SIGMA_LEVELS), pinv_quantiles=quantiles(largest, PINV_LEVELS),
        singular=nearest_singular(robot, region, draws, max_steps=max_steps),
        branch=branch(robot, region, draws.q))


_PNG_METADATA = {"Software": None}
"""No version string in the PNG: the same report gives the same bytes (as :mod:`ikpipe.evaluation.plots`)."""


def write_figure(report: RegionReport, robot: Robot, path: Path) -> Path:
    """A PNG at ``path`` (written atomically, byte-stable; matplotlib's Agg canvas without pyplot):
    histograms of σ_min(J) and of max|J†| at λ with their quantiles, and per joint a bar of the
    spanned range inside the region's joint box and the limits (deg, or the length unit for a
    prismatic joint) with the nearest singular configuration."""
    from matplotlib.figure import Figure   # here: only a report with a figure loads matplotlib

    from .fileio import atomic_output

    fig = Figure(figsize=(8, 9), layout="constrained")
    top, middle, bottom = fig.subplots(3, 1, height_ratios=[1, 1, 0.25 + 0.22 * robot.dof])
    for axis, values, levels, what in (
            (top, report.draws.sigma_min, report.sigma_quantiles, "σ_min(J)"),
            (middle, report.pinv_max, report.pinv_quantiles, f"max|J†| at λ = {report.damping:g}")):
        axis.hist(values, bins=60, color="tab:blue", alpha=0.8)
        for (name, value), colour in zip(levels.items(), ("tab:red", "tab:orange", "tab:green", "tab:purple")):
            axis.axvline(value, color=colour, lw=1.0, ls="--", label=f"{name} {value:.3g}")
        axis.set_xlabel(what)
        axis.set_ylabel("configurations")
        axis.legend(fontsize=8, loc="upper right")
    _joint_bars(bottom, report, robot)
    fig.suptitle(f"{robot.name}: {len(report.draws.q):,} configurations of the working region "
                 f"({report.method}, {report.draws.drawn:,} draws)", fontsize=10)
    with atomic_output(path, "figure") as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata=_PNG_METADATA)
    return Path(path)


def _joint_bars(axis, report: RegionReport, robot: Robot) -> None:
    """One row per joint: the limits (light), the region's joint box (medium), the spanned range, and
    the nearest singular configuration (a cross) when the descent found one."""
    rows = np.arange(robot.dof)[::-1]
    for lower, upper, colour, name in ((report.limit_lower, report.limit_upper, "0.88", "limits"),
                                       (report.box_lower, report.box_upper, "0.7", "region's joint box"),
                                       (report.span_lower, report.span_upper, "tab:blue", "spanned")):
        low, high = lower * report.scale, upper * report.scale
        axis.barh(rows, high - low, left=low, height={"limits": 0.8, "spanned": 0.4}.get(name, 0.6), color=colour,
                  label=name)
    descent = report.singular.descent
    if descent.found:
        axis.plot(descent.q * report.scale, rows, "kx", ms=7, label="nearest singular")
    units = ["deg" if j.revolute else robot.length_unit for j in robot.joints]
    axis.set_yticks(rows, [f"q{i + 1} ({unit})" for i, unit in enumerate(units)])
    axis.set_xlabel(f"joint value (deg; prismatic joints in {robot.length_unit})")
    axis.legend(fontsize=8, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=4, frameon=False)
