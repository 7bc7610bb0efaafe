"""Reading params.yaml (the study's parameters; layout in DESIGN.md) for the CLI stages."""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import IkpipeError


def read_params(path: Path | None) -> dict:
    """The whole params file as a mapping.

    With ``path`` None, ./params.yaml if it exists, else ``{}``; a path given
    explicitly must exist.
    """
    if path is None:
        path = Path("params.yaml")
        if not path.is_file():
            return {}
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    except FileNotFoundError:
        raise IkpipeError(f"params file {path} does not exist; give an existing --params file") from None
    except (OSError, yaml.YAMLError) as exc:
        raise IkpipeError(f"cannot read params file {path}: {exc}") from exc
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
