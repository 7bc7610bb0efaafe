"""Datasets: DLS labels consistent with the kinematics, byte-identical, atomic, bounded."""

import errno
import threading
from concurrent.futures import Executor, Future

import h5py
import numpy as np
import pytest

import ikpipe.dataset as ds
from ikpipe import sampling
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot
from ikpipe.region import region_from_spec


def set_write_chunk(monkeypatch, rows: int) -> None:
    """Configurations per write step, in the dataset writer and in the streams that feed it (one setting)."""
    monkeypatch.setattr(sampling, "WRITE_CHUNK", rows)


def test_schema_attributes_and_split_sizes(tmp_path):
    robot = load_robot("titan2")
    path = ds.sample(robot, tmp_path / "t.h5", n=1000, seed=3, damping=0.02, split=(0.7, 0.2, 0.1))
    attrs = ds.read_attrs(path)
    assert attrs["format"] == "ikpipe-dataset" and attrs["robot"] == "titan2"
    assert attrs["damping"] == 0.02 and attrs["seed"] == 3 and attrs["n"] == 1000
    assert attrs["inverse"] == "dls" and attrs["sampler"] == "uniform"
    assert attrs["robot_yaml"] == robot.source_text
    with h5py.File(path) as h5:
        sizes = [h5[s]["q"].shape[0] for s in ds.SPLITS]
        assert sizes == [700, 200, 100]
        assert h5["train/pose"].shape == (700, 4, 4)
        assert h5["train/jacobian"].shape == (700, 6, 6)
        assert h5["train/pinv"].shape == (700, 6, 6)
        assert "sigma" not in h5["test"]   # derived on reading: a function of the stored J
        assert all(h5[s][f].dtype == np.float64 for s in ds.SPLITS for f in ds.FIELDS)


@pytest.mark.parametrize("sampler", ["uniform", "sobol"])
def test_labels_are_the_dls_of_the_stored_jacobian(tmp_path, sampler):
    robot = load_robot("wam7")
    lam = 0.05
    path = ds.sample(robot, tmp_path / "w.h5", n=600, damping=lam, sampler=sampler)
    data = ds.read_split(path, "val", ds.FIELDS + ds.DERIVED)
    q, jac, pinv = data["q"], data["jacobian"], data["pinv"]
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    np.testing.assert_allclose(data["pose"], robot.fk(q), atol=1e-14)
    # independent formula: Jᵀ(JJᵀ + λ²I)⁻¹ by a dense solve
    expected = np.linalg.solve(jac @ jac.transpose(0, 2, 1) + lam**2 * np.eye(6), jac).transpose(0, 2, 1)
    np.testing.assert_allclose(pinv, expected, atol=1e-10)
    np.testing.assert_allclose(data["sigma"], np.linalg.svd(jac, compute_uv=False), atol=1e-12)


def test_corner_configurations_open_the_training_split(tmp_path):
    robot = load_robot("planar3r")
    path = ds.sample(robot, tmp_path / "p.h5", n=10_002)
    q = ds.read_split(path, "train", ("q",))["q"]
    np.testing.assert_array_equal(q[0], robot.lower)
    np.testing.assert_array_equal(q[1], robot.upper)
    assert len(q) + len(ds.read_split(path, "val")["q"]) + len(ds.read_split(path, "test")["q"]) == 10_002


def test_same_arguments_give_byte_identical_files_and_another_seed_does_not(tmp_path):
    robot = load_robot("titan2")
    a = ds.sample(robot, tmp_path / "a.h5", n=3000, seed=1).read_bytes()
    b = ds.sample(robot, tmp_path / "b.h5", n=3000, seed=1).read_bytes()
    c = ds.sample(robot, tmp_path / "c.h5", n=3000, seed=2).read_bytes()
    assert a == b
    assert a != c


