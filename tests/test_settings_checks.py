"""Eval settings refused when they are read, before any tracking, each naming the file and the key;
YAML exponent floats read as numbers."""

import pytest

from ikpipe.errors import IkpipeError
from ikpipe.params import eval_damping, eval_settings
from ikpipe.yamlio import load_yaml


@pytest.mark.parametrize("section, message", [
    ({"closed_loop_gain": "ten"}, r"p\.yaml: eval\.closed_loop_gain must be a number > 0 \(1/s\), got 'ten'"),
    ({"closed_loop_gain": 0}, r"eval\.closed_loop_gain must be a number > 0"),
    ({"closed_loop_gain": float("nan")}, r"eval\.closed_loop_gain must be a number > 0"),
    ({"closed_loop_gain": True}, r"eval\.closed_loop_gain must be a number > 0"),
    ({"timing_repeats": -3}, r"p\.yaml: eval\.timing_repeats must be an integer >= 1 and <= 100, got -3"),
    ({"timing_repeats": 10**6}, r"eval\.timing_repeats must be an integer >= 1 and <= 100"),
    ({"timing_repeats": 2.5}, r"eval\.timing_repeats must be an integer"),
    ({"timing_steps": 0}, r"p\.yaml: eval\.timing_steps must be an integer >= 1, got 0"),
    ({"timing_steps": "many"}, r"eval\.timing_steps must be an integer >= 1"),
    ({"modes": ["sideways"]}, r"p\.yaml: eval\.modes must be a non-empty list of distinct modes among open, closed"),
    ({"modes": []}, r"eval\.modes must be a non-empty list"),
    ({"modes": "open"}, r"eval\.modes must be a non-empty list"),
    ({"modes": ["open", "open"]}, r"eval\.modes must be a non-empty list of distinct modes"),
    ({"modes": [["open"]]}, r"eval\.modes must be a non-empty list"),
    ({"suite": {"count": 10**9}}, r"p\.yaml: eval\.suite\.count must be an integer >= 0 and <= 10,000, got 1000000000"),
    ({"suite": {"count": 1e9}}, r"eval\.suite\.count must be an integer >= 0 and <= 10,000"),
    ({"suite": {"by_robot": {"titan2": {"count": 20_000}}}},
     r"eval\.suite\.by_robot\.titan2\.count must be an integer >= 0 and <= 10,000"),
    ({"suite": {"tries": 10**6}}, r"eval\.suite\.tries must be an integer >= 1 and <= 100"),
    ("closed", r"p\.yaml: 'eval' must be a mapping"),
])
def test_bad_eval_settings_are_refused_naming_the_file_and_key(section, message):
    with pytest.raises(IkpipeError, match=message):
        eval_settings({"eval": section}, "p.yaml")


def test_good_eval_settings_pass_and_keep_their_values():
    settings = eval_settings({"eval": {"modes": ["closed"], "closed_loop_gain": 2, "timing_repeats": 100,
                                       "timing_steps": 1, "suite": {"count": 10_000, "tries": 1}}})
    assert settings["modes"] == ["closed"] and settings["closed_loop_gain"] == 2
    assert settings["timing_repeats"] == 100 and settings["suite"]["count"] == 10_000
    assert settings["suite"]["seed"] == 0          # the defaults' keys are kept
    assert eval_settings({"eval": {"suite": None}})["suite"] is None


def test_eval_damping_names_the_file():
    with pytest.raises(IkpipeError, match=r"^p\.yaml: eval\.damping must be a number >= 0, got 'x'"):
        eval_damping({"eval": {"damping": "x"}}, "p.yaml")
    with pytest.raises(IkpipeError, match=r"set eval\.damping in p\.yaml$"):
        eval_damping({}, "p.yaml")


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
