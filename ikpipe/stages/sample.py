"""``ikpipe sample``: the working region from ``--region`` or params.yaml, then a DLS-labelled
dataset of the robot's joint space (HDF5)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..dataset import read_attrs, sample
from ..kinematics import Robot
from ..params import sample_region
from ..region import describe, region_from_spec


def run(robot: Robot, out: Path, *, n: int, seed: int, damping: float, sampler: str,
        split: tuple[float, float, float], corners: bool, region_text: str | None = None,
        params_path: Path | None = None, progress: Callable[[int, int], None] | None = None) -> str:
    """Sample ``n`` configurations of ``robot`` (in its working region, if one is given) labelled with
    DLS at damping λ = ``damping`` (robot length unit) and write the dataset at ``out``.

    ``progress(done, n)`` follows the sampling. Returns a one-line summary: the count, and the region
    with how many draws it kept.
    """
    spec, where = sample_region(params_path, robot.name, region_text)
    working = None if spec is None else region_from_spec(robot, spec, where)
    sample(robot, out, n=n, seed=seed, damping=damping, sampler=sampler, split=split, corners=corners,
           region=working, progress=progress)
    summary = f"{n} configurations of {robot.name}"
    if working is not None:
        attrs = read_attrs(out)
        summary += (f"; region: {describe(working, robot)}; kept {attrs['region_kept']:,} of "
                    f"{attrs['region_draws']:,} draws ({attrs['region_acceptance']:.2%}), "
                    f"{attrs['region_dropped_conditioning']:,} dropped by the conditioning rule")
    return summary
