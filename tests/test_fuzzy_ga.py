"""Fuzzy-GA (thesis §5.2.2, Table 6-2, eq. 5.5): the chromosome, the fuzzy system built
from it, the seeded GA and persistence."""

import math

import numpy as np
import pytest
import skfuzzy

from ikpipe.errors import IkpipeError
from ikpipe.models import get_family, load_model
from ikpipe.models.fuzzy_ga import MF_COUNTS, decode, encode, evolve, n_bits, resolve_mf_bits
from ikpipe.models.fuzzy_system import fitness, infer, least_squares_table, memberships, mf_centres, rule_table


def test_chromosome_length_follows_table_6_2():
    # per input: 2 + 7 + 1 + 7 + 1 + 11 bits; the output has no angle
    assert n_bits(3) == 3 * 29 + 18


def test_encode_decode_round_trip_bits():
    rng = np.random.default_rng(0)
    for _ in range(50):
        bits = rng.integers(0, 2, n_bits(3))
        np.testing.assert_array_equal(encode(decode(bits, 3)), bits)


def test_decode_encode_round_trip_params_at_encoding_precision():
    rng = np.random.default_rng(1)
    params = {
        "n_mf": [int(m) for m in rng.choice(MF_COUNTS, 4)],
        "mf_spacing": [0.1 + 0.9 * k / 127 for k in rng.integers(0, 128, 4)],
        "mf_exp": [int(e) for e in rng.choice([-1, 1], 4)],
        "rb_spacing": [0.1 + 0.9 * k / 127 for k in rng.integers(0, 128, 4)],
        "rb_exp": [int(e) for e in rng.choice([-1, 1], 4)],
        "rb_angle": [2 * math.pi * k / 2048 for k in rng.integers(0, 2048, 3)],
    }
    back = decode(encode(params), 3)
    assert back["n_mf"] == params["n_mf"] and back["mf_exp"] == params["mf_exp"]
    for key in ("mf_spacing", "rb_spacing", "rb_angle"):
        np.testing.assert_allclose(back[key], params[key], atol=1e-12)
    # values off the code grid come back within half a code step (Table 6-2 precisions)
    params["mf_spacing"][0], params["rb_angle"][0] = 0.4567, 1.0
    back = decode(encode(params), 3)
    assert abs(back["mf_spacing"][0] - 0.4567) <= 0.45 / 127 + 1e-12
    assert abs(back["rb_angle"][0] - 1.0) <= math.pi / 2048 + 1e-12
    assert 0.1 <= min(back["mf_spacing"]) and max(back["mf_spacing"]) <= 1.0


def test_mf_bits_widen_the_mf_count_gene_and_round_trip(tmp_path):
    assert n_bits(2, mf_bits=3) == 2 * 30 + 19
    rng = np.random.default_rng(2)
    bits = rng.integers(0, 2, n_bits(2, mf_bits=3))
    np.testing.assert_array_equal(encode(decode(bits, 2, mf_bits=3), mf_bits=3), bits)
    first = int("".join(map(str, bits[:3])), 2)          # MSB first: the first input's count gene
    assert decode(bits, 2, mf_bits=3)["n_mf"][0] == 3 + 2 * first
    x = rng.uniform(-1, 1, (400, 2))
    y = np.sin(3 * x[:, :1]) * np.cos(2 * x[:, 1:])
    model = get_family("fuzzy_ga")(mf_bits=3, consequents="least_squares", generations=3, population=6,
                                   parents=3).fit(x, np.column_stack([y, -y]))
    sizes = [len(c) for system in model.systems(model.submodels_[0], 2) for c in system[0]]
    assert all(s in range(3, 18, 2) for s in sizes) and max(sizes) > 9   # beyond the thesis' 9
    model.save(tmp_path)
    np.testing.assert_array_equal(load_model(tmp_path).predict(x[:20]), model.predict(x[:20]))
    with pytest.raises(IkpipeError, match="would need up to 33\\^6 rules"):
        get_family("fuzzy_ga")(mf_bits=4).fit(np.zeros((10, 6)), np.zeros((10, 6)))
    with pytest.raises(IkpipeError, match="least-squares consequents for 6 inputs with up to 9 MFs need up to 234 GiB"):
        get_family("fuzzy_ga")(consequents="least_squares").fit(np.zeros((10, 6)), np.zeros((10, 6)))
    with pytest.raises(IkpipeError, match=r"fuzzy_ga: mf_bits: must be an integer 1\.\.6 .* or auto, got"):
        get_family("fuzzy_ga")(mf_bits=0).check_hyper()


