"""The fuzzy gains: skfuzzy reference, vectorised Mamdani, the compiled table and k_gains.

The behaviour tests follow the paper (section III-A, Fig. 2) and are checked on the direct
scikit-fuzzy evaluation and on the compiled table alike.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aigtool.config import Config
from aigtool.errors import ConfigError
from aigtool.grid import fuzzy
from aigtool.grid.fuzzy import kernel
from aigtool.rules import DEFAULT_RULES_PATH, load_rules

S = Config().sensors
QUALITIES = (S.laser.quality, S.ir.quality, S.foot.quality, S.scanner.quality)
CRED_MIN = Config().grid.cred_min
NEVER_MS = 1e12  # age of a never-measured cell, as the grid passes it


@pytest.fixture(scope="module")
def rules() -> fuzzy.RuleSet:
    return load_rules(None)


@pytest.fixture(scope="module")
def table(rules: fuzzy.RuleSet) -> fuzzy.GainTable:
    return fuzzy.compile_gain_table(rules, QUALITIES)


@numba.njit
def _table_gains(args, kind, motion, neigh, count, age, sensors):  # type: ignore[no-untyped-def]
    # k_gains called from another njit kernel, over arrays: the way the grid uses it
    n = len(kind)
    k_cred = np.empty(n)
    k_in = np.empty(n)
    for i in range(n):
        k_cred[i], k_in[i] = fuzzy.k_gains(args, kind[i], motion[i], neigh[i], count[i], age[i],
                                           sensors[i])
    return k_cred, k_in


def table_gains(table: fuzzy.GainTable, kind, motion, neigh, count, age, sensors
                ):  # type: ignore[no-untyped-def]
    arrs = np.broadcast_arrays(np.asarray(kind), np.asarray(motion, float),
                               np.asarray(neigh, float), np.asarray(count), np.asarray(age, float),
                               np.asarray(sensors))
    shape = arrs[0].shape
    kc, ki = _table_gains(table.kernel_args, arrs[0].ravel().astype(np.int64),
                          np.ascontiguousarray(arrs[1].ravel()),
                          np.ascontiguousarray(arrs[2].ravel()),
                          arrs[3].ravel().astype(np.int64), np.ascontiguousarray(arrs[4].ravel()),
                          arrs[5].ravel().astype(np.int64))
    return kc.reshape(shape), ki.reshape(shape)


def random_inputs(n: int, seed: int) -> dict[str, np.ndarray]:
    """Seeded random inputs over the whole domain, including clamped counts and ages."""
    rng = np.random.default_rng(seed)
    age = rng.uniform(0.0, 12_000.0, n)
    age[rng.random(n) < 0.1] = NEVER_MS
    return {"kind": rng.integers(0, fuzzy.N_SENSOR_KINDS, n), "motion": rng.random(n),
            "neigh": rng.random(n), "count": rng.integers(0, 15, n), "age": age,
            "sensors": rng.integers(0, 5, n)}


# ---------------------------------------------------------------- reference and table accuracy


def test_vectorised_mamdani_equals_skfuzzy(rules: fuzzy.RuleSet) -> None:
    x = random_inputs(200, seed=1)
    q = np.asarray(QUALITIES)[x["kind"]]
    args = (q, x["motion"], x["neigh"], x["count"], x["age"], x["sensors"])
    ref_cred, ref_in = fuzzy.direct_gains(rules, *args)
    cred, k_in = fuzzy.evaluate(rules, *args)
    np.testing.assert_allclose(cred, ref_cred, rtol=0, atol=1e-12)
    np.testing.assert_allclose(k_in, ref_in, rtol=0, atol=1e-12)


def test_direct_gains_scalar_equals_array_mode(rules: fuzzy.RuleSet) -> None:
    one = fuzzy.direct_gains(rules, 0.8, 0.3, 0.45, 3, 700.0, 1)
    arr = fuzzy.direct_gains(rules, np.array([0.8, 0.5]), 0.3, 0.45, 3, 700.0, 1)
    assert isinstance(one[0], float)
    assert one == pytest.approx((arr[0][0], arr[1][0]), abs=1e-12)


def test_table_error_against_skfuzzy_below_1e_3(rules: fuzzy.RuleSet,
                                                table: fuzzy.GainTable) -> None:
    x = random_inputs(400, seed=20240613)
    q = np.asarray(QUALITIES)[x["kind"]]
    ref_cred, ref_in = fuzzy.direct_gains(rules, q, x["motion"], x["neigh"], x["count"], x["age"],
                                          x["sensors"])
    cred, k_in = table_gains(table, **x)
    assert np.abs(cred - ref_cred).max() < 1e-3
    assert np.abs(k_in - ref_in).max() < 1e-3


def test_table_error_on_many_points_against_vectorised(rules: fuzzy.RuleSet,
                                                       table: fuzzy.GainTable) -> None:
    x = random_inputs(50_000, seed=7)
    q = np.asarray(QUALITIES)[x["kind"]]
    ref_cred, ref_in = fuzzy.evaluate(rules, q, x["motion"], x["neigh"], x["count"], x["age"],
                                      x["sensors"])
    cred, k_in = table_gains(table, **x)
    assert np.abs(cred - ref_cred).max() < 1e-3
    assert np.abs(k_in - ref_in).max() < 1e-3
    assert max(table.error_estimate) < 1e-3


def test_default_rules_compile_to_separable_tables(table: fuzzy.GainTable) -> None:
    assert [s.separable for s in table.stages()] == [True, True]
    assert table.nbytes < 8_000_000


def test_table_is_deterministic(rules: fuzzy.RuleSet, table: fuzzy.GainTable) -> None:
    fuzzy.forget_tables()
    again = fuzzy.compile_gain_table(rules, QUALITIES)
    assert again is not table
    assert again.to_bytes() == table.to_bytes()
    assert fuzzy.compile_gain_table(rules, QUALITIES) is again  # in-memory cache


def test_table_bytes_round_trip_and_reject_corruption(table: fuzzy.GainTable) -> None:
    data = table.to_bytes()
    back = fuzzy.GainTable.from_bytes(data)
    assert back.to_bytes() == data
    assert np.array_equal(back.fbuf, table.fbuf) and np.array_equal(back.ibuf, table.ibuf)
    nl = data.index(b"\n")
    for broken in (data[:-1], data + b"\0", data[:nl], data[:nl + 9] + b"\1" + data[nl + 10:],
                   b"{}\n", b"not json\n"):
        with pytest.raises(ValueError):
            fuzzy.GainTable.from_bytes(broken)


def test_equal_qualities_share_slices(rules: fuzzy.RuleSet) -> None:
    same = fuzzy.compile_gain_table(rules, (0.8, 0.8, 0.8, 0.8))
    kc, ki = table_gains(same, np.arange(4), 0.3, 0.5, 4, 600.0, 1)
    assert np.all(kc == kc[0]) and np.all(ki == ki[0])
    assert same.nbytes < fuzzy.compile_gain_table(rules, QUALITIES).nbytes


def test_compile_rejects_bad_qualities(rules: fuzzy.RuleSet) -> None:
    with pytest.raises(ValueError, match="expected 4 values"):
        fuzzy.compile_gain_table(rules, (0.8, 0.5))
    with pytest.raises(ValueError, match=r"values in \[0, 1\]"):
        fuzzy.compile_gain_table(rules, (0.8, 0.5, 1.5, 0.7))


# ---------------------------------------------------------------- k_gains itself


@settings(max_examples=300, deadline=None)
@given(kind=st.integers(0, 3), motion=st.floats(-1, 2) | st.just(float("nan")),
       neigh=st.floats(-1, 2) | st.just(float("nan")), count=st.integers(-5, 10_000),
       age=st.floats(-1e3, 1e15) | st.just(float("nan")), sensors=st.integers(-3, 20))
def test_k_gains_outputs_stay_in_unit_interval(table: fuzzy.GainTable, kind: int, motion: float,
                                              neigh: float, count: int, age: float,
                                              sensors: int) -> None:
    k_cred, k_in = fuzzy.k_gains(table.kernel_args, kind, motion, neigh, count, age, sensors)
    assert 0.0 <= k_cred <= 1.0 and 0.0 <= k_in <= 1.0


def test_k_gains_clamps_to_the_table(table: fuzzy.GainTable) -> None:
    args = table.kernel_args
    top = int(load_rules(None).variables["count"].hi)
    assert fuzzy.k_gains(args, 0, 0.3, 0.5, 10 * top, 500.0, 1) == \
        fuzzy.k_gains(args, 0, 0.3, 0.5, top, 500.0, 1)
    assert fuzzy.k_gains(args, 0, 0.3, 0.5, 4, NEVER_MS, 1) == \
        fuzzy.k_gains(args, 0, 0.3, 0.5, 4, 10_000.0, 1)
    assert fuzzy.k_gains(args, 0, 0.3, 0.5, 4, 500.0, 9) == \
        fuzzy.k_gains(args, 0, 0.3, 0.5, 4, 500.0, 4)
    assert fuzzy.k_gains(args, 0, 1.7, -0.2, 4, 500.0, 1) == \
        fuzzy.k_gains(args, 0, 1.0, 0.0, 4, 500.0, 1)


def test_k_gains_rejects_an_unknown_sensor_kind(table: fuzzy.GainTable) -> None:
    with pytest.raises(ValueError, match="sensor kind out of range"):
        fuzzy.k_gains(table.kernel_args, fuzzy.N_SENSOR_KINDS, 0.0, 0.0, 0, 0.0, 0)


def test_sensor_kind_constants() -> None:
    assert (fuzzy.SENSOR_LASER, fuzzy.SENSOR_IR, fuzzy.SENSOR_FOOT, fuzzy.SENSOR_SCANNER) == \
        (0, 1, 2, 3)
    assert fuzzy.N_SENSOR_KINDS == 4


# ---------------------------------------------------------------- the paper's relations


def _both(rules: fuzzy.RuleSet, table: fuzzy.GainTable, kind, motion, neigh, count, age, sensors
          ):  # type: ignore[no-untyped-def]
    """Yield (name, k_cred, k_in) from the direct skfuzzy evaluation and from the table."""
    arrs = np.broadcast_arrays(np.asarray(kind), np.asarray(motion, float),
                               np.asarray(neigh, float), np.asarray(count),
                               np.asarray(age, float), np.asarray(sensors))
    q = np.asarray(QUALITIES)[arrs[0]]
    yield ("skfuzzy", *fuzzy.direct_gains(rules, q, *arrs[1:]))
    yield ("table", *table_gains(table, *arrs))


@pytest.fixture(scope="module")
def context() -> dict[str, np.ndarray]:
    """Seeded combinations of the other inputs, one per row (broadcast against a swept axis)."""
    rng = np.random.default_rng(11)
    n = 24
    return {"kind": rng.integers(0, 4, (n, 1)), "motion": rng.random((n, 1)),
            "neigh": rng.random((n, 1)), "count": rng.integers(1, 12, (n, 1)),
            "age": rng.uniform(0, 9000, (n, 1)), "sensors": rng.integers(1, 4, (n, 1))}


def test_k_in_falls_and_k_cred_rises_with_count(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    counts = np.arange(0, 13)[None, :]
    # Fig. 2 (left) holds the age fixed at a value that is not outdated
    c = dict(context, count=counts, age=np.minimum(context["age"], 1999.0))
    for name, k_cred, k_in in _both(rules, table, **c):
        assert np.all(np.diff(k_in, axis=1) <= 1e-9), name
        assert np.all(np.diff(k_cred, axis=1) >= -1e-9), name
        # clearly, not only weakly
        assert np.all(k_in[:, -1] < k_in[:, 0] - 0.2), name
        assert np.all(k_cred[:, -1] > k_cred[:, 0] + 0.3), name


def test_outdated_often_measured_cells_get_a_very_high_k_in(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    # paper: IF age = outdated AND amount of measurements = many THEN k_in = very high
    c = dict(context, count=np.arange(6, 13)[None, :], age=8000.0)
    for name, _, k_in in _both(rules, table, **c):
        assert np.all(k_in > 0.8), name
        assert np.all(k_in > table_gains(table, context["kind"], context["motion"],
                                         context["neigh"], 8, 1000.0, context["sensors"])[1]
                      + 0.2), name


def test_k_in_rises_with_age_and_k_cred_ignores_it(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    ages = np.concatenate([np.linspace(0, 10_000, 21), [NEVER_MS]])[None, :]
    c = dict(context, age=ages)
    for name, k_cred, k_in in _both(rules, table, **c):
        assert np.all(np.diff(k_in, axis=1) >= -1e-9), name
        assert np.all(k_cred == k_cred[:, :1]), name
        assert np.all(k_in[:, -1] > k_in[:, 0] + 0.2), name  # Fig. 2 (right)


def test_first_measurement_gets_a_low_k_cred_and_a_high_k_in(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    c = dict(context, count=0, age=NEVER_MS, sensors=0)
    for name, k_cred, k_in in _both(rules, table, **c):
        assert np.all(k_cred < 0.25), name
        assert np.all(k_in > 0.8), name


def test_better_quality_raises_both_gains(rules: fuzzy.RuleSet, context) -> None:  # type: ignore[no-untyped-def]
    qual = np.linspace(0, 1, 11)[None, :]
    k_cred, k_in = fuzzy.direct_gains(rules, qual, context["motion"], context["neigh"],
                                      context["count"], context["age"], context["sensors"])
    assert np.all(np.diff(k_cred, axis=1) >= -1e-9)
    assert np.all(np.diff(k_in, axis=1) >= -1e-9)
    # strictly where an inhomogeneous neighbourhood does not already hold k_cred down
    calm = context["neigh"][:, 0] < 0.6
    assert calm.sum() >= 10
    assert np.all(k_cred[calm, -1] > k_cred[calm, 0] + 0.05)
    # and on the table: the kinds ordered by their configured quality
    table = fuzzy.compile_gain_table(rules, (0.3, 0.5, 0.7, 0.95))
    kc, ki = table_gains(table, np.arange(4)[None, :], context["motion"], context["neigh"],
                         context["count"], context["age"], context["sensors"])
    assert np.all(np.diff(kc, axis=1) >= -1e-9) and np.all(np.diff(ki, axis=1) >= -1e-9)


def test_rest_raises_k_cred(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    c = dict(context, motion=np.linspace(0, 1, 11)[None, :])
    for name, k_cred, _ in _both(rules, table, **c):
        assert np.all(np.diff(k_cred, axis=1) <= 1e-9), name
        assert np.all(k_cred[:, 0] > k_cred[:, -1]), name


def test_only_an_inhomogeneous_neighbourhood_lowers_k_cred(rules, table, context) -> None:  # type: ignore[no-untyped-def]
    c = dict(context, neigh=np.linspace(0, 1, 11)[None, :])
    for name, k_cred, _ in _both(rules, table, **c):
        assert np.all(np.diff(k_cred, axis=1) <= 1e-9), name
        # a medium neighbourhood (paper: IF neighbourhood = medium THEN k_cred = high) keeps
        # k_cred where a homogeneous one has it; an inhomogeneous one lowers it
        assert np.allclose(k_cred[:, 4], k_cred[:, 0], atol=1e-9), name
        assert np.all(k_cred[:, 10] < k_cred[:, 0] - 0.02), name


# ---------------------------------------------------------------- in the grid: eq. 1-2


def iterate_cell(table: fuzzy.GainTable, kind: int, motion: float, gap_ms: float, steps: int,
                 neigh: float | None = None) -> list[float]:
    """Return cred after each of `steps` consistent hits (obs = 1) of one cell, by eq. 1-2.

    `gap_ms` separates the measurements. With ``neigh=None`` the cell lies in a flat floor
    that is observed alike: its four in-plane face neighbours hold the same occ and cred as the
    cell, the cells above and below never hold surface, so eq. 3 gives
    n = (4 |1 - occ cred| + 2) / 6 (1 for the first hit, about 0.4 for a well known floor).
    """
    occ, cred = 0.5, 0.0
    out = []
    for k in range(steps):
        n = (4 * abs(1 - occ * cred) + 2) / 6 if neigh is None else neigh
        k_cred, k_in = fuzzy.k_gains(table.kernel_args, kind, motion, n, k,
                                     NEVER_MS if k == 0 else gap_ms, 0 if k == 0 else 1)
        occ = (1 - k_in) * occ + k_in * 1.0
        cred = (1 - k_in) * cred + k_in * k_cred
        out.append(cred)
    return out


WALKING = 0.1 / Config().robot.max_speed_mps  # 0.1 m/s, a third of the maximum speed


@pytest.mark.parametrize("neigh", [None, 0.45])
def test_one_laser_reading_is_not_enough_a_few_are(table: fuzzy.GainTable,
                                                   neigh: float | None) -> None:
    cred = iterate_cell(table, fuzzy.SENSOR_LASER, WALKING, 500.0, 5, neigh)
    assert cred[0] < CRED_MIN
    assert cred[4] > CRED_MIN
    assert next(k for k, c in enumerate(cred) if c > CRED_MIN) + 1 >= 2


def test_foot_contact_at_rest_is_trusted_quickly(table: fuzzy.GainTable) -> None:
    # a standing foot reports at the force sensor's rate; its sole cell's neighbours stay unknown
    for neigh in (None, 1.0):
        foot = iterate_cell(table, fuzzy.SENSOR_FOOT, 0.0, 20.0, 5, neigh)
        laser = iterate_cell(table, fuzzy.SENSOR_LASER, WALKING, 20.0, 5, neigh)
        assert foot[0] < CRED_MIN < foot[1]
        assert all(f > la for f, la in zip(foot[1:], laser[1:], strict=True))


def test_many_observations_approach_high_credibility(table: fuzzy.GainTable) -> None:
    for neigh in (None, 0.45):
        cred = iterate_cell(table, fuzzy.SENSOR_LASER, WALKING, 500.0, 60, neigh)
        assert 0.8 <= cred[-1] <= 0.9
        assert np.all(np.diff(cred) > -1e-12)


def test_ir_builds_credibility_slower_than_the_laser(table: fuzzy.GainTable) -> None:
    ir = iterate_cell(table, fuzzy.SENSOR_IR, WALKING, 500.0, 30)
    laser = iterate_cell(table, fuzzy.SENSOR_LASER, WALKING, 500.0, 30)
    assert all(i <= la + 1e-12 for i, la in zip(ir, laser, strict=True))


# ---------------------------------------------------------------- user rules


def test_rules_that_are_not_separable_fall_back_to_a_2d_grid(rules: fuzzy.RuleSet) -> None:
    text = DEFAULT_RULES_PATH.read_text(encoding="utf-8") + (
        "IF motion IS rest AND neighbourhood IS homogeneous THEN k_cred IS very_high\n")
    mine = fuzzy.parse_rules(text, "mine.rules")
    assert fuzzy.separable_regions(mine, "k_cred", ("motion", "neighbourhood")) is None
    table = fuzzy.compile_gain_table(mine, QUALITIES)
    assert [s.separable for s in table.stages()] == [False, True]
    x = random_inputs(3000, seed=3)
    q = np.asarray(QUALITIES)[x["kind"]]
    ref_cred, _ = fuzzy.evaluate(mine, q, x["motion"], x["neigh"], x["count"], x["age"],
                                 x["sensors"])
    cred, _ = table_gains(table, **x)
    assert 0 < table.error_estimate[0] < 0.05
    assert np.abs(cred - ref_cred).max() < 4 * table.error_estimate[0]


# ---------------------------------------------------------------- k_gains_batch

@numba.njit
def _batch_gains(args, kind, motion, neigh, count, age, sensors):  # type: ignore[no-untyped-def]
    # The grid's way: one gains_prep per (kind, motion), then k_gains_batch per cell.
    n = len(neigh)
    k_cred = np.empty(n)
    k_in = np.empty(n)
    prep = fuzzy.gains_prep(args, kind, motion)
    for i in range(n):
        k_cred[i], k_in[i] = fuzzy.k_gains_batch(args, prep, kind, motion, neigh[i], count[i],
                                                 age[i], sensors[i])
    return k_cred, k_in


def _many_gains(args, kind, motion, neigh, count, age, sensors):  # type: ignore[no-untyped-def]
    # The grid's way since k_gains_many: the inputs in rows of a float64 array, gains back.
    io = np.zeros((len(neigh), 5))
    io[:, 0], io[:, 1], io[:, 2], io[:, 3] = neigh, count, age, sensors
    io[1::7] = io[0::7][:len(io[1::7])]  # runs of equal inputs: the memo's case
    flat = io.reshape(-1)
    want = [table_args_gains(args, kind, motion, *row[:4]) for row in io]
    kernel.k_gains_many(args, fuzzy.gains_prep(args, kind, motion), kind, motion, flat, 5, 0,
                        len(io))
    return io[:, 0].copy(), io[:, 1].copy(), np.array(want)


def table_args_gains(args, kind, motion, neigh, count, age, sensors):  # type: ignore[no-untyped-def]
    return fuzzy.k_gains(args, kind, motion, neigh, int(count), age, int(sensors))


def _batch_equals_k_gains(table: fuzzy.GainTable, seed: int) -> None:
    x = random_inputs(4000, seed)
    x["neigh"][:200] = np.repeat([0.0, 1.0, -0.5, 1.5], 50)  # the edges and beyond (clamped)
    x["count"][200:300] = 70_000
    for kind in range(fuzzy.N_SENSOR_KINDS):
        for motion in (0.0, 0.2, 0.37, 1.0, 1.5):
            n = len(x["neigh"])
            ref_c, ref_i = table_gains(table, np.full(n, kind), np.full(n, motion), x["neigh"],
                                       x["count"], x["age"], x["sensors"])
            got_c, got_i = _batch_gains(table.kernel_args, kind, motion, x["neigh"],
                                        x["count"].astype(np.int64), x["age"],
                                        x["sensors"].astype(np.int64))
            # bit for bit: the grid's update must not change by a single ulp
            assert got_c.tobytes() == ref_c.tobytes()
            assert got_i.tobytes() == ref_i.tobytes()
            if motion in (0.0, 0.37):
                m = 600
                many_c, many_i, want = _many_gains(table.kernel_args, kind, motion,
                                                   x["neigh"][:m], x["count"][:m],
                                                   x["age"][:m], x["sensors"][:m])
                assert many_c.tobytes() == want[:, 0].tobytes()
                assert many_i.tobytes() == want[:, 1].tobytes()


def test_k_gains_batch_returns_the_bits_of_k_gains(table: fuzzy.GainTable) -> None:
    _batch_equals_k_gains(table, seed=11)


def test_k_gains_batch_falls_back_on_a_table_that_is_not_separable() -> None:
    text = DEFAULT_RULES_PATH.read_text(encoding="utf-8") + (
        "IF motion IS rest AND neighbourhood IS homogeneous THEN k_cred IS very_high\n")
    table = fuzzy.compile_gain_table(fuzzy.parse_rules(text, "mine.rules"), QUALITIES)
    assert not table.stages()[0].separable
    _batch_equals_k_gains(table, seed=12)


def test_gains_prep_rejects_an_unknown_sensor_kind(table: fuzzy.GainTable) -> None:
    with pytest.raises(ValueError, match="sensor kind"):
        fuzzy.gains_prep(table.kernel_args, fuzzy.N_SENSOR_KINDS, 0.0)


def test_rules_leaving_an_output_empty_are_a_config_error() -> None:
    text = DEFAULT_RULES_PATH.read_text(encoding="utf-8")
    kept = [s for s in text.splitlines() if not (s.startswith("IF") and "THEN k_cred" in s)]
    kept.append("IF count IS many THEN k_cred IS high")
    mine = fuzzy.parse_rules("\n".join(kept), "gap.rules")
    line = next(i for i, s in enumerate(kept, 1) if s.startswith("OUTPUT k_cred"))
    with pytest.raises(ConfigError, match=rf"^gap\.rules:{line}: no rule gives 'k_cred' a "
                                          r"non-zero membership at"):
        fuzzy.compile_gain_table(mine, QUALITIES)
    with pytest.raises(ConfigError, match=rf"^gap\.rules:{line}: no rule gives 'k_cred'"):
        fuzzy.direct_gains(mine, 0.8, 0.3, 0.5, 1, 500.0, 1)


# ---------------------------------------------------------------- layering


@pytest.mark.parametrize("module", sorted(Path(fuzzy.__file__).parent.glob("*.py")),
                         ids=lambda p: p.name)
def test_fuzzy_modules_do_no_io(module: Path) -> None:
    tree = ast.parse(module.read_text(encoding="utf-8"))
    imported = {a.name.split(".")[0] for node in ast.walk(tree)
                if isinstance(node, ast.Import) for a in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert imported <= {"__future__", "hashlib", "json", "math", "re", "collections",
                        "dataclasses", "typing", "warnings", "numba", "numpy", "skfuzzy", "aigtool"}
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert not names & {"open", "print", "input"}
