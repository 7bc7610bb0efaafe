"""Fuzzy-GA: fuzzy systems designed from characteristic parameters by a genetic algorithm
(thesis §4.1.3, §5.2.2, Figure 5-6, eq. 5.5, §6.2.2, Table 6-2; Park, Cho & Cha 1995 [17]).

As for ANFIS, one fuzzy system per J† element (six for the planar arm, §6.2.2). Its
inputs are the regressor features normalised to [−1, 1] (``mapminmax``, preprocessing.py); its
output universe is the element's training range [lo, hi] with its middle at the
training median (outputs are *not* normalised, so eq. 5.5 measures the error in J†
units as the thesis did).

Reconstruction of the characteristic-parameter design (the paper's exact formulas are
not available; this is the design ikpipe uses):

Chromosome (binary, standard base-2, most significant bit first), per input variable i,
then the output variable (Table 6-2)::

    n_mf        2 bits   {3, 5, 7, 9}  (odd, "two bits per variable"; ``mf_bits`` b gives
                         3, 5, …, 2^(b+1) + 1, beyond the thesis)
    mf_spacing  7 bits   s = 0.1 + 0.9·k/127      (0.1 … 1.0, step ≈ 0.0071 ≤ 0.01)
    mf_exp      1 bit    e = −1 (0) or +1 (1)
    rb_spacing  7 bits   as mf_spacing
    rb_exp      1 bit    as mf_exp
    rb_angle   11 bits   φ = 2π·k/2048            (inputs only; 0 … 2π, step π/1024 ≤ π/512)

i.e. 29 bits per input and 18 for the output (105 bits for three joint angles) with
the thesis' two n_mf bits.

- Membership functions. With exponent p = s^e ∈ [0.1, 10], the n centres of a variable
  are c_j = sign(u_j)|u_j|^p for u = linspace(−1, 1, n): p > 1 crowds the MFs at the
  centre of the range, p < 1 spreads them to the limits (§5.2.2). Input MFs are
  triangles with feet on the neighbouring centres (a Ruspini partition, Σμ = 1 on
  [−1, 1]; beyond the ends the outer MF stays 1). Output centres c ∈ [−1, 1] are
  mapped piecewise linearly to [lo, median] and [median, hi], so the middle output MF
  is the median: J† elements are mostly small with rare large values near
  singularities, and a centre at (lo + hi)/2 would put the middle MF far from most data.
- Rule base. One rule per combination of input MFs (∏ n_i rules, product AND). A rule
  with MF indices k_i sits at the grid point t_i = linspace(−1, 1, n_i)[k_i], warped by
  the rule-base spacing: v_i = sign(t_i)|t_i|^{p_rb,i}. The angles define a hyperplane
  through the origin with normal a_i = cos φ_i (the "line through the origin on which
  seed points are placed": rules on it get the middle output MF); the rule's signed,
  normalised distance z = Σ a_i v_i / Σ |a_i| ∈ [−1, 1] is warped by the output's
  rule-base spacing, o = sign(z)|z|^{p_rb,out}, and selects the output MF
  k = round((o + 1)/2 · (n_out − 1)). The rule's consequent is that MF's centre.
- Inference: product AND and weighted-average (height) defuzzification of the rule
  consequents, y = Σ_r w_r c_r / Σ_r w_r — with a Ruspini partition this is the
  multilinear interpolation of the rule table over the (warped) MF centres, which is
  how it is evaluated (2^d rules fire per sample).
- ``consequents="least_squares"`` (an option beside the thesis' design): the GA designs
  the input partition only and each rule's consequent is the least-squares value for
  that partition (the characteristic rule-base genes are then unused).
- ``smoothing`` μ > 0 (ikpipe's extension, least-squares consequents only): the rule
  table t minimises ‖A t − y‖² + μ·mean(diag AᵀA)·Σ_i ‖D_i t‖², A the interpolation
  design matrix, D_i the second divided differences along input i of the rule grid
  (times the squared mean MF spacing, so on even partitions t_{j−1} − 2t_j + t_{j+1}).
  A working region that is not a box in joint space leaves many grid cells with few
  or no samples; plain least squares (μ = 0) gives their rules whatever fits those few
  samples (0 where none) and the system runs wild between the data, while the penalty,
  which vanishes on tables linear along each input, makes them continue their
  neighbours linearly.
- ``shared_partition`` (ikpipe's extension, least-squares consequents only; the thesis
  designs one system per element): one GA per output group evolves one input
  partition for all of the group's J† elements. Per chromosome the normal matrix is
  factorised once and solved for every element's right-hand side, and the fitness is
  eq. 5.5 with the mean absolute error over all the group's elements. The model still
  stores one system per element (its chromosome and centres repeated), which is what
  predict and the text and C exports read.
- The normal equations are banded (a rule meets only its grid neighbours): the band
  is the stride of the slowest input, twice that with the penalty, and a banded
  Cholesky costs ~ rules·band², so with ``smoothing`` the input with most MFs is
  ordered slowest for the solve.
- Fitness (eq. 5.5): 1 / (1 + mean |J†_desired − J†_fuzzy|) over the training samples.
- GA (pygad; the thesis used GAOT): binary genes (gene_space [0, 1], int), roulette-wheel
  parent selection, single-point crossover, bit mutation with ``mutation_probability``
  per gene, ``keep_elitism`` best individuals carried over (so the best fitness never
  decreases), seeded by ``random_seed``. pygad's own save (pickle) is never used: the
  best chromosome's decoded system is stored as arrays.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Annotated, Any, Callable, Literal

import numpy as np

from pydantic import BeforeValidator, Field, field_validator, model_validator

from ..errors import IkpipeError
from ..settings import NonNegative, Number
from .base import Model, register_family
from .fuzzy_system import build_system, fitness, infer, output_universe
from .hyper import Hyper, PositiveInt, frozen
from .parallel import run_jobs

MF_BITS = 2                        # thesis: two bits per variable for the number of MFs
MF_COUNTS = (3, 5, 7, 9)
SPACING_BITS, ANGLE_BITS = 7, 11
INPUT_BITS = 2 + SPACING_BITS + 1 + SPACING_BITS + 1 + ANGLE_BITS     # 29 (with MF_BITS)
OUTPUT_BITS = 2 + SPACING_BITS + 1 + SPACING_BITS + 1                 # 18 (with MF_BITS)
MAX_RULES = 600_000                # the largest rule table a system may have
AUTO_MAX_RULES, AUTO_MAX_BITS = 10_000, 4
"""``mf_bits: auto``: the most bits (at most 4: 3…33 MFs) whose largest rule table has at most
10,000 rules for the system's inputs (2 inputs: 4 bits, 33² rules; 4: 2 bits, 9⁴; 5: 1 bit, 5⁵),
which keeps a fitness evaluation's least squares to a few thousand unknowns."""
LEAST_SQUARES_MAX_BYTES = 4 * 2**30   # banded normal equations of the largest possible table
_SPACING_MAX = 2**SPACING_BITS - 1
_ANGLES = 2**ANGLE_BITS


