"""The DLS reference file: an evaluation that reads the DLS's tracks from ``reference.h5`` gives the
same metrics as one that tracks the DLS itself, and a file made for other inputs is not used."""

import dataclasses
import math

import numpy as np
import pytest

from conftest import trajectories
from ikpipe.errors import IkpipeError
from ikpipe.evaluation import DLSReference, evaluate, plan, reference_tracks
from ikpipe.evaluation.reference import fingerprint, load, save
from ikpipe.evaluation.rollout import dls_predictor
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings
from ikpipe.region import region_from_spec

PLANAR = load_robot("planar3r")
REGION = region_from_spec(PLANAR, {"joints_deg": [None, [0, 130], [0, 130]], "radius": 0.8})
DLS = DLSReference(PLANAR, 0.01, REGION)
SECTION = {"trajectories": trajectories({"planar3r": {"circle": {"duration": 0.5}, "rectangle": {"duration": 0.8}}}),
           "suite": {"count": 3, "duration": 1.0}}
SETTINGS = eval_settings({"eval": SECTION})


def test_a_stored_reference_gives_the_metrics_of_tracking_the_dls_again(tmp_path):
    exact = dls_predictor(PLANAR, 0.01)
    model = lambda q: exact(q) * 1.02   # noqa: E731  a predictor that is not the DLS
    computed, _ = evaluate(model, plan(PLANAR, SETTINGS), DLS, timing=False)
    save(tmp_path / "reference.h5", reference_tracks(plan(PLANAR, SETTINGS), DLS))
    stored = load(tmp_path / "reference.h5", fingerprint(PLANAR, SETTINGS, 0.01, REGION))
    assert stored is not None and len(stored.suite_kept) == computed["suite.paths"] == 3
    assert set(stored.named) == {(t, m) for t in ("circle", "rectangle") for m in ("open", "closed")}
    reused, _ = evaluate(model, plan(PLANAR, SETTINGS), DLS, timing=False, tracks=stored)
    assert reused == computed
    assert computed["circle.open.pos_err_max_ratio"] > 1.0   # the comparison itself is not trivial


def test_a_reference_for_other_inputs_is_not_used(tmp_path):
    save(tmp_path / "reference.h5", reference_tracks(plan(PLANAR, SETTINGS), DLS))
    assert load(tmp_path / "reference.h5", fingerprint(PLANAR, SETTINGS, 0.02, REGION)) is None
    assert load(tmp_path / "reference.h5", fingerprint(PLANAR, SETTINGS, 0.01, None)) is None
    stale = load(tmp_path / "reference.h5", fingerprint(PLANAR, SETTINGS, 0.01, REGION))
    other = eval_settings({"eval": {**SECTION, "closed_loop_gain": 5.0}})
    # evaluate() checks the fingerprint itself: the stale reference is recomputed, not trusted (its
    # closed-loop tracks, at gain 10, would change the closed-loop metrics)
    assert evaluate(None, plan(PLANAR, other), DLS, timing=False, tracks=stale)[0] == \
        evaluate(None, plan(PLANAR, other), DLS, timing=False)[0]


@pytest.mark.parametrize("modes", [["open"], ["open", "closed"]])
def test_a_plan_without_named_trajectories_tracks_its_suite_as_the_full_plan_does(modes):
    # open loop only there is nothing left to batch-track (the suite's open tracks come from selecting
    # its paths); with closed loop the suite's paths are the whole batch
    full = plan(PLANAR, eval_settings({"eval": {**SECTION, "modes": modes}}))
    suite_only = dataclasses.replace(full, trajectories=[])
    ref, want = reference_tracks(suite_only, DLS), reference_tracks(full, DLS)
    assert ref.named == {} and len(want.named) == 2 * len(modes)
    assert ref.suite_kept == want.suite_kept and len(ref.suite_kept) == 3 and ref.suite_dropped == want.suite_dropped
    assert set(ref.suite) == set(want.suite) == set(modes)
    for mode in modes:
        for got, expected in zip(ref.suite[mode], want.suite[mode], strict=True):
            for name in ("q", "pinv", "command", "qdot"):
                np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=0, atol=1e-12)
            assert np.array_equal(got.clamped, expected.clamped)
    exact = dls_predictor(PLANAR, 0.01)
    model = lambda q: exact(q) * 1.02   # noqa: E731  a predictor that is not the DLS
    lines = []
    found, results = evaluate(model, suite_only, DLS, timing=False, tracks=ref, progress=lines.append)
    expected, _ = evaluate(model, full, DLS, timing=False, tracks=want)
    assert results == [] and set(found) == {k for k in expected if k.startswith("suite.")}
    assert all(math.isclose(found[k], expected[k], rel_tol=1e-12, abs_tol=1e-15) for k in found)
    assert found[f"suite.{modes[-1]}.pos_err_max_p95_ratio"] > 1.0   # the predictor is not the DLS
    assert any("0 trajectories and 3 suite paths" in line for line in lines)


def test_an_unreadable_reference_is_refused_with_advice(tmp_path):
    bad = tmp_path / "reference.h5"
    bad.write_text("not hdf5")
    with pytest.raises(IkpipeError, match="cannot read the DLS reference .*rerun `ikpipe eval-dls ROBOT`"):
        load(bad, "x")
