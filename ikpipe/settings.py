"""Typed, frozen settings of params.yaml's stage sections (``sample.<robot>``, ``eval``, ``sim``,
``export.<family>``; each family's ``train`` settings are :mod:`ikpipe.models.hyper`'s, built on
:class:`Section`), each validated once, where it is read, with one error format (:func:`validated`); the
defaults are the fields' defaults (docs/pipeline.md: the default params.yaml).

pydantic (v2, already installed with MLflow) rather than dataclasses with hand-written checks: the
types, ranges and unknown keys are declared beside each field, and every failure comes back with its key
path, so that one function turns any of them into the same one-line message naming the file and the key.
Fields are strict (no ``"3"`` → 3, no ``true`` → 1); an integer is accepted where a number is expected.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, PlainValidator, ValidationError, create_model,
                      field_validator, model_validator)

from . import DEFAULT_DAMPING
from .errors import IkpipeError
from .kinematics import MAX_DAMPING

def _number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("Input should be a valid number")
    return value


Number = Annotated[int | float, PlainValidator(_number, json_schema_input_type=int | float)]
"""A number as given: an integer stays one, so the records and fingerprints written from it keep their
bytes (one validator, where an ``int | float`` union would report each member's failure)."""

Positive = Annotated[Number, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[Number, Field(ge=0, allow_inf_nan=False)]

MAX_TIMING_REPEATS = 100
"""Most ``eval.timing_repeats`` (each times ``timing_steps`` calls of every IK method)."""

MAX_SUITE_PATHS = 10_000
"""Most ``eval.suite.count`` paths (each tracked step by step in every mode)."""

MAX_SUITE_TRIES = 100
"""Most ``eval.suite.tries`` (candidates drawn per kept path at worst)."""


class Section(BaseModel):
    """A params.yaml section: frozen, strict, no unknown keys."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


def validated(cls: type[Section], data, where: str, source: str = "params.yaml"):
    """``cls`` built from the mapping ``data`` (None: every default), params section ``where`` of the file
    ``source``; IkpipeError ``"<source>: <where>.<key>: <what is wrong>, got <value>"`` for the first
    failure."""
    try:
        return cls.model_validate({} if data is None else data)
    except ValidationError as exc:
        raise IkpipeError(error_text(exc, cls, where, source)) from None


def error_text(exc: ValidationError, cls: type[Section], where: str, source: str) -> str:
    """The one-line message of ``exc``'s first failure in validating ``cls`` (:func:`validated`)."""
    error = exc.errors(include_url=False)[0]
    loc = error["loc"]
    key = ".".join([*([where] if where else []), *(str(part) for part in loc)])
    what = error["msg"].removeprefix("Value error, ")
    if error["type"] == "extra_forbidden":
        what = f"unknown key; the keys are {', '.join(_section_at(cls, loc[:-1]).model_fields)}"
    elif error["type"] == "model_type":
        what = "must be a mapping"
    shown = error["type"] != "missing" and not isinstance(error["input"], dict)
    return f"{source}: {key + ': ' if key else ''}{what}" + (f", got {error['input']!r}" if shown else "")


def _section_at(cls: type[Section], loc: tuple) -> type[Section]:
    """The section type at key path ``loc`` of ``cls`` (a mapping's keys, which are no fields, are passed over)."""
    for part in loc:
        field = cls.model_fields.get(part) if isinstance(part, str) else None
        if field is not None:
            cls = _section_type(field.annotation) or cls
    return cls


def _section_type(annotation) -> type[Section] | None:
    """The :class:`Section` type an annotation holds (directly, in an Optional, or as a mapping's value)."""
    if isinstance(annotation, type) and issubclass(annotation, Section):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        found = _section_type(arg)
        if found is not None:
            return found
    return None


class SuiteSpec(Section):
    """The generalisation suite of one robot (:mod:`ikpipe.evaluation.suite`): ``count`` paths of ``duration``
    s at steps of ``dt`` s, each a sum of ``harmonics`` harmonics with its largest offset ``amplitude`` and
    peak speed ``speed`` (robot length unit, unit/s), starting where σ_min(J) ≥ ``min_sigma``, drawn from
    ``seed``, at most ``tries`` × ``count`` candidates."""

    count: Annotated[int, Field(ge=0, le=MAX_SUITE_PATHS)] = 24
    seed: Annotated[int, Field(ge=0)] = 0
    duration: Positive = 10.0
    harmonics: Annotated[int, Field(ge=1)] = 3
    min_sigma: NonNegative = 0.2
    tries: Annotated[int, Field(ge=1, le=MAX_SUITE_TRIES)] = 4
    dt: Positive = 0.01
    amplitude: Positive = 0.3
    speed: Positive = 0.3

    @model_validator(mode="after")
    def _two_steps(self):
        if self.count and int(round(self.duration / self.dt)) < 2:
            raise ValueError(f"duration {self.duration} s holds fewer than 2 steps of dt = {self.dt} s")
        return self


def _overrides_of(model: type[Section], name: str, doc: str) -> type[Section]:
    """A section with ``model``'s fields, types and ranges, each optional with None for its default: a
    partial override of ``model`` (its model validators run on the merged result, not here)."""
    fields = {key: (Annotated[(field.annotation, *field.metadata)] | None, None)
              for key, field in model.model_fields.items()}
    return create_model(name, __base__=Section, __doc__=doc, __module__=__name__, **fields)


SuitePart = _overrides_of(SuiteSpec, "SuitePart", "A robot's overrides of the generalisation suite "
                          "(``eval.suite.by_robot.<robot>``); None: the suite's.")


class SuiteSettings(SuiteSpec):
    """``eval.suite``: the suite's parameters, with ``by_robot.<robot>`` overriding any of them for one robot."""

    by_robot: dict[str, SuitePart | None] = {}

    def for_robot(self, name: str, source: str = "params.yaml") -> SuiteSpec | None:
        """The suite of robot ``name`` (its ``by_robot`` entry over the rest), or None when its count is 0."""
        part = self.by_robot.get(name)
        merged = {**self.model_dump(exclude={"by_robot"}), **(part.model_dump(exclude_none=True) if part else {})}
        spec = validated(SuiteSpec, merged, f"eval.suite (for {name})", source)
        return spec if spec.count else None


class EvalSettings(Section):
    """params.yaml's ``eval`` section (docs/evaluation.md): the tracking ``modes``, the closed-loop gain K
    (1/s), the DLS reference's joint-limit null-space gain k (rad²/s; 0: the minimum-norm DLS, as the
    thesis), the Table 6-4 timing (``timing_repeats`` medians of ``timing_steps`` calls spread along the
    path), the generalisation suite
    (None: none) and the named trajectories (robot → name → definition, checked by
    :func:`ikpipe.evaluation.trajectories.build`; a null definition is dropped)."""

    modes: Annotated[tuple[Literal["open", "closed"], ...], Field(strict=False, min_length=1)] = ("open", "closed")
    closed_loop_gain: Positive = 10.0
    dls_null_space_gain: NonNegative = 0.0
    timing_repeats: Annotated[int, Field(ge=1, le=MAX_TIMING_REPEATS)] = 5
    timing_steps: Annotated[int, Field(ge=1)] = 200
    suite: SuiteSettings | None = SuiteSettings()
    trajectories: dict[str, dict | None] = {}

    @field_validator("modes")
    @classmethod
    def _distinct(cls, modes):
        if len(set(modes)) != len(modes):
            raise ValueError("lists a mode twice")
        return modes

    def fingerprint_doc(self) -> dict:
        """The settings as a mapping without the fields left unset (None): what the DLS reference's
        fingerprint hashes (:func:`ikpipe.evaluation.reference.fingerprint`)."""
        return self.model_dump(exclude_none=True)


MAX_OMEGA_TIMESTEP = 0.2
"""Largest servo ω·h the physics loop's explicit step is allowed (stable, and accurate to a few per cent)."""


class ServoSettings(Section):
    """The physics loop's control and servos (:mod:`ikpipe.sim.loop`): the control rate (Hz) and the physics
    timestep (s, a whole number of them per control period), the servo law (``pd``: PD with gravity
    compensation; ``computed_torque``: the ideal servo), its bandwidth (Hz) and damping ratio, the torque
    limit (N·m; None: none), a one-period measurement delay (``delay_steps`` 0 or 1), and the task-space
    mode with its closed-loop gain (1/s). Settings the loop cannot run stably are refused."""

    control_rate_hz: Positive = 1000.0
    timestep_s: Positive = 2e-4
    servo: Literal["pd", "computed_torque"] = "pd"
    bandwidth_hz: Positive = 20.0
    damping_ratio: Positive = 1.0
    torque_limit_nm: Positive | None = None
    delay_steps: Annotated[int, Field(ge=0, le=1)] = 0
    mode: Literal["open", "closed"] = "open"
    closed_loop_gain: Positive = 10.0

    @property
    def period(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def substeps(self) -> int:
        return int(round(self.period / self.timestep_s))

    @model_validator(mode="after")
    def _runs_stably(self):
        if self.substeps < 1 or abs(self.substeps * self.timestep_s - self.period) > 1e-9 * self.period:
            raise ValueError(f"the control period 1/{self.control_rate_hz:g} s is not a whole number of physics "
                             f"steps of {self.timestep_s:g} s; choose timestep_s dividing it")
        omega_h = 2 * math.pi * self.bandwidth_hz * self.timestep_s
        if omega_h > MAX_OMEGA_TIMESTEP:
            raise ValueError(f"unstable gains: a servo bandwidth of {self.bandwidth_hz:g} Hz needs a physics step "
                             f"of at most {MAX_OMEGA_TIMESTEP / (2 * math.pi * self.bandwidth_hz):.3g} s "
                             f"(2π·bandwidth·timestep_s = {omega_h:.3g} > {MAX_OMEGA_TIMESTEP}); lower "
                             "bandwidth_hz or timestep_s")
        if self.mode == "closed" and self.closed_loop_gain * self.period >= 2.0:
            raise ValueError(f"unstable gains: closed_loop_gain × period = {self.closed_loop_gain * self.period:g} "
                             "must be below 2")
        return self


class SimSettings(ServoSettings):
    """params.yaml's ``sim`` section for one robot (docs/simulation.md): the loop (:class:`ServoSettings`),
    gravity on or off, where link inertias come from (``urdf``: the URDF's own; ``default``: a solid sphere
    of ``link_mass_kg`` and ``link_radius_m`` per link), the named paths to run (None: every one of the
    robot's ``eval.trajectories``) and the families of the study's sim stages (dvc.yaml)."""

    gravity: bool = True
    inertia: Literal["urdf", "default"] = "urdf"
    link_mass_kg: Positive = 1.0
    link_radius_m: Positive = 0.05
    paths: Annotated[tuple[str, ...], Field(strict=False, min_length=1)] | None = None
    families: Annotated[tuple[str, ...], Field(strict=False)] | None = None


def fractions(text):
    """``"0.7,0.15,0.15"`` → (0.7, 0.15, 0.15): the comma-separated fractions of a split (other values as given)."""
    if not isinstance(text, str):
        return text
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise ValueError("must be comma-separated numbers such as 0.7,0.15,0.15") from None


class SampleSettings(Section):
    """params.yaml's ``sample.<robot>`` (docs/pipeline.md): the dataset's size ``n``, ``seed``, the DLS
    damping λ of its labels (robot length unit: the study's one λ, which the dataset carries to every later
    stage), the joint ``sampler``, the train/val/test ``split`` fractions (``"0.7,0.15,0.15"``), the working
    ``region`` (its own language: :func:`ikpipe.region.region_from_spec`; None: the whole joint box) and
    the HDF5 storage (``chunk_rows`` per chunk, None: contiguous; ``compression``). The sampler's and the
    storage's values are the dataset writer's to check (:func:`ikpipe.dataset.sample`), which knows them."""

    n: Annotated[int, Field(ge=1)] = 10_002
    seed: Annotated[int, Field(ge=0)] = 0
    damping: Annotated[Number, Field(ge=0, le=MAX_DAMPING, allow_inf_nan=False)] = DEFAULT_DAMPING
    sampler: str = "uniform"
    split: Annotated[tuple[Annotated[Number, Field(allow_inf_nan=False)], ...], BeforeValidator(fractions),
                     Field(strict=False)] = (0.7, 0.15, 0.15)
    region: dict | None = None
    chunk_rows: Annotated[int, Field(ge=1)] | None = None
    compression: str | None = None


ONNX_DTYPES = ("float32", "float64")
"""Float types an ONNX graph is exported in (:mod:`ikpipe.export.onnx`)."""


def joined(value):
    """A list of names as one comma-separated text (other values as given)."""
    return ",".join(value) if isinstance(value, list) and all(isinstance(v, str) for v in value) else value


class ExportSettings(Section):
    """params.yaml's ``export.<family>`` for one robot (docs/export.md): the ``formats`` to write
    (comma-separated text or a list of names, checked by the exporters; None: every format) and the ONNX
    graph's float type."""

    formats: Annotated[str, BeforeValidator(joined)] | None = None
    onnx_dtype: Literal[ONNX_DTYPES] = "float32"