# -- chromosome ----------------------------------------------------------------------------------------

def n_bits(n_in: int, mf_bits: int = MF_BITS) -> int:
    """Chromosome length for ``n_in`` inputs and one output, ``mf_bits`` bits per MF count."""
    return n_in * (INPUT_BITS - MF_BITS + mf_bits) + OUTPUT_BITS - MF_BITS + mf_bits


def mf_counts(mf_bits: int = MF_BITS) -> tuple[int, ...]:
    """The odd MF counts ``mf_bits`` bits encode: 3, 5, … (thesis, 2 bits: 3, 5, 7, 9)."""
    return tuple(3 + 2 * k for k in range(2**mf_bits))


def _to_int(bits) -> int:
    return int("".join(str(int(b)) for b in bits), 2)


def _to_bits(value: int, width: int) -> list[int]:
    return [int(c) for c in format(value, f"0{width}b")]


def spacing_value(k: int) -> float:
    """7-bit code → spacing in [0.1, 1.0]."""
    return 0.1 + 0.9 * k / _SPACING_MAX


def spacing_code(s: float) -> int:
    return int(round((s - 0.1) / 0.9 * _SPACING_MAX))


def decode(bits, n_in: int, mf_bits: int = MF_BITS) -> dict:
    """Chromosome ``(n_bits(n_in, mf_bits),)`` of 0/1 → characteristic parameters.

    Returns lists over the d inputs then the output (length d+1) for ``n_mf``,
    ``mf_spacing``, ``mf_exp``, ``rb_spacing``, ``rb_exp``; ``rb_angle`` has d entries (rad).
    """
    bits = [int(b) for b in np.asarray(bits).ravel()]
    if len(bits) != n_bits(n_in, mf_bits) or any(b not in (0, 1) for b in bits):
        raise IkpipeError(f"fuzzy_ga: a chromosome for {n_in} inputs has {n_bits(n_in, mf_bits)} bits of 0/1")
    counts = mf_counts(mf_bits)
    out = {k: [] for k in ("n_mf", "mf_spacing", "mf_exp", "rb_spacing", "rb_exp", "rb_angle")}
    pos = 0

    def take(width):
        nonlocal pos
        pos += width
        return _to_int(bits[pos - width:pos])

    for v in range(n_in + 1):
        out["n_mf"].append(counts[take(mf_bits)])
        out["mf_spacing"].append(spacing_value(take(SPACING_BITS)))
        out["mf_exp"].append(1 if take(1) else -1)
        out["rb_spacing"].append(spacing_value(take(SPACING_BITS)))
        out["rb_exp"].append(1 if take(1) else -1)
        if v < n_in:
            out["rb_angle"].append(2.0 * math.pi * take(ANGLE_BITS) / _ANGLES)
    return out


