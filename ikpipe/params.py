"""params.yaml (the study's parameters) resolved for each stage: the one place where a section's
``by_robot`` entries, command-line overrides and defaults are merged.

Every stage reads its parameters through one function here: :func:`sample_region` (sample),
:func:`sample_settings` / :func:`sample_entry` (sample; λ for every stage), :func:`train_hyper` (train), :func:`eval_settings` (eval),
:func:`export_settings` (export), :func:`sim_settings` (sim); :func:`preset_arguments` turns a preset file into `dvc exp run`
arguments.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from .errors import IkpipeError
from .settings import EvalSettings, ExportSettings, SampleSettings, SimSettings, validated
from .yamlio import load_yaml, load_yaml_file

def read_params(path: Path | None) -> dict:
    """The whole params file as a mapping.

    With ``path`` None, ./params.yaml if it exists, else ``{}``; a path given
    explicitly must exist.
    """
    if path is None:
        path = Path("params.yaml")
        if not path.exists():   # exists, not is_file: a folder or device there is refused, not skipped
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
    return _robot_merged(section, robot, f"params: {stage}.{family}")


def _robot_merged(section: dict, robot: str | None, where: str) -> dict:
    """``section`` without its ``by_robot`` key, ``by_robot.<robot>``'s entries merged over it; IkpipeError
    naming ``where`` when ``by_robot`` does not map robot names to mappings."""
    by_robot = section.get("by_robot") or {}
    if not isinstance(by_robot, dict) or not all(isinstance(v, dict) for v in by_robot.values()):
        raise IkpipeError(f"{where}.by_robot must map robot names to mappings")
    return {**{key: value for key, value in section.items() if key != "by_robot"}, **by_robot.get(robot, {})}


def parse_overrides(items: list[str]) -> dict:
    """``["hidden=[30,30]", "trainer=br"]`` → ``{"hidden": [30, 30], "trainer": "br"}`` (values parsed as YAML)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise IkpipeError(f"--set expects key=value (e.g. hidden=[30,30]), got {item!r}")
        out[key.strip()] = load_yaml(text, f"--set {item!r}")
    return out


def sample_region(params_path: Path | None, robot: str, region_text: str | None,
                  entry: SampleSettings | None = None) -> tuple[object, str]:
    """The working-region spec of ``robot``'s dataset and where it came from (for error messages):
    ``region_text`` (the ``--region`` YAML) if given, else ``sample.<robot>.region`` of
    ``params_path`` (``entry``: that section, when the caller has read it already); ``(None, ...)``
    (the whole joint box) when neither is given. Unlike the other stages, sampling never reads
    ./params.yaml implicitly."""
    if region_text is not None:
        try:
            return load_yaml(region_text, "--region"), "--region"
        except IkpipeError as exc:
            raise IkpipeError(f"{exc}; e.g. --region '{{radius: 10, cone_deg: 20}}'") from None
    if params_path is None:
        return None, "--region"
    if entry is None:
        entry = sample_entry(params_path, robot)
    return entry.region, f"{params_path}: sample.{robot}.region"


def sample_settings(doc: dict, robot: str, source: str = "params.yaml") -> SampleSettings:
    """``sample.<robot>`` of the params ``doc`` as :class:`~ikpipe.settings.SampleSettings` (every default when
    absent); IkpipeError naming ``source`` and the key. Its ``damping`` is the study's one λ: the sample
    stage labels the dataset with it, and the stages that have no dataset (region, sim, export-dls, an
    evaluation without ``--data``) read it here."""
    section = doc.get("sample")
    if section is not None and not isinstance(section, dict):
        raise IkpipeError(f"{source}: sample: must be a mapping of robot names to their datasets, got {section!r}")
    return validated(SampleSettings, (section or {}).get(robot), f"sample.{robot}", source)


def sample_entry(params_path: Path | None, robot: str) -> SampleSettings:
    """:func:`sample_settings` of the params file ``params_path``; every default when it is None (the
    sample, region and export-dls stages never read ./params.yaml implicitly)."""
    return sample_settings(read_params(params_path) if params_path else {}, robot, str(params_path))


def train_hyper(doc: dict, family: str, robot: str, overrides: dict) -> dict:
    """Hyper-parameters of ``family`` for ``robot``: ``train.<family>``, then its
    ``by_robot.<robot>`` entries, then ``overrides`` (``--set``); the family fills in the rest."""
    return {**family_section(doc, "train", family, robot), **overrides}


