"""Hyper-parameters as typed, frozen objects: :class:`Hyper`, the ones every family shares, which each
family's own ``Hyper`` class extends (:class:`ikpipe.settings.Section`: types, ranges, defaults and unknown
keys declared per field, validated once when a model is made, one error format).

A model's ``hyper`` is its family's ``Hyper``; :meth:`Hyper.as_dict` is the plain mapping written to
``model.json``, logged to MLflow and given to a worker process.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, model_validator

from ..settings import Section, validated
from .persistence import jsonable
from .preprocessing import FEATURES

PositiveInt = Annotated[int, Field(ge=1)]
NonNegativeInt = Annotated[int, Field(ge=0)]

Sequence = Field(strict=False)
"""A list from YAML or JSON held as a tuple (frozen all the way down)."""


def frozen(value):
    """``value`` with every list turned into a tuple (the value of a field whose structure its family checks)."""
    return tuple(frozen(v) for v in value) if isinstance(value, (list, tuple)) else value


class Hyper(Section):
    """The hyper-parameters every family takes: the input ``features`` (``angles``, thesis §6.2.1;
    ``sincos``; or ``jacobian``, Figure 5-4), ``base_rotation`` (learn on q2..qn and apply the exact
    base-joint rotation), the output ``groups`` (lists of 0-based flattened J† element indices) or
    ``group_columns`` (lists of 1-based J† columns, Figure 6-17, or ``each``), ``drop_invariant_inputs``
    (leave out the joints J† does not depend on) and the ``seed``. The groups are checked against the
    robot's J† (:meth:`ikpipe.models.base.Model.check_hyper`), the one check that needs its sizes."""

    features: Literal[FEATURES] = "angles"
    base_rotation: bool = False
    groups: Annotated[Any, BeforeValidator(frozen)] = None
    group_columns: Annotated[Any, BeforeValidator(frozen)] = None
    drop_invariant_inputs: bool = True
    seed: NonNegativeInt = 0

    @model_validator(mode="after")
    def _consistent(self):
        if self.groups is not None and self.group_columns is not None:
            raise ValueError("give either groups (element indices) or group_columns (J† columns), not both")
        if self.features == "jacobian" and self.base_rotation:
            raise ValueError("base_rotation applies to joint-value features; with features: jacobian set "
                             "base_rotation: false")
        return self

    def as_dict(self) -> dict:
        """The hyper-parameters as a plain mapping in field order (lists, not tuples)."""
        return jsonable(self.model_dump())


def make_hyper(cls: type[Hyper], family: str, values: dict) -> Hyper:
    """``cls`` from ``values``; IkpipeError ``"<family>: <key>: <what is wrong>, got <value>"``."""
    return validated(cls, values, "", family)