def encode(params: dict, mf_bits: int = MF_BITS) -> np.ndarray:
    """Characteristic parameters (as :func:`decode` returns) → chromosome of 0/1 ints.

    Values between codes round to the nearest code (the encoding precision).
    """
    n_in = len(params["rb_angle"])
    counts = mf_counts(mf_bits)
    bits = []
    for v in range(n_in + 1):
        if params["n_mf"][v] not in counts:
            raise IkpipeError(f"fuzzy_ga: number of MFs must be one of {counts}, got {params['n_mf'][v]}")
        bits += _to_bits(counts.index(params["n_mf"][v]), mf_bits)
        bits += _to_bits(spacing_code(params["mf_spacing"][v]), SPACING_BITS)
        bits += [int(params["mf_exp"][v] > 0)]
        bits += _to_bits(spacing_code(params["rb_spacing"][v]), SPACING_BITS)
        bits += [int(params["rb_exp"][v] > 0)]
        if v < n_in:
            bits += _to_bits(int(round(params["rb_angle"][v] / (2.0 * math.pi) * _ANGLES)) % _ANGLES, ANGLE_BITS)
    return np.array(bits, dtype=np.int64)


_PYGAD_LOGGER = logging.getLogger("ikpipe.pygad")
"""pygad's logger: silent, since pygad logs each exception with its traceback before raising it."""
_PYGAD_LOGGER.addHandler(logging.NullHandler())
_PYGAD_LOGGER.propagate = False