def test_decode_rejects_wrong_length():
    with pytest.raises(IkpipeError, match="bits"):
        decode(np.zeros(10, dtype=int), 3)


def test_spacing_exponent_crowds_mfs_at_the_centre_or_the_limits():
    dense_centre = mf_centres(7, 0.5, -1)     # p = 2
    dense_limits = mf_centres(7, 0.5, 1)      # p = 0.5
    assert dense_centre[0] == -1 and dense_centre[-1] == 1
    assert np.diff(dense_centre)[3] < np.diff(dense_centre)[0]
    assert np.diff(dense_limits)[3] > np.diff(dense_limits)[0]


def test_memberships_equal_skfuzzy_trimf():
    c = mf_centres(5, 0.6, -1)
    x = np.concatenate([np.linspace(-1, 1, 201), c])
    feet = np.concatenate([[c[0]], c, [c[-1]]])
    got = memberships(x, c)
    for j in range(len(c)):
        np.testing.assert_allclose(got[:, j], skfuzzy.trimf(x, feet[j:j + 3]), atol=1e-14)


@pytest.mark.parametrize("sizes", [(3, 5), (4, 2, 3)])
def test_inference_is_the_weighted_average_of_rule_consequents(sizes):
    rng = np.random.default_rng(2)
    centres = [mf_centres(n, 0.7 if i % 2 else 0.4, (-1) ** i) for i, n in enumerate(sizes)]
    table = rng.normal(size=sizes)
    x = rng.uniform(-1, 1, (200, len(sizes)))
    feet = [np.concatenate([[c[0]], c, [c[-1]]]) for c in centres]
    mu = [np.stack([skfuzzy.trimf(x[:, i], feet[i][j:j + 3]) for j in range(len(c))], axis=1)
          for i, c in enumerate(centres)]
    w = mu[0]                                                    # product AND over every rule
    for m in mu[1:]:
        w = (w[..., None] * m.reshape((len(x),) + (1,) * (w.ndim - 1) + (-1,)))
    want = np.sum(w * table, axis=tuple(range(1, w.ndim))) / w.sum(axis=tuple(range(1, w.ndim)))
    np.testing.assert_allclose(infer(x, centres, table), want, atol=1e-12)


def test_characteristic_rule_base_follows_the_hyperplane():
    # normal (1, 0): the rule output depends on input 1 only, increasing, middle rule = middle output MF
    params = {"n_mf": [5, 3, 5], "mf_spacing": [1.0] * 3, "mf_exp": [1] * 3, "rb_spacing": [1.0] * 3,
              "rb_exp": [1] * 3, "rb_angle": [0.0, math.pi / 2]}
    table = rule_table(params, (-2.0, 0.0, 2.0))
    assert table.shape == (5, 3)
    np.testing.assert_allclose(table, table[:, :1] * np.ones((1, 3)), atol=1e-12)
    np.testing.assert_allclose(table[:, 0], [-2, -1, 0, 1, 2], atol=1e-12)
    # the middle output MF sits at the median; each half maps linearly to its side of the range
    np.testing.assert_allclose(rule_table(params, (-4.0, 1.0, 2.0))[:, 0], [-4, -1.5, 1, 1.5, 2], atol=1e-12)