def test_chunked_writes_give_the_same_bytes_as_one_chunk(tmp_path, monkeypatch):
    """Bounded memory (small chunks) must not change the file: the sample stream is chunk-invariant."""
    robot = load_robot("titan2")
    for sampler in ("uniform", "sobol"):
        whole = ds.sample(robot, tmp_path / "whole.h5", n=2500, sampler=sampler).read_bytes()
        set_write_chunk(monkeypatch, 97)
        chunked = ds.sample(robot, tmp_path / "chunked.h5", n=2500, sampler=sampler).read_bytes()
        monkeypatch.undo()
        assert whole == chunked


def test_an_interrupted_write_leaves_no_file_and_no_temporary(tmp_path):
    robot = load_robot("titan2")
    target = tmp_path / "partial.h5"

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="^$"):     # the interrupt itself, not an error it caused
        ds.sample(robot, target, n=200_000, progress=interrupt)
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_rewrite_keeps_the_previous_file(tmp_path):
    robot = load_robot("planar3r")
    target = ds.sample(robot, tmp_path / "p.h5", n=100)
    before = target.read_bytes()

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="^$"):     # the interrupt itself, not an error it caused
        ds.sample(robot, target, n=200_000, seed=9, progress=interrupt)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.h5"]


def test_progress_reaches_n(tmp_path, monkeypatch):
    set_write_chunk(monkeypatch, 100)
    seen = []
    ds.sample(load_robot("planar3r"), tmp_path / "p.h5", n=1000, progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (1000, 1000) and len(seen) >= 10
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


@pytest.mark.parametrize("kwargs, message", [
    ({"n": 0}, "n must be"), ({"n": -5}, "n must be"), ({"damping": -0.1}, "damping"),
    ({"split": (0.5, 0.5, 0.5)}, "sum to 1"), ({"split": (0.0, 0.5, 0.5)}, "train fraction"),
    ({"sampler": "grid"}, "unknown sampler"),
])
def test_bad_arguments_raise_and_write_nothing(tmp_path, kwargs, message):
    args = {"n": 100} | kwargs
    with pytest.raises(IkpipeError, match=message):
        ds.sample(load_robot("planar3r"), tmp_path / "x.h5", **args)
    assert list(tmp_path.iterdir()) == []


def test_reading_a_missing_or_foreign_or_corrupt_file_is_a_user_error(tmp_path):
    with pytest.raises(IkpipeError, match="does not exist"):
        ds.read_split(tmp_path / "none.h5", "train")
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not hdf5 at all")
    with pytest.raises(IkpipeError, match="not a readable HDF5"):
        ds.read_attrs(garbage)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = np.zeros(3)
    with pytest.raises(IkpipeError, match="not an ikpipe dataset"):
        ds.read_split(foreign, "train")


def test_dataset_robot_round_trips_the_robot_file(tmp_path):
    path = ds.sample(load_robot("titan2"), tmp_path / "t.h5", n=50)
    robot = ds.dataset_robot(path)
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (10, 6))
    np.testing.assert_array_equal(robot.jacobian(q), load_robot("titan2").jacobian(q))


class SerialExecutor(Executor):
    """Runs each job at once in the calling thread: ``sample``'s serial path."""

    def submit(self, fn, *args, **kwargs):
        future = Future()
        future.set_result(fn(*args, **kwargs))
        return future


@pytest.mark.parametrize("robot_name, region, chunk, n", [
    ("titan2", None, 65_536, 30_000), ("titan2", None, 997, 30_000), ("wam7", None, 1_500, 30_000),
    ("planar3r", {"method": "rejection", "joints_deg": [None, [0, 130], [0, 130]], "radius": 0.8,
                  "min_sigma": 0.7}, 1_000, 30_000),
    # reached from the reference by Newton steps, far dearer per sample than a draw: still 6 chunks or more
    ("titan2", {"reference_deg": [0, 60, -110, 30, 0, 0], "radius": 12.0, "cone_deg": 25.0, "min_sigma": 0.45},
     1_000, 6_000),
])
def test_labelling_ahead_on_threads_gives_the_serial_bytes(tmp_path, monkeypatch, robot_name, region, chunk, n):
    """The pool labels chunks while earlier ones are written; the draws, their order, the region's
    counts and so the file must be those of labelling each chunk in turn in one thread."""
    robot = load_robot(robot_name)
    working = None if region is None else region_from_spec(robot, region)
    set_write_chunk(monkeypatch, chunk)
    args = {"n": n, "seed": 5, "region": working}
    pooled = ds.sample(robot, tmp_path / "pooled.h5", **args).read_bytes()
    monkeypatch.setattr(ds, "ThreadPoolExecutor", lambda *a, **k: SerialExecutor())
    serial = ds.sample(robot, tmp_path / "serial.h5", **args).read_bytes()
    assert pooled == serial
    if working is not None:   # the conditioning rule and the region really dropped draws
        attrs = ds.read_attrs(tmp_path / "pooled.h5")
        assert attrs["region_dropped_conditioning"] > 0 and attrs["region_draws"] % chunk == 0


