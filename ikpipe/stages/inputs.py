"""The one check that a stage's input (a dataset or a model folder) was made for the robot and
family the stage runs with, and opening a model folder with it."""

from __future__ import annotations

from pathlib import Path

from ..errors import IkpipeError
from ..kinematics import Robot

_MADE = {"dataset": ("sampled", "ikpipe sample"), "model": ("trained", "ikpipe train")}
"""Per kind of input: how it was made and the command that makes it."""


def check_made_for(robot: Robot, kind: str, path, *, robot_name: str | None, dof: int | None = None,
                   task_dim: int | None = None, robot_text: str | None = None, family: str | None = None,
                   want_family: str | None = None) -> None:
    """IkpipeError unless the ``kind`` ("dataset" or "model") at ``path`` was made for ``robot`` and,
    when ``want_family`` is given, holds a ``want_family`` model.

    Checks what the caller passes from the input's record: ``robot_name`` (None: unknown, not
    checked), ``dof`` and ``task_dim`` (the J† shape), ``robot_text`` (the robot file it was made
    with) and ``family``.
    """
    made, command = _MADE[kind]
    source = f"{kind} {path}"
    if want_family is not None and family != want_family:
        raise IkpipeError(f"{source} holds a {family!r} model, not {want_family!r}; give a {want_family} "
                          f"model folder or run family {family}")
    wrong_name = bool(robot_name) and robot_name != robot.name
    wrong_shape = dof is not None and (dof, task_dim) != (robot.dof, robot.task_dim)
    if wrong_name or wrong_shape:
        theirs = f"robot {robot_name!r}" if robot_name else "another robot"
        ours = repr(robot.name)
        if dof is not None:   # the J† shape tells the robots apart when the name is unknown
            theirs += f" (dof {dof}, task {task_dim})"
            ours += f" (dof {robot.dof}, task {robot.task_dim})"
        instead = f"use it with robot {robot_name} or " if robot_name else ""
        raise IkpipeError(f"{source} was {made} for {theirs}, not {ours}; {instead}give one {made} for "
                          f"{robot.name} (`{command} {robot.name} ...`)")
    if robot_text is not None and robot_text != robot.source_text:
        raise IkpipeError(f"{source} was {made} with a different {robot.name} robot file than the one given; "
                          f"make it again from this robot file with `{command}`")


def open_model(model_dir: Path | None, family: str, robot: Robot):
    """Load the model folder written by ``ikpipe train`` (``OUT/model``) and check that it holds a
    ``family`` model trained for ``robot``; returns the :class:`ikpipe.models.Model`."""
    from ..models import get_family, load_model   # here: the DLS stages never load the model families

    get_family(family)   # an unknown family is named before any folder is read
    if model_dir is None:
        raise IkpipeError(f"give --model DIR, the trained {family} model folder (e.g. data/{robot.name}/"
                          f"{family}/model)")
    model = load_model(model_dir)
    check_made_for(robot, "model", model_dir, robot_name=model.robot_name_, dof=model.dof_,
                   task_dim=model.task_dim_, family=model.family, want_family=family)
    return model
