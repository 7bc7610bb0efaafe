"""Eval settings refused when they are read, before any tracking, each naming the file and the key;
YAML exponent floats read as numbers."""

import pytest
from pydantic import ValidationError

from ikpipe.errors import IkpipeError
from ikpipe.params import eval_settings, export_settings, sample_settings
from ikpipe.yamlio import load_yaml


@pytest.mark.parametrize("section, message", [
    ({"closed_loop_gain": "ten"}, r"^p\.yaml: eval\.closed_loop_gain: Input should be a valid number, got 'ten'$"),
    ({"closed_loop_gain": 0}, r"^p\.yaml: eval\.closed_loop_gain: Input should be greater than 0, got 0$"),
    ({"closed_loop_gain": float("nan")}, r"eval\.closed_loop_gain: Input should be greater than 0, got nan"),
    ({"closed_loop_gain": True}, r"eval\.closed_loop_gain: Input should be a valid number, got True"),
    ({"timing_repeats": -3}, r"^p\.yaml: eval\.timing_repeats: Input should be greater than or equal to 1, got -3$"),
    ({"timing_repeats": 10**6}, r"eval\.timing_repeats: Input should be less than or equal to 100, got 1000000"),
    ({"timing_repeats": 2.5}, r"eval\.timing_repeats: Input should be a valid integer, got 2\.5"),
    ({"timing_steps": 0}, r"eval\.timing_steps: Input should be greater than or equal to 1, got 0"),
    ({"timing_steps": "many"}, r"eval\.timing_steps: Input should be a valid integer, got 'many'"),
    ({"modes": ["sideways"]}, r"^p\.yaml: eval\.modes\.0: Input should be 'open' or 'closed', got 'sideways'$"),
    ({"modes": []}, r"eval\.modes: Tuple should have at least 1 item"),
    ({"modes": "open"}, r"eval\.modes: Input should be a valid tuple, got 'open'"),
    ({"modes": ["open", "open"]}, r"^p\.yaml: eval\.modes: lists a mode twice, got \['open', 'open'\]$"),
    ({"modes": [["open"]]}, r"eval\.modes\.0: Input should be 'open' or 'closed', got \['open'\]"),
    ({"suite": {"count": 10**9}}, r"^p\.yaml: eval\.suite\.count: Input should be less than or equal to 10000, got 1000000000$"),
    ({"suite": {"count": 1e9}}, r"eval\.suite\.count: Input should be a valid integer, got 1000000000\.0"),
    ({"suite": {"by_robot": {"titan2": {"count": 20_000}}}},
     r"eval\.suite\.by_robot\.titan2\.count: Input should be less than or equal to 10000, got 20000"),
    ({"suite": {"tries": 10**6}}, r"eval\.suite\.tries: Input should be less than or equal to 100"),
    ({"suite": "many"}, r"^p\.yaml: eval\.suite: must be a mapping, got 'many'$"),
    ({"trajectories": {"titan2": "circle"}}, r"^p\.yaml: eval\.trajectories\.titan2: Input should be a valid dictionary, got 'circle'$"),
    ({"timing_step": 3}, r"^p\.yaml: eval\.timing_step: unknown key; the keys are modes, closed_loop_gain, "
                         r"dls_null_space_gain, timing_repeats, timing_steps, suite, trajectories, got 3$"),
    ("closed", r"^p\.yaml: eval: must be a mapping, got 'closed'$"),
])
def test_bad_eval_settings_are_refused_naming_the_file_and_key(section, message):
    with pytest.raises(IkpipeError, match=message):
        eval_settings({"eval": section}, "p.yaml")