def eval_settings(doc: dict, source: str = "params.yaml") -> EvalSettings:
    """The ``eval`` section of the params ``doc`` as :class:`~ikpipe.settings.EvalSettings`, its defaults
    filled in (IkpipeError naming ``source``, the params file, and the key); the trajectories' definitions
    are checked where they are built (:func:`ikpipe.evaluation.trajectories.build`)."""
    return validated(EvalSettings, doc.get("eval"), "eval", source)


def sim_settings(doc: dict, robot: str, source: str = "params.yaml") -> SimSettings:
    """The ``sim`` section for ``robot`` as :class:`~ikpipe.settings.SimSettings`: its keys with a
    ``by_robot.<robot>`` entry merged over them, the defaults filled in (IkpipeError naming ``source``)."""
    section = doc.get("sim") or {}
    if not isinstance(section, dict):
        raise IkpipeError(f"{source}: sim: must be a mapping, got {section!r}")
    return validated(SimSettings, _robot_merged(section, robot, f"{source}: sim"), "sim", source)


def declared_urdf(doc: dict, robot: str, source: str = "params.yaml") -> dict | None:
    """``urdf_robots.<robot>`` (urdf, base, tip, …: the robot's URDF in the study), or None for a robot that
    is not declared there; IkpipeError naming ``source`` for an entry without its ``urdf`` path."""
    entry = (doc.get("urdf_robots") or {}).get(robot)
    if entry is None:
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("urdf"), str):
        raise IkpipeError(f"{source}: urdf_robots.{robot} must be a mapping with the URDF's path under urdf "
                          "(and base, tip, task, length_unit; docs/robots.md)")
    return entry


def export_settings(doc: dict, family: str, robot: str, source: str = "params.yaml") -> ExportSettings:
    """``export.<family>`` (with ``by_robot.<robot>``) of the params ``doc`` as
    :class:`~ikpipe.settings.ExportSettings` (IkpipeError naming ``source`` and the key)."""
    return validated(ExportSettings, family_section(doc, "export", family, robot), f"export.{family}", source)


def preset_overrides(current: dict, preset: dict, prefix: str = "") -> list[str]:
    """The ``dvc exp run --set-param`` overrides (Hydra's override grammar) that turn the parameters
    ``current`` (params.yaml) into ``preset`` (a preset file such as params/thesis.yaml), so that a
    preset runs as a DVC experiment and params.yaml is never copied over: ``~key`` deletes what the
    preset lacks, ``+key=value`` adds what params.yaml lacks, ``key=value`` sets what differs.
    Mappings present in both are compared key by key; every other value is replaced whole. DVC
    keeps params.yaml's key order, added keys last (the values are the preset's)."""
    out = [f"~{_override_key(prefix, key, 'the params file')}" for key in current if key not in preset]
    for key, value in preset.items():
        path, old = _override_key(prefix, key, "the preset"), current.get(key)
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


_OVERRIDE_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*|[0-9]+")
"""A key an override may name: a key of Hydra's grammar, and nothing that could end or split an argument."""


def _override_key(prefix: str, key, where: str) -> str:
    """``prefix`` + ``key``, the dotted path of an override; IkpipeError for a key that an override
    cannot name, or that would carry a line break or a grammar character into the printed arguments."""
    if not _OVERRIDE_KEY.fullmatch(str(key)):
        raise IkpipeError(f"preset: key {str(key)!r}{f' under {prefix[:-1]}' if prefix else ''} in {where} is "
                          "not a name a --set-param override can give (letters, digits, _ and -); rename it")
    return f"{prefix}{key}"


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
        if not value.isprintable():
            # `ikpipe preset` prints one argument a line for `xargs -d '\n'`: a line break (or another
            # control or format character) would hand dvc arguments of the preset's making
            raise IkpipeError(f"preset: {path} holds {value!r}, text with a line break or another control "
                              "character, which would split the `dvc exp run` arguments `ikpipe preset` prints "
                              "one a line; write it on one line of printable characters")
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, list):
        return "[" + ",".join(_hydra_value(v, path) for v in value) + "]"
    if isinstance(value, dict) and all(isinstance(k, str) and k.isidentifier() for k in value):
        return "{" + ",".join(f"{k}:{_hydra_value(v, f'{path}.{k}')}" for k, v in value.items()) + "}"
    raise IkpipeError(f"preset: {path} holds {value!r}, which a --set-param override cannot write "
                      f"(use numbers, strings, lists and mappings with identifier keys)")


