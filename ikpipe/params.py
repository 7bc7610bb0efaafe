"""params.yaml (the study's parameters) resolved for each stage: the one place where a section's
``by_robot`` entries, command-line overrides and defaults are merged.

Every stage reads its parameters through one function here: :func:`sample_region` (sample),
:func:`train_hyper` (train), :func:`eval_settings` and :func:`eval_damping` (eval),
:func:`export_options` (export); :func:`preset_arguments` turns a preset file into `dvc exp run`
arguments.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

from .errors import IkpipeError
from .yamlio import load_yaml, load_yaml_file

EVAL_DEFAULTS: dict = {
    "modes": ["open", "closed"],
    "closed_loop_gain": 10.0,        # CLIK gain K (1/s) for position and orientation
    "timing_repeats": 5,
    "timing_steps": 500,             # configurations per timing repeat (taken along the path)
    # generalisation suite (ikpipe/evaluation/suite.py): random smooth closed paths in the working region;
    # dt, amplitude (largest offset, length unit) and speed (peak linear speed, unit/s) per robot
    "suite": {
        "count": 24, "seed": 0, "duration": 10.0, "harmonics": 3, "min_sigma": 0.2, "tries": 4,
        "dt": 0.01, "amplitude": 0.3, "speed": 0.3,
        "by_robot": {
            "planar3r": {"dt": 0.01, "amplitude": 0.3, "speed": 0.3},
            "titan2": {"dt": 0.005, "amplitude": 6.0, "speed": 6.0},
        },
    },
}
"""Defaults of params.yaml's ``eval`` section (lengths in the robot's unit, angles in degrees). The
trajectories have none: params.yaml's ``eval.trajectories`` defines every one
(:mod:`ikpipe.evaluation.trajectories`), so that ``dvc params diff`` shows each of their numbers."""


def read_params(path: Path | None) -> dict:
    """The whole params file as a mapping.

    With ``path`` None, ./params.yaml if it exists, else ``{}``; a path given
    explicitly must exist.
    """
    if path is None:
        path = Path("params.yaml")
        if not path.is_file():
            return {}
    doc = load_yaml_file(path, "params file", missing="give an existing --params file") or {}
    if not isinstance(doc, dict):
        raise IkpipeError(f"params file {path} must be a YAML mapping")
    return doc


def family_section(doc: dict, stage: str, family: str, robot: str | None = None) -> dict:
    """``doc[stage][family]`` with its ``by_robot.<robot>`` entries merged over it.

    ``by_robot`` holds robot-specific values (e.g. the Titan II's output groups)
    so that one family's parameters stay in one section, which is what DVC tracks
    for that family's stages.
    """
    stage_doc = doc.get(stage) or {}
    section = (stage_doc.get(family) if isinstance(stage_doc, dict) else None) or {}
    if not isinstance(stage_doc, dict) or not isinstance(section, dict):
        raise IkpipeError(f"params: {stage}.{family} must be a mapping")
    section = dict(section)
    by_robot = section.pop("by_robot", None) or {}
    if not isinstance(by_robot, dict) or not all(isinstance(v, dict) for v in by_robot.values()):
        raise IkpipeError(f"params: {stage}.{family}.by_robot must map robot names to mappings")
    return {**section, **by_robot.get(robot, {})}


def parse_overrides(items: list[str]) -> dict:
    """``["hidden=[30,30]", "trainer=br"]`` → ``{"hidden": [30, 30], "trainer": "br"}`` (values parsed as YAML)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise IkpipeError(f"--set expects key=value (e.g. hidden=[30,30]), got {item!r}")
        out[key.strip()] = load_yaml(text, f"--set {item!r}")
    return out


def sample_region(params_path: Path | None, robot: str, region_text: str | None) -> tuple[object, str]:
    """The working-region spec of ``robot``'s dataset and where it came from (for error messages):
    ``region_text`` (the ``--region`` YAML) if given, else ``sample.<robot>.region`` of
    ``params_path``; ``(None, ...)`` (the whole joint box) when neither is given. Unlike the other
    stages, sampling never reads ./params.yaml implicitly."""
    if region_text is not None:
        try:
            return load_yaml(region_text, "--region"), "--region"
        except IkpipeError as exc:
            raise IkpipeError(f"{exc}; e.g. --region '{{radius: 10, cone_deg: 20}}'") from None
    if params_path is None:
        return None, "--region"
    section = read_params(params_path).get("sample") or {}
    spec = (section.get(robot) or {}).get("region") if isinstance(section, dict) else None
    return spec, f"{params_path}: sample.{robot}.region"


def train_hyper(doc: dict, family: str, robot: str, overrides: dict) -> dict:
    """Hyper-parameters of ``family`` for ``robot``: ``train.<family>``, then its
    ``by_robot.<robot>`` entries, then ``overrides`` (``--set``); the family fills in the rest."""
    return {**family_section(doc, "train", family, robot), **overrides}


def eval_settings(doc: dict) -> dict:
    """The ``eval`` section merged over :data:`EVAL_DEFAULTS` (nested mappings merged key by key)."""
    section = doc.get("eval")
    out = copy.deepcopy(EVAL_DEFAULTS)
    if section is None:
        return out
    if not isinstance(section, dict):
        raise IkpipeError("params.yaml: 'eval' must be a mapping (see EVAL_DEFAULTS in ikpipe/params.py)")
    _merge(out, section)
    return out


def _merge(base: dict, extra: dict) -> None:
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = copy.deepcopy(value)


def eval_damping(doc: dict) -> float:
    """The DLS damping λ (robot length unit) of the reference when no dataset gives it:
    ``eval.damping``, else ``sample.damping``."""
    for section in ("eval", "sample"):
        value = doc[section].get("damping") if isinstance(doc.get(section), dict) else None
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise IkpipeError(f"params.yaml: {section}.damping must be a number >= 0, got {value!r}")
            return float(value)
    raise IkpipeError("no DLS damping for the reference: give --data DATASET.h5 (its damping attribute) "
                      "or set eval.damping in params.yaml")


def export_options(doc: dict, family: str, robot: str, formats: str | None, onnx_dtype: str | None) -> dict:
    """``formats`` (comma-separated, or None for the family's default) and ``onnx_dtype`` of an
    export: the command-line values, else ``export.<family>`` (with ``by_robot.<robot>``), else
    float32 for ONNX."""
    section = family_section(doc, "export", family, robot)
    formats = formats or section.get("formats")
    if isinstance(formats, list):
        formats = ",".join(formats)
    return {"formats": formats, "onnx_dtype": onnx_dtype or section.get("onnx_dtype", "float32")}


def preset_overrides(current: dict, preset: dict, prefix: str = "") -> list[str]:
    """The ``dvc exp run --set-param`` overrides (Hydra's override grammar) that turn the parameters
    ``current`` (params.yaml) into ``preset`` (a preset file such as params/thesis.yaml), so that a
    preset runs as a DVC experiment and params.yaml is never copied over: ``~key`` deletes what the
    preset lacks, ``+key=value`` adds what params.yaml lacks, ``key=value`` sets what differs.
    Mappings present in both are compared key by key; every other value is replaced whole. DVC
    keeps params.yaml's key order, added keys last (the values are the preset's)."""
    out = [f"~{prefix}{key}" for key in current if key not in preset]
    for key, value in preset.items():
        path, old = f"{prefix}{key}", current.get(key)
        if key not in current:
            out.append(f"+{path}={_hydra_value(value, path)}")
        elif isinstance(value, dict) and isinstance(old, dict):
            out.extend(preset_overrides(old, value, f"{path}."))
        elif isinstance(value, dict) or isinstance(old, dict):
            # Hydra merges a mapping into a mapping and cannot turn one into a value: replace it
            out.extend([f"~{path}", f"+{path}={_hydra_value(value, path)}"])
        elif json.dumps(value) != json.dumps(old):     # strict: 1 and 1.0, 0 and false differ
            out.append(f"{path}={_hydra_value(value, path)}")
    return out


def _hydra_value(value, path: str) -> str:
    """``value`` (a YAML scalar, list or mapping) written in Hydra's override grammar, without spaces."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return repr(value)
    if isinstance(value, float):
        text = repr(value)        # Hydra reads 1e-06 as text, 1.0e-06 as a number
        return text.replace("e", ".0e") if "e" in text and "." not in text else text
    if isinstance(value, str):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, list):
        return "[" + ",".join(_hydra_value(v, path) for v in value) + "]"
    if isinstance(value, dict) and all(isinstance(k, str) and k.isidentifier() for k in value):
        return "{" + ",".join(f"{k}:{_hydra_value(v, f'{path}.{k}')}" for k, v in value.items()) + "}"
    raise IkpipeError(f"preset: {path} holds {value!r}, which a --set-param override cannot write "
                      f"(use numbers, strings, lists and mappings with identifier keys)")


def preset_arguments(params_path: Path, preset_path: Path) -> list[str]:
    """``dvc exp run`` arguments that run preset ``preset_path`` over ``params_path``: one
    ``--set-param=<override>`` per override of :func:`preset_overrides`."""
    return [f"--set-param={o}" for o in preset_overrides(read_params(params_path), read_params(preset_path))]