def test_least_squares_consequents_equal_direct_lstsq():
    rng = np.random.default_rng(3)
    centres = [mf_centres(3, 0.8, 1), mf_centres(3, 0.5, -1)]
    x = rng.uniform(-1, 1, (300, 2))
    y = np.sin(3 * x[:, 0]) + x[:, 1] ** 2
    got = least_squares_table(x, y, centres, ridge=0.0)
    basis = np.eye(9).reshape(9, 3, 3)
    a = np.stack([infer(x, centres, b) for b in basis], axis=1)
    want = np.linalg.lstsq(a, y, rcond=None)[0].reshape(3, 3)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_fitness_is_equation_5_5():
    assert fitness(np.array([1.0, 2.0]), np.array([1.5, 1.0])) == pytest.approx(1 / (1 + 0.75))


def _data(n=400, seed=4):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.0, 2.0, (n, 2))
    return q, np.stack([np.sin(q[:, 0]) + 0.5 * q[:, 1], np.cos(q[:, 0] * q[:, 1])], axis=1)


def test_seeded_ga_best_fitness_never_decreases_and_improves():
    q, y = _data()
    x = q / 2.0
    reported = []
    bits, history, per_gen = evolve(x, y[:, 0], generations=15, population=16, parents=8,
                                    mutation_probability=0.05, elitism=2, consequents="characteristic",
                                    seed=3, report=lambda g, m: reported.append((g, m["best_fitness"])))
    assert len(history) == 15 and per_gen > 0
    assert all(b >= a for a, b in zip(history, history[1:]))
    assert history[-1] > history[0]
    assert [g for g, _ in reported] == list(range(1, 16))
    again, history2, _ = evolve(x, y[:, 0], generations=15, population=16, parents=8,
                                mutation_probability=0.05, elitism=2, consequents="characteristic", seed=3)
    np.testing.assert_array_equal(again, bits)
    assert history2 == history


def test_parallel_workers_give_the_same_model():
    q, y = _data()
    steps = []
    hyper = {"generations": 3, "population": 8, "parents": 4}
    one = get_family("fuzzy_ga")(workers=1, **hyper).fit(q, y)
    two = get_family("fuzzy_ga")(workers=2, **hyper).fit(q, y, callback=lambda g, m: steps.append(m))
    np.testing.assert_array_equal(one.predict(q), two.predict(q))
    np.testing.assert_array_equal(one.submodels_[0]["chromosomes"], two.submodels_[0]["chromosomes"])
    # every system's generations reach the caller, each under its own keys
    assert sorted({m["system"] for m in steps}) == [0, 1] and len(steps) == 6
    assert all(f"s{m['system']}.best_fitness" in m for m in steps)


@pytest.mark.parametrize("consequents", ["characteristic", "least_squares"])
def test_save_load_predict_identical(tmp_path, consequents):
    q, y = _data()
    model = get_family("fuzzy_ga")(generations=3, population=8, parents=4, consequents=consequents)
    model.fit(q, y, val=(q[:50], y[:50]))
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    q_new = np.random.default_rng(5).uniform(-2, 2, (60, 2))
    attributes = dict(vars(loaded))
    np.testing.assert_array_equal(loaded.predict(q_new), model.predict(q_new))
    assert vars(loaded).keys() == attributes.keys() and all(vars(loaded)[k] is v for k, v in attributes.items())
    info = model.fit_info_[0]["systems"]
    assert len(info) == 2 and len(info[0]["best_fitness"]) == 3
    # the stored fitness is eq. 5.5 of the stored system on the training data, in J† units
    assert 1 / (1 + np.mean(np.abs(model.predict(q)[:, 0] - y[:, 0]))) == pytest.approx(info[0]["best_fitness"][-1])


def test_bad_hyper_parameters_raise_user_errors():
    q, y = _data(20)
    with pytest.raises(IkpipeError, match="consequents"):
        get_family("fuzzy_ga")(consequents="mean").fit(q, y)
    with pytest.raises(IkpipeError, match="population"):
        get_family("fuzzy_ga")(population=4, parents=8).fit(q, y)


@pytest.mark.parametrize("hyper", [{}, {"consequents": "least_squares", "base_rotation": True,
                                        "group_columns": [[2], [1]]},
                                   {"consequents": "least_squares", "shared_partition": True, "smoothing": 1e-3,
                                    "groups": [[0, 3, 4], [1, 2, 5]]}])
