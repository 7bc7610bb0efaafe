"""``ikpipe promote``: point an alias of a registered model at a robot's best model, the run with the
smallest headline metric in the robot's MLflow experiment among those trained on this robot file
(:func:`ikpipe.mlflow_runs.promote`)."""

from __future__ import annotations

from .. import mlflow_runs
from ..kinematics import Robot


def run(robot: Robot, alias: str, name: str | None = None) -> dict:
    """Set ``models:/<name>@<alias>`` (``name`` defaults to the robot's name) to the best model of
    ``robot``; returns what :func:`ikpipe.mlflow_runs.promote` returns."""
    return mlflow_runs.promote(robot.name, robot.length_unit, alias, name or robot.name, robot.kinematics_hash)
