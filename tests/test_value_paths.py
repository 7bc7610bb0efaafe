"""Following a parameter from params.yaml to where it is used: λ (``sample.<robot>.damping``) through
``ikpipe sample``, ``eval-dls`` and ``export-dls``, and ``epochs`` (``train.mlp.epochs``) through
``ikpipe train``. Each command runs in this process under a profiler that records, at every call of an
ikpipe function one of whose arguments carries the value (itself, or inside a mapping, sequence,
settings object or ikpipe object), the chain of calls on the stack that carry it. Every chain must run
one way down the layers of docs/architecture.md and never come back to a module it has left."""

from __future__ import annotations

import sys
import threading

import pytest
import yaml
from pydantic import BaseModel
from typer.testing import CliRunner

from conftest import REPO
from ikpipe.cli import app

LAYERS = (
    ("ikpipe.cli", 7), ("ikpipe.commandline", 7), ("ikpipe.stages", 6), ("ikpipe.mlflow_runs", 5.5),
    ("ikpipe.params", 5), ("ikpipe.evaluation", 4), ("ikpipe.export", 4), ("ikpipe.sim", 4),
    ("ikpipe.fitting", 3), ("ikpipe.models", 3), ("ikpipe.dataset", 2), ("ikpipe.sampling", 1.8),
    ("ikpipe.taskspace", 1.8), ("ikpipe.settings", 1.5), ("ikpipe.region", 1.2), ("ikpipe.kinematics", 1),
    ("ikpipe.urdf", 1),
)
"""Layer rank per module prefix (docs/architecture.md: robot files, kinematics, region → dataset → models →
evaluation, export → stages → CLI; params above the library, MLflow beside the stages); the helpers every
layer may use (errors, fileio, yamlio) rank 0."""

COUNTERS = ("step", "epoch")
"""Progress counters (an epoch number reaching ``epochs``): equal to the value, but not the setting."""

DAMPING, EPOCHS = 0.0123, 13
"""Values no default or other setting of the test's params file has."""


def layer(module: str) -> float:
    return next((rank for prefix, rank in LAYERS if module == prefix or module.startswith(prefix + ".")), 0)


def carries(value, wanted, depth: int = 3) -> bool:
    """True when ``value`` is ``wanted`` (same type) or holds it within ``depth`` levels."""
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return type(value) is type(wanted) and value == wanted
    if depth == 0:
        return False
    if isinstance(value, dict):
        return any(carries(v, wanted, depth - 1) for k, v in value.items() if k not in COUNTERS)
    if isinstance(value, (list, tuple)):
        return any(carries(v, wanted, depth - 1) for v in value[:20])
    if isinstance(value, BaseModel):
        return any(carries(getattr(value, k), wanted, depth - 1) for k in type(value).model_fields)
    fields = getattr(value, "__dict__", None)
    if isinstance(fields, dict) and type(value).__module__.startswith("ikpipe"):
        return any(carries(v, wanted, depth - 1) for v in fields.values())
    return False


def _carrier(frame, wanted) -> bool:
    """An ikpipe function whose arguments (``self`` aside: a model's methods all hold its settings) carry ``wanted``."""
    if not frame.f_globals.get("__name__", "").startswith("ikpipe"):
        return False
    code = frame.f_code
    names = code.co_varnames[:code.co_argcount + code.co_kwonlyargcount]
    return any(carries(frame.f_locals.get(n), wanted) for n in names if n not in ("self", *COUNTERS))


def carrying_chains(args: list[str], wanted) -> tuple[object, set[tuple[str, ...]]]:
    """``ikpipe ARGS``' result and every chain of modules (outermost first, repeats merged) whose calls hand ``wanted`` on."""
    chains = set()

    def profile(frame, event, _arg):
        if event != "call" or not _carrier(frame, wanted):
            return
        modules, f = [], frame
        while f is not None:
            module = f.f_globals.get("__name__", "")
            if _carrier(f, wanted) and (not modules or modules[-1] != module):
                modules.append(module)
            f = f.f_back
        chains.add(tuple(reversed(modules)))

    sys.setprofile(profile)
    threading.setprofile(profile)   # the sampler's and the trainers' worker threads
    try:
        result = CliRunner().invoke(app, args)
    finally:
        sys.setprofile(None)
        threading.setprofile(None)
    return result, chains


def one_way(chain: tuple[str, ...]) -> bool:
    """Each module once, each call to the same layer or below."""
    return len(set(chain)) == len(chain) and all(layer(b) <= layer(a) for a, b in zip(chain, chain[1:]))


def test_the_check_sees_a_value_handed_back_up_or_to_a_module_it_had_left():
    assert one_way(("ikpipe.stages.train", "ikpipe.models.base", "ikpipe.models.train_lm"))
    assert not one_way(("ikpipe.stages.train", "ikpipe.models.base", "ikpipe.stages.train"))
    assert not one_way(("ikpipe.models.base", "ikpipe.models.train_lm", "ikpipe.models.base"))
    assert not one_way(("ikpipe.dataset", "ikpipe.stages.sample"))
    assert carries({"a": [{"damping": DAMPING}]}, DAMPING) and not carries({"epoch": EPOCHS}, EPOCHS)
    assert not carries(DAMPING + 1e-9, DAMPING) and not carries(float(EPOCHS), EPOCHS)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A planar3r study at smoke size whose λ and MLP epochs are the test's values."""
    root = tmp_path_factory.mktemp("paths")
    doc = yaml.safe_load((REPO / "params" / "smoke.yaml").read_text(encoding="utf-8"))
    doc["sample"]["planar3r"].update(damping=DAMPING, n=300)
    doc["train"]["mlp"] = {"epochs": EPOCHS, "hidden": [8]}
    (root / "params.yaml").write_text(yaml.safe_dump(doc), encoding="utf-8")
    return root


# command, the value, a module it must reach (where it is used)
CASES = {
    "sample": (["sample", "planar3r", "--params", "{p}", "--out", "{d}"], DAMPING, "ikpipe.kinematics.soa"),
    "train": (["train", "planar3r", "mlp", "--data", "{d}", "--params", "{p}", "--out", "{r}/m"], EPOCHS,
              "ikpipe.models.train_lm"),
    "eval-dls": (["eval-dls", "planar3r", "--data", "{d}", "--params", "{p}", "--out", "{r}/e"], DAMPING,
                 "ikpipe.evaluation.rollout"),
    "export-dls": (["export-dls", "planar3r", "--params", "{p}", "--out", "{r}/x"], DAMPING, "ikpipe.export.dls_c"),
}


@pytest.mark.parametrize("command", list(CASES))   # in this order: train and eval-dls read sample's dataset
def test_the_value_runs_one_way_down_the_layers_to_where_it_is_used(study, command, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{study / 'mlflow.db'}")
    template, wanted, used_in = CASES[command]
    args = [a.format(p=study / "params.yaml", d=study / "d.h5", r=study) for a in template]
    result, chains = carrying_chains(args, wanted)
    assert result.exit_code == 0, result.output
    assert any(used_in in chain for chain in chains), sorted(chains)
    assert ("ikpipe.params",) in chains or command == "eval-dls"   # read from the params file (eval: the dataset)
    assert [chain for chain in chains if not one_way(chain)] == []