def evolve(x: np.ndarray, y: np.ndarray, *, generations: int, population: int, parents: int,
           mutation_probability: float, elitism: int, consequents: str, seed: int, mf_bits: int = MF_BITS,
           smoothing: float = 0.0,
           report: Callable[[int, dict], None] | None = None) -> tuple[np.ndarray, list[float], float]:
    """Run the GA for one system on ``x (N, d)``, ``y (N,)``; or, with least-squares
    consequents, for one partition shared by the systems of the m columns of ``y (N, m)``
    (the fitness is then eq. 5.5 over all of their errors).

    Returns (best chromosome, best fitness after each generation, seconds per generation).
    """
    import pygad

    if y.ndim == 2 and consequents != "least_squares":
        raise IkpipeError("fuzzy_ga: only least-squares consequents can share a partition between outputs")
    universe = output_universe(y) if consequents == "characteristic" else None
    n_in = x.shape[1]

    def fitness_func(ga, solution, index):
        params = decode(solution, n_in, mf_bits)
        return fitness(y, infer(x, *build_system(params, x, y, universe, consequents, smoothing)))

    history: list[float] = []
    clock = [time.perf_counter()]

    def on_generation(ga):
        best = float(np.max(ga.last_generation_fitness))
        history.append(best)
        now = time.perf_counter()
        if report is not None:
            report(len(history), {"best_fitness": best, "mean_abs_error": 1.0 / best - 1.0,
                                  "seconds": now - clock[0]})
        clock[0] = now

    try:
        ga = pygad.GA(num_generations=generations, num_parents_mating=parents, fitness_func=fitness_func,
                      sol_per_pop=population, num_genes=n_bits(n_in, mf_bits), gene_space=[0, 1], gene_type=int,
                      parent_selection_type="rws", crossover_type="single_point", mutation_type="random",
                      mutation_by_replacement=True, mutation_probability=mutation_probability,
                      keep_elitism=elitism, random_seed=seed, on_generation=on_generation, suppress_warnings=True,
                      logger=_PYGAD_LOGGER)
        start = time.perf_counter()
        ga.run()
    except MemoryError as exc:   # the estimate before the fit counts one input; this system has n_in
        raise IkpipeError(f"fuzzy_ga: a population of {population:,} chromosomes of {n_bits(n_in, mf_bits)} genes "
                          f"does not fit in memory ({exc}); lower population") from None
    per_generation = (time.perf_counter() - start) / max(generations, 1)
    best = ga.population[int(np.argmax(ga.last_generation_fitness))]
    return np.asarray(best, dtype=np.int64), history, per_generation


def _evolve_job(job: dict, report):
    """:func:`evolve` for one design: ``job`` holds its data and settings (picklable, for the workers)."""
    settings = {key: value for key, value in job.items() if key not in ("x", "y")}
    return evolve(job["x"], job["y"], report=report, **settings)


# -- the model family ----------------------------------------------------------------------------------

def resolve_mf_bits(mf_bits: int | str, n_in: int) -> int:
    """The bits per MF count for ``n_in`` inputs: ``mf_bits`` itself, or for ``auto`` the most bits
    up to :data:`AUTO_MAX_BITS` whose largest rule table stays within :data:`AUTO_MAX_RULES` (1 if none)."""
    if mf_bits != "auto":
        return int(mf_bits)
    fitting = [b for b in range(1, AUTO_MAX_BITS + 1) if mf_counts(b)[-1] ** n_in <= AUTO_MAX_RULES]
    return max(fitting, default=1)


class FuzzyGAHyper(Hyper):
    """The GA-tuned fuzzy family's hyper-parameters (:class:`FuzzyGA`): ``mf_bits`` 1..6 (3 to 2^(b+1) + 1
    MFs per input) or ``auto``; ``smoothing`` and ``shared_partition`` apply to least-squares rule tables."""

    generations: PositiveInt = 100
    population: Annotated[int, Field(ge=2)] = 40
    parents: PositiveInt = 20
    mutation_probability: Annotated[Number, Field(ge=0, le=1)] = 0.02
    elitism: PositiveInt = 2
    consequents: Literal["characteristic", "least_squares"] = "characteristic"
    mf_bits: Annotated[Any, BeforeValidator(frozen)] = MF_BITS
    smoothing: NonNegative = 0.0
    shared_partition: bool = False
    workers: PositiveInt = 2

    @field_validator("mf_bits")
    @classmethod
    def _bits(cls, mf_bits):
        if mf_bits != "auto" and (isinstance(mf_bits, bool) or not isinstance(mf_bits, int) or not 1 <= mf_bits <= 6):
            raise ValueError("must be an integer 1..6 (3 to 2^(b+1) + 1 MFs) or auto")
        return mf_bits

    @model_validator(mode="after")
    def _consistent(self):
        if self.parents > self.population or self.elitism > self.population:
            raise ValueError(f"need parents, elitism <= population (got population {self.population}, parents "
                             f"{self.parents}, elitism {self.elitism})")
        if self.smoothing > 0 and self.consequents != "least_squares":
            raise ValueError("smoothing applies to least-squares rule tables; with consequents: characteristic "
                             "set smoothing: 0")
        if self.shared_partition and self.consequents != "least_squares":
            raise ValueError("shared_partition needs consequents: least_squares (a characteristic rule base is "
                             "designed for one J† element)")
        return self