PRESET_SECTIONS = ("families", "sample", "train", "eval", "export", "sim")
"""The top-level sections of params.yaml a preset must give."""

PRESET_OPTIONAL_SECTIONS = {"urdf_robots": {}}
"""The sections a preset may leave out, and what it means then (no robot declared by its URDF)."""


def check_preset(current: dict, preset, source: str, known_families, params_name: str = "params.yaml") -> None:
    """IkpipeError naming ``source`` (the preset) unless ``preset`` can stand for ``current`` (the
    params file ``params_name``): a mapping of every section of :data:`PRESET_SECTIONS` and no
    other, ``families`` a list of ``known_families``, ``train`` and ``export`` mappings of known
    families, and every value of the same kind (number, string, boolean, list, mapping) as
    ``current``'s at the same key (null stands for any). What it catches would otherwise become
    `dvc exp run` overrides deleting or retyping parameters."""
    example = "e.g. params/thesis.yaml"
    if not isinstance(preset, dict) or not preset:
        raise IkpipeError(f"{source} is {'empty' if not preset else 'not a YAML mapping'}: a preset is a params "
                          f"file with the sections {', '.join(PRESET_SECTIONS)} ({example})")
    unknown = [str(key) for key in preset if key not in PRESET_SECTIONS and key not in PRESET_OPTIONAL_SECTIONS]
    missing = [key for key in PRESET_SECTIONS if key not in preset]
    if unknown or missing:
        problem = f"unknown section(s) {', '.join(unknown)}" if unknown else f"no section {', '.join(missing)}"
        raise IkpipeError(f"{source} has {problem}: a preset is a params file with the sections "
                          f"{', '.join(PRESET_SECTIONS)} ({example})")
    known = sorted(known_families)
    families = preset["families"]
    if not isinstance(families, list) or not families or any(f not in known for f in families):
        raise IkpipeError(f"{source}: families must be a non-empty list of model families among "
                          f"{', '.join(known)}, got {families!r}")
    for section in ("train", "export"):
        if not isinstance(preset[section], dict):
            raise IkpipeError(f"{source}: {section} must map model families to their settings")
        strange = [str(f) for f in preset[section] if f not in known]
        if strange:
            raise IkpipeError(f"{source}: {section} has unknown model family {', '.join(strange)}; "
                              f"known: {', '.join(known)}")
    _check_kinds(current, preset, "", source, params_name)


def _kind(value) -> str | None:
    """What a value is, in messages; None for null (which stands for any)."""
    if value is None:
        return None
    for kinds, name in ((bool, "a boolean"), ((int, float), "a number"), (str, "a string"), (list, "a list"),
                        (dict, "a mapping")):
        if isinstance(value, kinds):
            return name
    return type(value).__name__


def _check_kinds(current: dict, preset: dict, prefix: str, source: str, params_name: str) -> None:
    for key, value in preset.items():
        if key not in current:
            continue
        path, old = f"{prefix}{key}", current[key]
        kind, old_kind = _kind(value), _kind(old)
        if kind is not None and old_kind is not None and kind != old_kind:
            raise IkpipeError(f"{source}: {path} is {kind} ({value!r}) where {params_name} has {old_kind} "
                              f"({old!r}); give {old_kind}")
        if isinstance(value, dict) and isinstance(old, dict):
            _check_kinds(old, value, f"{path}.", source, params_name)


def preset_arguments(params_path: Path, preset_path: Path) -> list[str]:
    """``dvc exp run`` arguments that run preset ``preset_path`` over ``params_path``: one
    ``--set-param=<override>`` per override of :func:`preset_overrides`, once the preset passed
    :func:`check_preset`."""
    from .models import FAMILIES   # the registry: not loaded by the stages that read params

    current = read_params(params_path)
    preset = load_yaml_file(preset_path, "PRESET", missing="give an existing preset file, e.g. params/thesis.yaml")
    check_preset(current, preset, f"PRESET {preset_path}", FAMILIES, str(params_path))
    preset = {**PRESET_OPTIONAL_SECTIONS, **preset}
    return [f"--set-param={o}" for o in preset_overrides(current, preset)]
