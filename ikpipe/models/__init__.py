"""Model families that learn q ↦ J†(q): registry and loading.

Each family module registers its class with ``base.register_family``; importing
this package imports every family module that exists, so ``FAMILIES`` lists them.
"""

from __future__ import annotations

import importlib

from ..errors import IkpipeError
from .base import FAMILIES, Model, register_family
from .persistence import read_model_json
from .preprocessing import groups_from_columns

_FAMILY_MODULES = ("mlp", "rbf", "grnn", "anfis", "fuzzy_ga")

for _name in _FAMILY_MODULES:
    try:
        importlib.import_module(f"{__name__}.{_name}")
    except ModuleNotFoundError as _exc:  # a family not written yet; any other missing import is a bug
        if _exc.name != f"{__name__}.{_name}":
            raise


def get_family(name: str) -> type:
    """The class registered under ``name``; IkpipeError listing the known families otherwise."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise IkpipeError(f"unknown model family {name!r}; known families: {', '.join(sorted(FAMILIES))} (the exact "
                          "DLS reference is none: `ikpipe eval-dls`, `ikpipe export-dls`)") from None


def load_model(path) -> Model:
    """Load a model folder (``model.json`` + ``arrays.npz``) of any registered family."""
    return get_family(read_model_json(path)["family"]).load(path)


__all__ = ["FAMILIES", "Model", "get_family", "groups_from_columns", "load_model", "register_family"]