@register_family
class FuzzyGA(Model):
    """GA-designed fuzzy systems, one per J† element (thesis §5.2.2, §6.2.2, Table 6-2).

    Hyper-parameters: ``generations`` (thesis: 100), ``population``, ``parents``
    (mating pool size), ``mutation_probability`` (per bit), ``elitism`` (kept best
    individuals, ≥ 1), ``consequents`` "characteristic" (thesis) or "least_squares",
    ``mf_bits`` (bits per MF count: 2 as the thesis gives 3…9 MFs, 4 gives 3…33; ``auto``:
    from the number of inputs, :data:`AUTO_MAX_RULES`);
    with least-squares consequents also ``smoothing`` (weight of the second-difference
    penalty on the rule tables relative to mean(diag AᵀA); 0: none) and
    ``shared_partition`` (one GA and one input partition per output group); ``workers``
    processes run the GAs of a group's systems side by side (parallel.py; every run has its
    own seed, so the model does not depend on the number of workers).

    After a fit, ``fit_timing_`` holds the GA's wall-clock figures, one mapping per group shaped like
    ``fit_info_`` (``seconds_per_generation``, per system or for the shared partition); they differ
    from run to run, so they stay out of ``fit_info_`` and hence out of the saved model.
    """

    family = "fuzzy_ga"
    normalise_outputs = False      # eq. 5.5 is in J† units; the output universe is the element's range
    Hyper = FuzzyGAHyper

    memory_advice = "use a smaller population"

    def fit_memory_bytes(self, robot, n_train: int) -> int:
        """pygad's population and its copy of the initial one, int64 genes, for a system of the fit's inputs."""
        n_in = self.input_count(robot)
        return 2 * 8 * int(self.hyper.population) * n_bits(n_in, resolve_mf_bits(self.hyper.mf_bits, n_in))

    def _fit_core(self, x, y, *, val, callback, seed, group):
        from threadpoolctl import threadpool_limits

        h = self.hyper
        mf_bits = resolve_mf_bits(h.mf_bits, x.shape[1])
        most, d = mf_counts(mf_bits)[-1], x.shape[1]
        if most ** d > MAX_RULES:
            raise IkpipeError(f"fuzzy_ga: {d} inputs with up to {most} MFs each would need up to "
                              f"{most}^{d} rules (limit {MAX_RULES:,}); lower mf_bits, or use "
                              "base_rotation or fewer inputs")
        # band = stride of the first input, twice that with the second-difference penalty
        banded = ((1 + (h.smoothing > 0)) * most ** (d - 1) + 1) * most ** d * 8
        if h.consequents == "least_squares" and banded > LEAST_SQUARES_MAX_BYTES:
            raise IkpipeError(f"fuzzy_ga: least-squares consequents for {d} inputs with up to {most} MFs "
                              f"need up to {banded / 2**30:,.0f} GiB; use consequents: characteristic, "
                              "lower mf_bits, or fewer inputs")
        shared = h.shared_partition
        # one design (GA run) per element, or one for the whole group sharing a partition
        designs = [list(range(y.shape[1]))] if shared else [[k] for k in range(y.shape[1])]
        # y[:, pick]: (N, m) for a shared partition, else (N,)
        picks = [cols if shared else cols[0] for cols in designs]
        jobs = [{"x": x, "y": y[:, pick], "generations": h.generations, "population": h.population,
                 "parents": h.parents, "mutation_probability": float(h.mutation_probability),
                 "elitism": h.elitism, "consequents": h.consequents, "seed": seed * 1000 + cols[0],
                 "mf_bits": mf_bits, "smoothing": float(h.smoothing)} for cols, pick in zip(designs, picks)]

        def forward(k, generation, metrics):
            # keys s<k>.best_fitness etc.: one curve per system in MLflow (one per group if shared)
            if callback is not None:
                callback(generation, metrics if shared else
                         {"system": k, **{f"s{k}.{name}": v for name, v in metrics.items()}})

        chromosomes, centres, tables, universes, info, timing = [], [], [], [], [], []
        group_info, group_timing = {}, {}
        if group == 0:
            self.fit_timing_ = []
        # one BLAS thread: the fitness is mostly banded Cholesky factorisations of a few thousand
        # unknowns, and on a 2-core machine shared with other work OpenBLAS' threads made the
        # titan2 GA 8x slower (935 s against 113 s); the GA runs are the parallelism
        with threadpool_limits(1):
            runs = run_jobs(_evolve_job, jobs, h.workers, forward)
            for cols, pick, (bits, history, per_gen) in zip(designs, picks, runs):
                target = y[:, pick]
                universe = None if shared else output_universe(target)
                c, table = build_system(decode(bits, x.shape[1], mf_bits), x, target, universe,
                                        h.consequents, float(h.smoothing))
                fit, clock = {"best_fitness": history}, {"seconds_per_generation": per_gen}
                if shared:
                    group_info, group_timing = {"shared_partition": True, **fit}, clock
                if val is not None:
                    val_error = np.atleast_1d(np.mean(np.abs(infer(val[0], c, table) - val[1][:, pick]), axis=0))
                element_tables = np.moveaxis(table, -1, 0) if shared else [table]
                # the stored layout stays one system per element (what predict and the exporters read)
                for j, (kk, t) in enumerate(zip(cols, element_tables)):
                    chromosomes.append(bits)
                    centres.append(np.concatenate(c))
                    tables.append(t.ravel())
                    universes.append(output_universe(y[:, kk]))
                    entry = {} if shared else dict(fit)
                    if val is not None:
                        entry["val_mean_abs_error"] = float(val_error[j])
                    info.append(entry)
                    timing.append({} if shared else clock)
        state = {"chromosomes": np.stack(chromosomes), "universes": np.array(universes),
                 "centres": centres, "tables": tables, "mf_bits": mf_bits}
        self.fit_timing_.append({**group_timing, "systems": timing})
        return state, {"epochs": h.generations, **group_info, "systems": info}

    @staticmethod
    def systems(state: dict, n_in: int) -> list[tuple[list[np.ndarray], np.ndarray]]:
        """(input MF centres per input, rule table) of every system in a group ``state``."""
        out = []
        for bits, flat_c, flat_t in zip(state["chromosomes"], state["centres"], state["tables"]):
            sizes = decode(bits, n_in, int(state["mf_bits"]))["n_mf"][:n_in]
            centres = np.split(flat_c, np.cumsum(sizes)[:-1])
            out.append((centres, flat_t.reshape(sizes)))
        return out

    def _array_shapes(self, state, group, n_in, n_out):
        bits = (n_out, n_bits(n_in, int(state["mf_bits"])))
        shapes = {"chromosomes": bits, **super()._array_shapes(state, group, n_in, n_out), "universes": (n_out, 3)}
        if np.shape(state["chromosomes"]) == bits:   # else the chromosomes are named first
            for k, chromosome in enumerate(state["chromosomes"]):
                sizes = decode(chromosome, n_in, int(state["mf_bits"]))["n_mf"][:n_in]
                shapes.update({f"centres.{k}": (sum(sizes),), f"tables.{k}": (math.prod(sizes),)})
        return shapes

    def _prepare_group(self, state):
        # decoding the chromosomes costs more than inferring one configuration, and a
        # tracking loop calls predict thousands of times: decode once per group. Consecutive
        # systems on one partition (shared_partition) are inferred together, (centres, tables
        # (n_1, …, n_d, m)), since the firing strengths dominate the cost of a system
        runs: list[tuple[list[np.ndarray], list[np.ndarray]]] = []
        for centres, table in self.systems(state, len(state["x_min"])):
            if runs and len(runs[-1][0]) == len(centres) and all(
                    np.array_equal(a, b) for a, b in zip(runs[-1][0], centres)):
                runs[-1][1].append(table)
            else:
                runs.append((centres, [table]))
        return [(c, tables[0] if len(tables) == 1 else np.stack(tables, axis=-1)) for c, tables in runs]

    def _predict_core(self, runs, x):
        return np.column_stack([infer(x, c, t) for c, t in runs])