def test_good_eval_settings_pass_keep_their_values_and_are_frozen():
    settings = eval_settings({"eval": {"modes": ["closed"], "closed_loop_gain": 2, "timing_repeats": 100,
                                       "timing_steps": 1, "suite": {"count": 10_000, "tries": 1}}})
    assert settings.modes == ("closed",) and settings.closed_loop_gain == 2.0
    assert type(settings.closed_loop_gain) is int     # a number is kept as given
    assert settings.timing_repeats == 100 and settings.suite.count == 10_000
    assert settings.suite.seed == 0 and settings.dls_null_space_gain == 0.0        # the defaults are kept
    assert eval_settings({"eval": {"suite": None}}).suite is None
    with pytest.raises(ValidationError, match="frozen"):
        settings.timing_steps = 5


def test_the_one_damping_is_the_robots_sample_entry_with_its_default_and_is_checked():
    doc = {"sample": {"titan2": {"damping": 0.02, "n": 100}}}
    assert sample_settings(doc, "titan2", "p.yaml").damping == 0.02
    assert sample_settings(doc, "wam7", "p.yaml").damping == 0.01 == sample_settings({}, "wam7").damping
    for bad, what in ((-1, "greater than or equal to 0"), (2e6, "less than or equal to 1000000"), ("x", "a valid number")):
        with pytest.raises(IkpipeError, match=rf"^p\.yaml: sample\.titan2\.damping: Input should be {what}"):
            sample_settings({"sample": {"titan2": {"damping": bad}}}, "titan2", "p.yaml")
    with pytest.raises(IkpipeError, match=r"^p\.yaml: sample\.titan2\.colour: unknown key; the keys are n, seed, "
                                          r"damping, sampler, split, region, chunk_rows, compression, got 1$"):
        sample_settings({"sample": {"titan2": {"colour": 1}}}, "titan2", "p.yaml")
    with pytest.raises(IkpipeError, match=r"sample\.titan2\.n: Input should be a valid integer, got '100'"):
        sample_settings({"sample": {"titan2": {"n": "100"}}}, "titan2", "p.yaml")


@pytest.mark.parametrize("text, value", [
    ("1.0e9", 1.0e9), ("1e9", 1.0e9), ("2.5E10", 2.5e10), ("-1.5e-3", -0.0015), ("+3.e2", 300.0),
    ("1_000.5e3", 1000500.0), ("1e-06", 1e-06),
])
def test_exponent_floats_with_or_without_fraction_or_sign_are_floats(text, value):
    got = load_yaml(f"a: {text}", "test")["a"]
    assert type(got) is float and got == value


@pytest.mark.parametrize("text, value", [
    ("10", 10), ("-7", -7), ("1_000", 1000), ("0x1F", 31), ("'1.0e9'", "1.0e9"), ("1.0e", "1.0e"),
    ("e9", "e9"), ("1.0e9x", "1.0e9x"), ("1.5", 1.5),
])
def test_integers_stay_integers_and_other_texts_keep_their_type(text, value):
    got = load_yaml(f"a: {text}", "test")["a"]
    assert type(got) is type(value) and got == value


def test_export_settings_merge_by_robot_join_format_lists_and_refuse_bad_values():
    doc = {"export": {"mlp": {"formats": ["text", "c"], "by_robot": {"titan2": {"onnx_dtype": "float64"}}}}}
    assert export_settings(doc, "mlp", "titan2").model_dump() == {"formats": "text,c", "onnx_dtype": "float64"}
    assert export_settings(doc, "mlp", "wam7").onnx_dtype == "float32" and export_settings({}, "rbf", "wam7").formats is None
    with pytest.raises(IkpipeError, match=r"^p\.yaml: export\.mlp\.onnx_dtype: Input should be 'float32' or 'float64', "
                                          r"got 'float16'$"):
        export_settings({"export": {"mlp": {"onnx_dtype": "float16"}}}, "mlp", "titan2", "p.yaml")
    with pytest.raises(IkpipeError, match=r"^p\.yaml: export\.mlp\.format: unknown key; the keys are formats, onnx_dtype"):
        export_settings({"export": {"mlp": {"format": "c"}}}, "mlp", "titan2", "p.yaml")