def test_c_export_reproduces_predict(tmp_path, hyper):
    from ikpipe.export import export_model
    from ikpipe.kinematics import load_robot

    robot = load_robot("planar3r")
    q = robot.lower + np.random.default_rng(9).random((400, 3)) * (robot.upper - robot.lower)
    model = get_family("fuzzy_ga")(generations=2, population=6, parents=3, **hyper)
    model.fit(q, robot.dls(q, 0.01).reshape(400, -1), robot=robot)
    report = export_model(model, robot, ["c"], tmp_path)["c"]
    assert all(ch["configurations"] >= 1000 and ch["max_relative_error"] <= 1e-12 for ch in report["checks"])


# -- smoothing, shared partition, the banded solve ----------------------------------------------------

def _design(x, centres):
    """Dense interpolation design matrix ``(N, R)``: the output of each one-rule table."""
    shape = tuple(len(c) for c in centres)
    basis = np.eye(math.prod(shape)).reshape((-1,) + shape)
    return np.stack([infer(x, centres, b) for b in basis], axis=1)


def _second_derivative_rows(c):
    """Second derivative of the parabola through each three consecutive (c_j, t_j) (Lagrange
    form) times the squared mean spacing (2/(n-1))^2: ``(n-2, n)``."""
    n = len(c)
    rows = np.zeros((n - 2, n))
    for j in range(n - 2):
        a, b, e = c[j:j + 3]
        rows[j, j:j + 3] = 2 * np.array([1 / ((a - b) * (a - e)), 1 / ((b - a) * (b - e)), 1 / ((e - a) * (e - b))])
    return rows * (2 / (n - 1)) ** 2


