"""The one check that a stage's input (a dataset or a model folder) was made for the robot and
family the stage runs with, and opening a model folder with it."""

from __future__ import annotations

from pathlib import Path

from ..errors import IkpipeError
from ..fileio import check_path_length
from ..kinematics import Robot

_MADE = {"dataset": ("sampled", "ikpipe sample", "resample"), "model": ("trained", "ikpipe train", "retrain")}
"""Per kind of input: how it was made, the command that makes it, and making it again."""

SHOWN_HASH = 12
"""Hex digits of a kinematics hash shown in messages."""


def check_made_for(robot: Robot, kind: str, path, *, robot_name: str | None, kinematics_hash: str | None,
                   dof: int | None = None, task_dim: int | None = None, family: str | None = None,
                   want_family: str | None = None) -> None:
    """IkpipeError unless the ``kind`` ("dataset" or "model") at ``path`` was made for ``robot`` and,
    when ``want_family`` is given, holds a ``want_family`` model.

    Checks what the caller passes from the input's record: ``robot_name`` (None: unknown, not
    checked), ``dof`` and ``task_dim`` (the J† shape), ``kinematics_hash`` (the
    :attr:`~ikpipe.kinematics.Robot.kinematics_hash` of the robot it was made for; None, as in files
    written before ikpipe recorded it, is refused) and ``family``.
    """
    made, command, again = _MADE[kind]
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
    if kinematics_hash is None:
        raise IkpipeError(f"{source} records no kinematics hash (it was {made} by an older ikpipe or without a "
                          f"robot), so it cannot be checked against {robot.name}; {again} it with `{command}`")
    if kinematics_hash != robot.kinematics_hash:
        raise IkpipeError(f"{source} was {made} for a different {robot.name} (kinematics hash "
                          f"{str(kinematics_hash)[:SHOWN_HASH]}…, this robot {robot.kinematics_hash[:SHOWN_HASH]}…); "
                          f"{again} it or pass the robot file it was {made} for")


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
                   task_dim=model.task_dim_, kinematics_hash=model.kinematics_hash_, family=model.family,
                   want_family=family)
    return model


def check_output_apart(out, inputs: dict[str, Path | None], option: str = "--out") -> None:
    """IkpipeError when the output path ``out`` (given as ``option``) is one of ``inputs`` (what → path;
    None skipped), lies inside one of their folders, or holds one: a stage must never write over what it
    reads or its other outputs; or when ``out`` is too long a path (:func:`ikpipe.fileio.check_path_length`)."""
    check_path_length(out)
    target = Path(out).resolve()
    for what, path in inputs.items():
        if path is None:
            continue
        source = Path(path).resolve()
        if target == source or source in target.parents or target in source.parents:
            raise IkpipeError(f"{option} {out} overlaps the {what} {path}; choose an output path outside it")
