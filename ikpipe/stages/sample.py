"""``ikpipe sample``: the working region from ``--region`` or params.yaml, then a DLS-labelled
dataset of the robot's joint space (HDF5)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..dataset import check_storage, read_attrs, sample, split_sizes
from ..errors import IkpipeError
from ..kinematics import Robot
from ..params import sample_entry, sample_region
from ..region import describe, region_from_spec
from ..resources import check_disk
from ..settings import SampleSettings
from .inputs import check_output_apart

HDF5_OVERHEAD = 1 << 20
"""Bytes a dataset file holds besides its arrays (attributes, robot file text, object headers), at most."""


def run(robot: Robot, out: Path, *, n: int | None = None, seed: int | None = None, damping: float | None = None,
        sampler: str | None = None, split: tuple[float, ...] | None = None, corners: bool | None = None,
        region_text: str | None = None, params_path: Path | None = None, chunk_rows: int | None = None,
        compression: str | None = None, progress: Callable[[int, int], None] | None = None) -> str:
    """Sample ``n`` configurations of ``robot`` (in its working region, if one is given) labelled with
    DLS at damping λ = ``damping`` (robot length unit) and write the dataset at ``out``.

    ``n``, ``seed``, ``damping``, ``sampler``, ``split`` (train, val, test fractions), ``chunk_rows`` and
    ``compression``: the value given (the command line), else ``sample.<robot>``'s in ``params_path``,
    else the default (:class:`ikpipe.settings.SampleSettings`): one source for every setting.

    A dataset larger than the free space beside ``out`` (:func:`dataset_bytes`) is refused before
    any work. ``corners`` None: the two corner configurations without a region, none with one (they
    lie outside any task region: True with a region is refused). ``progress(done, n)`` follows the
    sampling. Returns a one-line summary: the count, and the region with how many draws it kept.
    """
    entry = sample_entry(params_path, robot.name)
    n, seed, damping, sampler, split = (entry_value if given is None else given for given, entry_value in (
        (n, entry.n), (seed, entry.seed), (damping, entry.damping), (sampler, entry.sampler), (split, entry.split)))
    chunk_rows, compression = storage_settings(params_path, robot.name, entry, chunk_rows, compression)
    spec, where = sample_region(params_path, robot.name, region_text, entry)
    if corners and spec is not None:
        raise IkpipeError(f"--corners cannot be used with a working region ({where}): the corner "
                          "configurations lie outside it; leave out --corners")
    corners = spec is None if corners is None else corners
    check_output_apart(out, {"robot file": robot.source_path, "params file": params_path})
    if isinstance(n, int) and n > 0:   # sample() refuses other values with its own message
        split_sizes(n, split)   # a bad split is named before the size
        check_disk(Path(out).parent, dataset_bytes(robot, n), f"a dataset of {n:,} configurations of {robot.name}",
                   "sample fewer configurations (--n) or write it to a larger file system (--out)")
    working = None if spec is None else region_from_spec(robot, spec, where)
    sample(robot, out, n=n, seed=seed, damping=damping, sampler=sampler, split=split, corners=corners,
           region=working, chunk_rows=chunk_rows, compression=compression, progress=progress)
    summary = f"{n} configurations of {robot.name}"
    if working is not None:
        attrs = read_attrs(out)
        summary += (f"; region: {describe(working, robot)}; kept {attrs['region_kept']:,} of "
                    f"{attrs['region_draws']:,} draws ({attrs['region_acceptance']:.2%}), "
                    f"{attrs['region_dropped_conditioning']:,} dropped by the conditioning rule")
    return summary


def storage_settings(params_path: Path | None, robot: str, entry: SampleSettings, chunk_rows: int | None,
                     compression: str | None) -> tuple[int | None, str]:
    """HDF5 chunk rows and compression, checked: the options where given (not None), else ``entry``'s
    (``sample.<robot>`` of ``params_path``), else None (contiguous) and ``"none"``. IkpipeError naming the
    option or the params key that is wrong."""
    names = ["--chunk-rows", "--compression"]
    if chunk_rows is None and entry.chunk_rows is not None:
        chunk_rows, names[0] = entry.chunk_rows, f"{params_path}: sample.{robot}.chunk_rows"
    if compression is None and entry.compression is not None:
        compression, names[1] = entry.compression, f"{params_path}: sample.{robot}.compression"
    compression = "none" if compression is None else compression
    check_storage(chunk_rows, compression, tuple(names))
    return chunk_rows, compression


def dataset_bytes(robot: Robot, n: int) -> int:
    """Bytes of the dataset file for ``n`` configurations: every field of :mod:`ikpipe.dataset`
    (q, pose, jacobian, pinv, sigma) in float64, plus :data:`HDF5_OVERHEAD` (uncompressed: an upper
    bound of a compressed file)."""
    per_sample = robot.dof + 16 + 2 * robot.task_dim * robot.dof + min(robot.task_dim, robot.dof)
    return 8 * n * per_sample + HDF5_OVERHEAD