def test_zero_smoothing_is_the_plain_least_squares_table_with_zero_for_unfired_rules():
    import scipy.sparse

    from ikpipe.models.fuzzy_numerics import solve_normal_equations

    rng = np.random.default_rng(10)
    centres = [mf_centres(5, 0.7, 1), mf_centres(4, 0.6, -1)]
    x = np.column_stack([rng.uniform(-1, 0.1, 300), rng.uniform(-1, 1, 300)])   # input 1 > 0.1 never fired
    y = np.sin(2 * x[:, 0]) + x[:, 1] ** 2
    a = scipy.sparse.csr_matrix(_design(x, centres))
    want = solve_normal_equations(a.T @ a, a.T @ y, 1e-12).reshape(5, 4)
    got = least_squares_table(x, y, centres, smoothing=0.0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    assert np.all(got[4] == 0) and np.all(got[3] != 0)      # the unfired rules keep the ridge's zero


def test_smoothing_minimises_the_penalised_objective():
    rng = np.random.default_rng(11)
    # sizes 3, 5, 4: the solve reorders the inputs (most MFs slowest); warped partitions
    centres = [mf_centres(3, 0.5, -1), mf_centres(5, 0.6, 1), mf_centres(4, 0.8, -1)]
    x = rng.uniform(-1, 1, (150, 3))
    x = x[(x[:, 0] < 0.3) | (x[:, 1] < -0.2)]              # some rules without samples
    y = np.column_stack([np.sin(3 * x[:, 0]) * x[:, 2] + x[:, 1] ** 2, np.cos(2 * x[:, 1]) - x[:, 0]])
    a = _design(x, centres)
    for mu in (1e-4, 1e-2, 1.0):
        w = mu * np.mean(np.sum(a**2, axis=0))
        blocks = [a]
        for i, c in enumerate(centres):
            eyes = [np.eye(len(cc)) for cc in centres]
            eyes[i] = _second_derivative_rows(c)
            blocks.append(np.sqrt(w) * np.kron(np.kron(eyes[0], eyes[1]), eyes[2]))
        stacked = np.vstack(blocks)
        rhs = np.vstack([y, np.zeros((len(stacked) - len(y), 2))])
        want = np.linalg.lstsq(stacked, rhs, rcond=None)[0].reshape(3, 5, 4, 2)
        got = least_squares_table(x, y, centres, ridge=0.0, smoothing=mu)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
        np.testing.assert_allclose(least_squares_table(x, y[:, 1], centres, ridge=0.0, smoothing=mu),
                                   want[..., 1], rtol=0, atol=1e-9 * np.abs(want).max())


def test_smoothing_extends_a_linear_function_into_rules_without_samples():
    rng = np.random.default_rng(12)
    c = mf_centres(9, 0.6, -1)                              # uneven spacing: divided differences
    x = rng.uniform(-1, -0.1, (200, 1))
    table = least_squares_table(x, 2 * x[:, 0] + 0.5, [c], smoothing=1e-3)
    assert np.sum(c > -0.1) >= 3                            # several rules with no sample at all
    np.testing.assert_allclose(table, 2 * c + 0.5, atol=1e-8)
    centres = [mf_centres(7, 0.8, 1), mf_centres(5, 1.0, 1)]
    x = np.column_stack([rng.uniform(-1, 0, 300), rng.uniform(-1, 1, 300)])    # left half only
    grid = np.meshgrid(*centres, indexing="ij")
    table = least_squares_table(x, 1 + 2 * x[:, 0] - 3 * x[:, 1], centres, smoothing=1e-2)
    np.testing.assert_allclose(table, 1 + 2 * grid[0] - 3 * grid[1], atol=1e-8)
    unsmoothed = least_squares_table(x, 1 + 2 * x[:, 0] - 3 * x[:, 1], centres)
    assert np.abs(unsmoothed - (1 + 2 * grid[0] - 3 * grid[1])).max() > 1    # without: zeros there


def test_banded_solve_with_many_right_hand_sides_equals_a_dense_solve():
    import scipy.sparse

    from ikpipe.models.fuzzy_numerics import solve_banded_spd

    rng = np.random.default_rng(13)
    for k, band, width in [(300, 40, 128), (50, 3, 7), (10, 0, 4), (7, 6, 128)]:
        low = sum(np.diag(rng.normal(size=k - o), -o) for o in range(band + 1))
        gram = low @ low.T + 0.1 * np.eye(k)                 # half-bandwidth `band`
        rhs = rng.normal(size=(k, 5))
        shift = 1e-3 * np.mean(np.diag(gram))
        want = np.linalg.solve(gram + shift * np.eye(k), rhs)
        got = solve_banded_spd(scipy.sparse.csr_matrix(gram), rhs, 1e-3, width=width)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.abs(want).max())
        np.testing.assert_allclose(solve_banded_spd(scipy.sparse.csr_matrix(gram), rhs[:, 0], 1e-3, width=width),
                                   want[:, 0], rtol=0, atol=1e-10 * np.abs(want).max())


def test_shared_partition_is_one_partition_with_per_element_least_squares_tables(tmp_path):
    q, y = _data(500)
    y = np.column_stack([y, q[:, 0] * q[:, 1], q[:, 1] ** 2])
    hyper = {"consequents": "least_squares", "shared_partition": True, "smoothing": 1e-3, "generations": 3,
             "population": 6, "parents": 3}
    model = get_family("fuzzy_ga")(**hyper).fit(q, y, val=(q[:50], y[:50]))
    (state, x), = model.normalised_inputs(q)
    assert len(np.unique(state["chromosomes"], axis=0)) == 1
    systems = model.systems(state, 2)
    assert len(systems) == 4
    for k, (centres, table) in enumerate(systems):
        for c, c0 in zip(centres, systems[0][0]):
            np.testing.assert_array_equal(c, c0)
        want = least_squares_table(x, y[:, k], centres, smoothing=1e-3)
        np.testing.assert_allclose(table, want, rtol=0, atol=1e-10 * np.abs(want).max())
    info = model.fit_info_[0]
    assert info["shared_partition"] and len(info["best_fitness"]) == 3 and len(info["systems"]) == 4
    # the GA's fitness is eq. 5.5 over the errors of all of the group's elements
    assert 1 / (1 + np.mean(np.abs(model.predict(q) - y))) == pytest.approx(info["best_fitness"][-1])
    assert info["systems"][2]["val_mean_abs_error"] == pytest.approx(
        np.mean(np.abs(model.predict(q[:50])[:, 2] - y[:50, 2])))
    model.save(tmp_path)
    np.testing.assert_array_equal(load_model(tmp_path).predict(q[:30]), model.predict(q[:30]))


