"""`ikpipe sample`'s storage options (HDF5 chunk rows, compression) from the command line and from
params.yaml: the same arrays in another layout, byte-identical reruns, clear errors; the rate line."""

import re

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

import ikpipe.dataset as ds
from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot

runner = CliRunner()


def run_sample(*args):
    return runner.invoke(app, ["sample", *map(str, args)])


@pytest.fixture(scope="module")
def contiguous(tmp_path_factory):
    """Every split's arrays of a titan2 dataset written with the default storage."""
    path = ds.sample(load_robot("titan2"), tmp_path_factory.mktemp("plain") / "d.h5", n=9_000, seed=2)
    with h5py.File(path) as h5:
        assert all(h5[f"{s}/{f}"].chunks is None for s in ds.SPLITS for f in ds.FIELDS)   # contiguous
    return {split: ds.read_split(path, split, ds.FIELDS) for split in ds.SPLITS}


@pytest.mark.parametrize("chunk_rows, compression, chunks", [
    (None, "gzip", 4_096), (None, "lzf", 4_096), (1_000, "none", 1_000), (3_000, "gzip", 3_000),
    (65_536, "lzf", 6_300),   # a chunk is never longer than its split (train: 6,300)
])
def test_another_layout_stores_the_same_arrays(tmp_path, contiguous, chunk_rows, compression, chunks):
    args = {"n": 9_000, "seed": 2, "chunk_rows": chunk_rows, "compression": compression}
    path = ds.sample(load_robot("titan2"), tmp_path / "a.h5", **args)
    with h5py.File(path) as h5:
        pinv = h5["train/pinv"]
        assert pinv.chunks == (chunks, 6, 6)
        assert pinv.compression == (None if compression == "none" else compression)
    for split in ds.SPLITS:
        stored = ds.read_split(path, split, ds.FIELDS)
        for key in ds.FIELDS:
            np.testing.assert_array_equal(stored[key], contiguous[split][key], err_msg=f"{split}/{key}")
    again = ds.sample(load_robot("titan2"), tmp_path / "b.h5", **args)
    assert path.read_bytes() == again.read_bytes()


def test_gzip_makes_the_file_smaller_and_empty_splits_are_allowed(tmp_path):
    robot = load_robot("titan2")
    plain = ds.sample(robot, tmp_path / "p.h5", n=5_000, split=(1.0, 0.0, 0.0))
    packed = ds.sample(robot, tmp_path / "g.h5", n=5_000, split=(1.0, 0.0, 0.0), compression="gzip")
    assert packed.stat().st_size < 0.95 * plain.stat().st_size
    assert ds.read_split(packed, "val")["q"].shape == (0, 6)


@pytest.mark.parametrize("kwargs, message", [
    ({"chunk_rows": 0}, "chunk_rows must be a whole number .* from 1 to 65,536, got 0"),
    ({"chunk_rows": 65_537}, "chunk_rows must be .* got 65537"),
    ({"chunk_rows": 2.5}, "chunk_rows must be .* got 2.5"),
    ({"chunk_rows": True}, "chunk_rows must be .* got True"),
    ({"compression": "zstd"}, "compression must be one of none, gzip, lzf, got 'zstd'"),
    ({"compression": None}, "compression must be one of none, gzip, lzf, got None"),
])
def test_bad_storage_arguments_raise_and_write_nothing(tmp_path, kwargs, message):
    with pytest.raises(IkpipeError, match=message):
        ds.sample(load_robot("planar3r"), tmp_path / "x.h5", n=100, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_the_command_line_options_set_the_layout(tmp_path):
    out = tmp_path / "d.h5"
    result = run_sample("planar3r", "--n", 1_000, "--chunk-rows", 128, "--compression", "gzip", "--out", out)
    assert result.exit_code == 0, result.output
    with h5py.File(out) as h5:
        assert h5["val/q"].chunks == (128, 3) and h5["val/q"].compression == "gzip"


def test_params_yaml_sets_the_layout_and_the_options_override_it(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("sample:\n  planar3r: {n: 10, chunk_rows: 64, compression: lzf}\n")
    out = tmp_path / "d.h5"
    assert run_sample("planar3r", "--n", 1_000, "--params", params, "--out", out).exit_code == 0
    with h5py.File(out) as h5:
        assert h5["train/q"].chunks == (64, 3) and h5["train/q"].compression == "lzf"
    assert run_sample("planar3r", "--n", 1_000, "--params", params, "--compression", "none", "--chunk-rows", 100,
                      "--out", out).exit_code == 0
    with h5py.File(out) as h5:
        assert h5["train/q"].chunks == (100, 3) and h5["train/q"].compression is None


@pytest.mark.parametrize("entry, needle", [
    ("{chunk_rows: many}", "params.yaml: sample.planar3r.chunk_rows: Input should be a valid integer, got 'many'"),
    ("{chunk_rows: 100000}", "params.yaml: sample.planar3r.chunk_rows must be a whole number of configurations "
                             "per HDF5 chunk from 1 to 65,536, got 100000"),
    ("{compression: bzip2}", "params.yaml: sample.planar3r.compression must be one of none, gzip, lzf, got 'bzip2'"),
])
def test_a_bad_params_value_is_named_with_its_key_before_any_work(tmp_path, entry, needle):
    params = tmp_path / "params.yaml"
    params.write_text(f"sample:\n  planar3r: {entry}\n")
    result = run_sample("planar3r", "--n", 1_000, "--params", params, "--out", tmp_path / "d.h5")
    assert result.exit_code == 2
    assert needle in " ".join(result.output.split())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


@pytest.mark.parametrize("args, needle", [
    (["--chunk-rows", "0"], "--chunk-rows must be a whole number"),
    (["--compression", "zip"], "--compression must be one of none, gzip, lzf, got 'zip'"),
])
def test_a_bad_option_exits_2_naming_it(tmp_path, args, needle):
    result = run_sample("planar3r", "--n", 100, *args, "--out", tmp_path / "d.h5")
    assert result.exit_code == 2 and needle in " ".join(result.output.split())
    assert list(tmp_path.iterdir()) == []


def test_sample_ends_with_its_rate_size_and_wall_time(tmp_path):
    out = tmp_path / "d.h5"
    result = run_sample("titan2", "--n", 20_000, "--out", out)
    assert result.exit_code == 0, result.output
    last = result.output.strip().splitlines()[-1]
    found = re.fullmatch(r"([\d,]+) configurations/s: 20,000 in ([\d.]+) s, ([\d.]+) MB", last)
    assert found, last
    rate, seconds, megabytes = (float(g.replace(",", "")) for g in found.groups())
    assert megabytes == round(out.stat().st_size / 1e6, 1) and megabytes >= 20_000 * 752 / 1e6   # float64 q, pose, J, J† (6+16+36+36)
    assert abs(rate * seconds - 20_000) <= 0.02 * 20_000 + rate * 0.005   # rate = n / wall time (rounded)
