"""The search-space language of ``ikpipe sweep``: a YAML file of a family's hyper-parameters.

The space file (YAML) maps hyper-parameters of the family to a dimension, or to a fixed value::

    spread: {kind: loguniform, low: 0.05, high: 0.5}   # low > 0
    regularization: {kind: uniform, low: 0.0, high: 1.0e-3}
    epochs: {kind: int, low: 5, high: 40}               # both ends included
    hidden: {kind: choice, values: [[8], [16], [8, 8]]}
    spread_search: false                                # a fixed value for every trial

``grid`` (``{kind: grid, values: [...]}``) cannot be mixed with the sampled kinds.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path

from .errors import IkpipeError
from .kinematics import Robot
from .models import get_family
from .yamlio import load_yaml_file

KINDS = ("choice", "grid", "uniform", "loguniform", "int")
"""The kinds of a search-space dimension."""


@dataclass(frozen=True)
class Dimension:
    """One swept hyper-parameter: ``kind`` of :data:`KINDS`; ``values`` (choice, grid) or the
    bounds ``low``, ``high`` (uniform, loguniform: floats; int: integers, both included)."""
    name: str
    kind: str
    values: tuple = ()
    low: float | int | None = None
    high: float | int | None = None

    def candidates(self) -> list:
        """The values to check against the family before any trial: every choice, or both bounds."""
        return list(self.values) if self.values else [self.low, self.high]


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def parse_dimension(name: str, spec, source: str):
    """A :class:`Dimension` from the space file's ``spec`` (a mapping with ``kind``), or ``spec``
    itself (a fixed value); IkpipeError naming ``source`` and ``name`` on a bad spec."""
    if not isinstance(spec, dict):
        return spec
    where = f"{source}: {name}"
    kind = spec.get("kind")
    if kind not in KINDS:
        raise IkpipeError(f"{where}: unknown kind {kind!r}; give one of {', '.join(KINDS)} "
                          "(e.g. {kind: loguniform, low: 0.01, high: 1.0})")
    keys = {"values"} if kind in ("choice", "grid") else {"low", "high"}
    extra, missing = sorted(set(spec) - keys - {"kind"}), sorted(keys - set(spec))
    if extra or missing:
        raise IkpipeError(f"{where}: a {kind} dimension takes {' and '.join(sorted(keys))}"
                          + (f", not {', '.join(map(str, extra))}" if extra else f"; {', '.join(missing)} missing"))
    if kind in ("choice", "grid"):
        values = spec["values"]
        if not isinstance(values, list) or not values:
            raise IkpipeError(f"{where}: values must be a non-empty list, got {values!r}")
        texts = [json.dumps(v, sort_keys=True) for v in values]
        if len(set(texts)) != len(texts):
            raise IkpipeError(f"{where}: values repeat ({values!r}); list each once")
        return Dimension(name, kind, values=tuple(values))
    low, high = spec["low"], spec["high"]
    if kind == "int":
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (low, high)) or low >= high:
            raise IkpipeError(f"{where}: an int dimension needs integers low < high, got low {low!r}, high {high!r}")
    elif not (_number(low) and _number(high)) or low >= high or (kind == "loguniform" and low <= 0):
        need = "0 < low < high" if kind == "loguniform" else "finite numbers low < high"
        raise IkpipeError(f"{where}: a {kind} dimension needs {need}, got low {low!r}, high {high!r}")
    return Dimension(name, kind, low=low, high=high)


def parse_space(doc, family: str, source: str = "space file") -> dict:
    """The search space of ``family``: hyper-parameter name → :class:`Dimension` or fixed value.

    IkpipeError naming ``source`` when ``doc`` is not a non-empty mapping, names a parameter the
    family does not have, has a bad dimension (:func:`parse_dimension`), mixes ``grid`` with the
    sampled kinds, or sweeps nothing."""
    if not isinstance(doc, dict) or not doc:
        raise IkpipeError(f"{source} must be a YAML mapping of {family} hyper-parameters to dimensions, "
                          "e.g. spread: {kind: loguniform, low: 0.05, high: 0.5}")
    known = get_family(family).Hyper.model_fields
    unknown = sorted(str(name) for name in doc if name not in known)
    if unknown:
        raise IkpipeError(f"{source}: {family} has no hyper-parameter {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(known))}")
    space = {name: parse_dimension(name, spec, source) for name, spec in doc.items()}
    kinds = {d.kind for d in space.values() if isinstance(d, Dimension)}
    if not kinds:
        raise IkpipeError(f"{source} fixes every value and sweeps none; give at least one dimension "
                          f"({', '.join(KINDS)})")
    if "grid" in kinds and kinds != {"grid"}:
        raise IkpipeError(f"{source}: grid dimensions cannot be mixed with {', '.join(sorted(kinds - {'grid'}))} "
                          "(Optuna samples those); make the grid ones choice, or every one grid")
    return space


def load_space(path: Path, family: str) -> dict:
    """:func:`parse_space` of the YAML file ``path``."""
    doc = load_yaml_file(path, "space file", missing="give an existing --space file (docs/pipeline.md: Sweeps)")
    return parse_space(doc, family, f"space file {path}")


def grid_size(space: dict) -> int | None:
    """The number of points of an all-grid space, else None."""
    dims = [d for d in space.values() if isinstance(d, Dimension)]
    return math.prod(len(d.values) for d in dims) if all(d.kind == "grid" for d in dims) else None


def tune_space(space: dict) -> dict:
    """Ray Tune's ``param_space`` of ``space``: choices as indices into their values (Optuna's
    categories must be scalars; a choice may be a list such as hidden layers), fixed values left out."""
    from ray import tune

    out = {}
    for name, d in space.items():
        if not isinstance(d, Dimension):
            continue
        if d.kind == "grid":
            out[name] = tune.grid_search(list(range(len(d.values))))
        elif d.kind == "choice":
            out[name] = tune.choice(list(range(len(d.values))))
        elif d.kind == "uniform":
            out[name] = tune.uniform(float(d.low), float(d.high))
        elif d.kind == "loguniform":
            out[name] = tune.loguniform(float(d.low), float(d.high))
        else:
            out[name] = tune.randint(d.low, d.high + 1)   # Tune's upper bound is exclusive
    return out


def trial_values(space: dict, config: dict) -> dict:
    """The hyper-parameters a trial sets: its ``config`` (Tune's, :func:`tune_space`) decoded, and
    the fixed values; plain Python numbers, as a params file holds them."""
    out = {}
    for name, d in space.items():
        if not isinstance(d, Dimension):
            out[name] = copy.deepcopy(d)
        elif d.values:
            out[name] = copy.deepcopy(d.values[int(config[name])])
        else:
            out[name] = int(config[name]) if d.kind == "int" else float(config[name])
    return out


def check_space(space: dict, family: str, hyper: dict, robot: Robot) -> None:
    """IkpipeError before any trial when a value the space can give is refused by the family (each
    choice, each bound, with the other parameters at ``hyper`` and the fixed values), or when a
    spread is swept while the family's spread search would choose it instead."""
    fixed = {k: v for k, v in space.items() if not isinstance(v, Dimension)}
    base = {**hyper, **fixed}
    if base.get("spread_search") is True and isinstance(space.get("spread"), Dimension):
        raise IkpipeError(f"the space sweeps spread but train.{family} has spread_search: true, which picks the "
                          "spread itself; add `spread_search: false` to the space file")
    for name, d in space.items():
        if isinstance(d, Dimension):
            for value in d.candidates():
                try:
                    get_family(family)(**{**base, name: value}).check_hyper(robot=robot)
                except IkpipeError as exc:
                    raise IkpipeError(f"space: {name} = {value!r} is refused by {family}: {exc}") from None


def describe(values: dict, space: dict) -> str:
    """The swept values of a trial as ``name=value`` text (fixed values left out)."""
    parts = []
    for name, value in values.items():
        if isinstance(space[name], Dimension):
            parts.append(f"{name}={value:.4g}" if isinstance(value, float) else f"{name}={json.dumps(value)}")
    return ", ".join(parts)


def best_params(doc: dict, family: str, robot: str, values: dict) -> dict:
    """The params file of the best trial: ``doc`` (the sweep's params file) with ``values`` set in
    ``train.<family>.by_robot.<robot>``, where they override both the family's entry and its other
    robot values for this robot only. For a complete params file (params.yaml) this is a preset:
    ``ikpipe preset FILE`` gives the ``dvc exp run --set-param`` arguments; ``ikpipe train --params
    FILE`` uses it directly."""
    out = copy.deepcopy(doc)
    train = out.setdefault("train", {})
    section = train.get(family) or {}
    train[family] = section
    by_robot = section.setdefault("by_robot", {})
    by_robot[robot] = {**(by_robot.get(robot) or {}), **copy.deepcopy(values)}
    return out