@pytest.mark.parametrize("hyper,message", [
    ({"smoothing": -1.0}, r"fuzzy_ga: smoothing: Input should be greater than or equal to 0, got -1\.0"),
    ({"smoothing": float("nan")}, r"fuzzy_ga: smoothing: Input should be .*, got nan"),
    ({"smoothing": True}, r"fuzzy_ga: smoothing: Input should be a valid number, got True"),
    ({"smoothing": "1e-3"}, r"fuzzy_ga: smoothing: Input should be a valid number, got '1e-3'"),
    ({"smoothing": 1e-3, "consequents": "characteristic"}, "smoothing applies to least-squares"),
    ({"shared_partition": "yes"}, r"fuzzy_ga: shared_partition: Input should be a valid boolean, got 'yes'"),
    ({"shared_partition": True, "consequents": "characteristic"}, "shared_partition needs consequents: least_squares"),
])
def test_bad_smoothing_and_shared_partition_are_refused(hyper, message):
    q, y = _data(20)
    with pytest.raises(IkpipeError, match=message):
        get_family("fuzzy_ga")(**{"consequents": "least_squares", **hyper}).fit(q, y)


def test_smoothing_doubles_the_band_in_the_memory_check():
    with pytest.raises(IkpipeError, match="for 6 inputs with up to 9 MFs need up to 468 GiB"):
        get_family("fuzzy_ga")(consequents="least_squares", smoothing=1e-3).fit(np.zeros((10, 6)), np.zeros((10, 6)))


@pytest.mark.parametrize("n_in, bits, rules", [(1, 4, 33), (2, 4, 33 ** 2), (3, 3, 17 ** 3), (4, 2, 9 ** 4),
                                               (5, 1, 5 ** 5), (6, 1, 5 ** 6)])
def test_auto_mf_bits_is_the_most_bits_whose_rule_table_fits_the_budget(n_in, bits, rules):
    """The largest table of b bits has (2^(b+1) + 1)^n_in rules; auto keeps it within 10,000 (up to
    4 bits) and falls back to 1 bit when even 5 MFs per input exceed it."""
    assert resolve_mf_bits("auto", n_in) == bits
    assert (2 ** (bits + 1) + 1) ** n_in == rules
    assert rules <= 10_000 or bits == 1
    assert bits == 4 or (2 ** (bits + 2) + 1) ** n_in > 10_000


def test_auto_mf_bits_are_stored_resolved_in_the_model():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (200, 2))
    y = np.c_[q[:, 0] * q[:, 1], np.sin(q[:, 0])]
    model = get_family("fuzzy_ga")(mf_bits="auto", consequents="least_squares", population=4, parents=2,
                                   generations=2, workers=1).fit(q, y)
    assert [int(sub["mf_bits"]) for sub in model.submodels_] == [4]
    with pytest.raises(IkpipeError, match=r"fuzzy_ga: mf_bits: must be an integer 1\.\.6 .* or auto, got 'many'"):
        get_family("fuzzy_ga")(mf_bits="many").check_hyper()


def test_the_memory_estimate_counts_the_inputs_the_fit_will_have():
    from ikpipe.kinematics import load_robot

    titan = load_robot("titan2")    # its roll joint is invariant (thesis Table 3-3): q2..q5 with base_rotation
    with_base = get_family("fuzzy_ga")(base_rotation=True, population=1000)
    assert with_base.input_count(titan) == 4
    assert get_family("fuzzy_ga")(population=1000).input_count(titan) == 5
    assert with_base.fit_memory_bytes(titan, 100) == 2 * 8 * 1000 * n_bits(4, resolve_mf_bits("auto", 4))
    assert n_bits(4, resolve_mf_bits("auto", 4)) > n_bits(1, resolve_mf_bits("auto", 1))   # more than one input's