def test_the_stored_arrays_are_the_one_thread_labels_of_the_seeded_stream(tmp_path, monkeypatch):
    robot = load_robot("titan2")
    set_write_chunk(monkeypatch, 1_000)   # many chunks in flight at once
    path = ds.sample(robot, tmp_path / "t.h5", n=12_000, seed=7, split=(0.5, 0.25, 0.25))
    unit = np.random.default_rng(7).random((12_000 - 2, robot.dof))
    q = np.concatenate([robot.lower[None], robot.upper[None], robot.lower + unit * (robot.upper - robot.lower)])
    pose, jac, pinv = robot.fk_jacobian_dls(q, 0.01)   # the whole stream in one call
    expected = {"q": q, "pose": pose, "jacobian": jac, "pinv": pinv}
    rows = {"train": slice(0, 6_000), "val": slice(6_000, 9_000), "test": slice(9_000, 12_000)}
    for split, sl in rows.items():
        stored = ds.read_split(path, split, ds.FIELDS)
        for key in ds.FIELDS:
            np.testing.assert_array_equal(stored[key], expected[key][sl], err_msg=f"{split}/{key}")


def _label_threads():
    return [t for t in threading.enumerate() if t.name.startswith("ikpipe-label")]


def test_a_failing_write_is_raised_once_the_pool_has_stopped_and_leaves_nothing(tmp_path, monkeypatch):
    calls = []
    real = h5py.Dataset.__setitem__

    def fail_third_chunk(self, key, value):
        calls.append(key)
        if len(calls) > 2 * len(ds.FIELDS):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(self, key, value)

    set_write_chunk(monkeypatch, 2_000)
    monkeypatch.setattr(h5py.Dataset, "__setitem__", fail_third_chunk)
    with pytest.raises(IkpipeError, match=r"not enough space to write .*t\.h5 \(No space left on device"):
        ds.sample(load_robot("titan2"), tmp_path / "t.h5", n=40_000)
    assert list(tmp_path.iterdir()) == [] and _label_threads() == []


def test_an_error_while_labelling_on_the_pool_reaches_the_caller_and_leaves_nothing(tmp_path, monkeypatch):
    real, calls = sampling.label, []

    def fail_fourth_chunk(robot, q, damping):
        calls.append(len(q))
        if len(calls) == 4:
            raise IkpipeError("labelling failed")
        return real(robot, q, damping)

    set_write_chunk(monkeypatch, 2_000)
    monkeypatch.setattr(sampling, "label", fail_fourth_chunk)
    with pytest.raises(IkpipeError, match="^labelling failed$"):
        ds.sample(load_robot("titan2"), tmp_path / "t.h5", n=40_000)
    assert list(tmp_path.iterdir()) == [] and _label_threads() == []
    assert len(calls) <= 4 + sampling.LOOKAHEAD   # labelled at most LOOKAHEAD chunks ahead, the rest never drawn


def test_an_interrupt_stops_the_labelling_threads(tmp_path, monkeypatch):
    set_write_chunk(monkeypatch, 2_000)

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="^$"):
        ds.sample(load_robot("titan2"), tmp_path / "t.h5", n=40_000, progress=interrupt)
    assert list(tmp_path.iterdir()) == [] and _label_threads() == []
