"""Aggregates over seeds, intervals, probability of improvement and the verdict rule, on
hand-made per-seed values."""

import math

import numpy as np
import pytest

from rsprior_jax import stats, stats_text

REPS = 400  # enough for the properties tested; keeps the file to a few seconds
EIGHT = [0.9, 0.1, 0.5, 0.3, 0.7, 0.2, 0.8, 0.4]


def test_iqm_is_the_mean_of_the_middle_half():
    s = stats.summarize_seeds(EIGHT, reps=REPS)
    # sorted: 0.1 0.2 | 0.3 0.4 0.5 0.7 | 0.8 0.9 -> IQM = (0.3 + 0.4 + 0.5 + 0.7) / 4
    assert s["iqm"] == pytest.approx(0.475)
    assert s["mean"] == pytest.approx(3.9 / 8)
    assert s["n"] == 8 and s["n_nan"] == 0
    assert s["per_seed"] == EIGHT
    assert not s["single_seed"] and not s["few_seeds"]


def test_the_iqm_and_its_intervals_are_rliables_bit_for_bit():
    """``stats`` calls scipy's trim_mean inside its argument wrapper: the same values as rliable's aggregate_iqm, and
    the same intervals as rliable's bootstrap of its own aggregates under the same seed."""
    import rliable.library
    import rliable.metrics

    gen = np.random.default_rng(0)
    for n in range(1, 21):
        for tasks in (1, 3):
            for x in (gen.random((n, tasks)), gen.integers(0, 4, (n, tasks)) / 4.0):  # ties too
                assert stats._rly.iqm(x) == rliable.metrics.aggregate_iqm(x)
    for values in (EIGHT, [0.3, 0.9, 0.1, 0.6, 0.6], gen.random(10), gen.random((7, 2))):
        stats._CI_MEMO.clear()
        got = stats.summarize_seeds(values, reps=REPS, seed=3)
        runs = np.asarray(values, float).reshape(len(values), -1)
        m = rliable.metrics
        with stats._numpy_seed(3):
            _, cis = rliable.library.get_interval_estimates(
                {"x": runs}, lambda s: np.array([m.aggregate_mean(s), m.aggregate_iqm(s)]), reps=REPS,
                confidence_interval_size=stats.CONFIDENCE)
        assert got["iqm"] == m.aggregate_iqm(runs)
        assert (got["mean_ci"], got["iqm_ci"]) == (tuple(cis["x"][:, 0]), tuple(cis["x"][:, 1]))


def test_a_repeated_resample_is_computed_once_and_the_intervals_stay_rliables():
    """Three seeds: 27 orderings of a resample for REPS draws. Each distinct one is computed once; the intervals of
    a summary and of a comparison are those of rliable's own bootstrap bit for bit."""
    import rliable.library
    import rliable.metrics as m

    a, b = [0.31, 0.9, 0.12], [0.2, 0.45, 0.5]
    calls = []

    def both(s):
        calls.append(1)
        return np.array([m.aggregate_mean(s), m.aggregate_iqm(s)])

    once = stats._once_per_resample(both)
    with stats._numpy_seed(3):
        _, cis = rliable.library.get_interval_estimates({"x": np.reshape(a, (3, 1))}, once, reps=REPS,
                                                        confidence_interval_size=stats.CONFIDENCE)
    assert len(calls) <= 27 + 1  # the distinct resamples, and the point estimate
    with stats._numpy_seed(3):
        _, want = rliable.library.get_interval_estimates({"x": np.reshape(a, (3, 1))}, both, reps=REPS,
                                                         confidence_interval_size=stats.CONFIDENCE)
    np.testing.assert_array_equal(cis["x"], want["x"])

    stats._CI_MEMO.clear()
    got = stats.summarize_seeds(a, reps=REPS, seed=3)
    assert (got["mean_ci"], got["iqm_ci"]) == (tuple(want["x"][:, 0]), tuple(want["x"][:, 1]))
    got = stats.compare(a, b, statistic="iqm", reps=REPS, seed=3)
    xa, xb = np.reshape(a, (3, 1)), np.reshape(b, (3, 1))
    three = lambda x, y: np.array([m.probability_of_improvement(x, y), m.aggregate_mean(x) - m.aggregate_mean(y),
                                   m.aggregate_iqm(x) - m.aggregate_iqm(y)])
    with stats._numpy_seed(3):
        _, want = rliable.library.get_interval_estimates({"x": [xa, xb]}, three, reps=REPS,
                                                         confidence_interval_size=stats.CONFIDENCE)
    assert (got["ci"], got["mean_diff_ci"], got["diff_ci"]) == tuple(tuple(want["x"][:, i]) for i in range(3))


def test_intervals_contain_the_point_estimates_and_lie_within_the_data():
    s = stats.summarize_seeds(EIGHT, reps=REPS)
    for key in ("mean", "iqm"):
        lo, hi = s[f"{key}_ci"]
        assert min(EIGHT) <= lo < s[key] < hi <= max(EIGHT)


def test_intervals_are_deterministic_for_a_seed_and_leave_numpy_alone():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    values = np.random.RandomState(1).rand(8)  # irregular, so two seeds' ends differ
    a = stats.summarize_seeds(values, reps=REPS, seed=7)
    b = stats.summarize_seeds(values, reps=REPS, seed=7)
    c = stats.summarize_seeds(values, reps=REPS, seed=8)
    assert a == b
    assert (a["mean_ci"], a["iqm_ci"]) != (c["mean_ci"], c["iqm_ci"])
    np.testing.assert_array_equal(np.random.get_state()[1], before)


def test_a_repeated_request_returns_what_a_fresh_bootstrap_gives():
    values, other = [0.3, 0.9, 0.1, 0.6, 0.6], [0.2, 0.4, 0.5]
    stats._CI_MEMO.clear()
    fresh = [stats.summarize_seeds(values, reps=REPS), stats.statistic_interval(values, "median", reps=REPS),
             stats.compare(values, other, statistic="iqm", reps=REPS)]
    assert len(stats._CI_MEMO) == 3
    fresh[0]["mean_ci"] = (9.0, 9.0)  # a caller's change to a result stays its own
    again = [stats.summarize_seeds(values, reps=REPS), stats.statistic_interval(values, "median", reps=REPS),
             stats.compare(values, other, statistic="iqm", reps=REPS)]
    assert len(stats._CI_MEMO) == 3  # answered from the memo
    stats._CI_MEMO.clear()
    want = [stats.summarize_seeds(values, reps=REPS), stats.statistic_interval(values, "median", reps=REPS),
            stats.compare(values, other, statistic="iqm", reps=REPS)]
    assert again == want and again[0]["mean_ci"] != (9.0, 9.0)
    # what, reps, seed and the direction of a comparison are part of the key
    assert stats.statistic_interval(values, "iqm", reps=REPS)["ci"] == want[0]["iqm_ci"]
    assert stats.summarize_seeds(values, reps=REPS, seed=1)["mean_ci"] != want[0]["mean_ci"]
    flipped = stats.compare(values, other, statistic="iqm", higher_is_better=False, reps=REPS)
    assert flipped["ci"] != want[2]["ci"] and flipped["diff_ci"] == want[2]["diff_ci"]


def test_one_seed_gives_the_value_as_its_interval_and_says_so():
    s = stats.summarize_seeds([0.42], reps=REPS)
    assert s["mean"] == s["iqm"] == 0.42
    assert s["mean_ci"] == s["iqm_ci"] == (0.42, 0.42)
    assert s["single_seed"] and s["n"] == 1
    assert "one seed" in stats_text.summary_cells(s)["n"]


def test_nan_runs_are_left_out_and_counted():
    s = stats.summarize_seeds([float("nan"), 0.2, 0.4, 0.6], reps=REPS)
    assert s["n"] == 3 and s["n_nan"] == 1 and s["few_seeds"]
    assert s["mean"] == pytest.approx(0.4)
    assert math.isnan(s["per_seed"][0])
    lo, hi = s["mean_ci"]
    assert 0.2 <= lo < 0.4 < hi <= 0.6
    empty = stats.summarize_seeds([float("nan")] * 3, reps=REPS)
    assert empty["n"] == 0 and empty["n_nan"] == 3 and math.isnan(empty["mean"])


def test_runs_by_tasks_pool_every_value():
    values = np.array([[0.1, 0.3], [0.5, 0.7], [0.9, 1.1], [float("nan"), 0.0]])
    s = stats.summarize_seeds(values, reps=REPS)
    assert s["n"] == 3 and s["n_nan"] == 1
    assert s["mean"] == pytest.approx(0.6)
    assert s["per_seed"][:3] == pytest.approx([0.2, 0.6, 1.0])


def test_probability_of_improvement_of_separated_and_identical_arms():
    high, low = [0.9, 0.95, 1.0, 0.92], [0.1, 0.2, 0.3]
    c = stats.compare(high, low, reps=REPS)
    assert c["prob_improvement"] == 1.0 and c["ci"] == (1.0, 1.0)
    assert c["mean_diff"] == pytest.approx(np.mean(high) - 0.2)
    lo, hi = c["mean_diff_ci"]
    assert lo < c["mean_diff"] < hi and lo > 0
    assert stats.compare(low, high, reps=REPS)["prob_improvement"] == 0.0
    same = stats.compare(low, low, reps=REPS)
    assert same["prob_improvement"] == 0.5 and same["mean_diff"] == 0.0
    assert same["ci"][0] < 0.5 < same["ci"][1]


def test_lower_is_better_flips_the_probability_not_the_difference():
    crash_a, crash_b = [0.05, 0.1, 0.08], [0.5, 0.6, 0.4]
    c = stats.compare(crash_a, crash_b, higher_is_better=False, reps=REPS)
    assert c["prob_improvement"] == 1.0
    assert c["mean_diff"] < 0  # a signed difference in crash ratio


def test_ties_count_one_half():
    # a beats b in 1 of 4 pairs, ties in 2: (1 + 2 * 0.5) / 4
    assert stats.compare([1.0, 0.0], [0.0, 1.0], reps=REPS)["prob_improvement"] == pytest.approx(0.5)
    assert stats.compare([1.0, 1.0], [1.0, 0.0], reps=REPS)["prob_improvement"] == pytest.approx(0.75)


@pytest.mark.parametrize("interval, side, expected", [
    ((0.82, 0.95), "above", "confirmed"),     # wholly above 0.8, claimed above
    ((0.55, 0.75), "above", "refuted"),       # wholly below 0.8, claimed above
    ((0.70, 0.90), "above", "inconclusive"),  # spans 0.8
    ((0.55, 0.75), "below", "confirmed"),
    ((0.82, 0.95), "below", "refuted"),
    ((0.80, 0.95), "above", "inconclusive"),  # touching the threshold is not clearing it
    ((float("nan"), float("nan")), "above", "inconclusive"),
])
def test_verdict_rule(interval, side, expected):
    assert stats.verdict(interval, 0.8, side) == expected


def test_verdict_rejects_a_bad_side_or_interval():
    with pytest.raises(ValueError, match="claimed_side"):
        stats.verdict((0.1, 0.2), 0.0, "greater")
    with pytest.raises(ValueError, match="lo <= hi"):
        stats.verdict((0.3, 0.2), 0.0, "above")


def test_claim_rows_one_arm_two_arms_and_one_seed():
    one = stats.claim_row("the true pose reaches 0.8", "success", [0.98, 1.0, 0.99, 0.97],
                          threshold=0.8, claimed_side="above", reps=REPS)
    assert one["verdict"] == "confirmed" and one["prob_improvement"] is None
    assert one["measured"] == stats_text.fmt_interval(one["value"], one["ci"])
    two = stats.claim_row("new priors beat the original ones", "success difference",
                          [0.17, 0.91, 0.50], [0.47, 0.91, 0.04], threshold=0.0, reps=REPS)
    assert two["verdict"] == "inconclusive"
    assert two["value"] == pytest.approx(np.mean([0.17, 0.91, 0.50]) - np.mean([0.47, 0.91, 0.04]))
    assert 0.0 <= two["prob_improvement_ci"][0] <= two["prob_improvement"] <= two["prob_improvement_ci"][1]
    worse = stats.claim_row("crash lower", "crash difference", [0.5, 0.6, 0.7], [0.0, 0.05, 0.1],
                            threshold=0.0, claimed_side="below", higher_is_better=False, reps=REPS)
    assert worse["verdict"] == "refuted" and worse["prob_improvement"] == 0.0
    pi = stats.claim_row("a beats b", "P(a beats b)", [0.9, 0.95, 1.0], [0.1, 0.2, 0.3],
                         threshold=0.5, test="prob_improvement", reps=REPS)
    assert pi["verdict"] == "confirmed" and pi["value"] == 1.0
    single = stats.claim_row("one seed", "success", [0.99], threshold=0.8, reps=REPS)
    assert single["verdict"] == "inconclusive"
    table = stats_text.claims_table_markdown([one, two])
    assert table.count("\n") == 4 and "**confirmed**" in table and "**inconclusive**" in table


def test_curve_band_brackets_the_mean_per_window():
    rng = np.random.RandomState(0)
    curves = rng.rand(6, 25)
    mean, lo, hi = stats.curve_band(curves, window=10, reps=REPS)
    assert mean.shape == lo.shape == hi.shape == (3,)
    np.testing.assert_allclose(mean[0], curves[:, :10].mean())
    np.testing.assert_allclose(mean[2], curves[:, 20:].mean())  # the short last window
    assert np.all(lo <= mean) and np.all(mean <= hi) and np.all(lo < hi)
    np.testing.assert_allclose(stats.window_centers(25, 10), [4.5, 14.5, 22.0])
    flat, flo, fhi = stats.curve_band(np.full((4, 20), 0.3), window=5, reps=REPS)
    np.testing.assert_allclose([flat, flo, fhi], 0.3)
    one, olo, ohi = stats.curve_band(curves[:1], window=10, reps=REPS)
    np.testing.assert_array_equal(one, olo)


def test_formatting_is_one_shape_everywhere():
    assert stats_text.fmt_interval(0.8, (0.71, 0.876)) == "0.80 [0.71, 0.88]"
    assert stats_text.fmt_interval(0.8) == "0.80"
    assert stats_text.fmt_interval(float("nan"), (0.1, 0.2)) == "n/a"
    assert stats_text.fmt_interval(0.5, (float("nan"), float("nan"))) == "0.50 [n/a]"
    s = stats.summarize_seeds([0.17, 0.91, 0.50], reps=REPS)
    cells = stats_text.summary_cells(s)
    assert cells["per_seed"] == "0.17, 0.91, 0.50"
    assert cells["mean"].startswith("0.53 [")
    fields = stats_text.summary_csv_fields(s, "success")
    assert fields["success_mean"] == s["mean"] and fields["success_n"] == 3
    assert [float(v) for v in fields["success_per_seed"].split(";")] == [0.17, 0.91, 0.50]


def test_performance_profile_fractions():
    prof = stats.performance_profile({"a": [0.1, 0.5, 0.9], "b": [0.3]}, [0.0, 0.4, 0.8], reps=REPS)
    np.testing.assert_allclose(prof["a"]["profile"], [1.0, 2 / 3, 1 / 3])
    assert np.all(prof["a"]["lo"] <= prof["a"]["profile"]) and np.all(prof["a"]["profile"] <= prof["a"]["hi"])
    np.testing.assert_allclose(prof["b"]["profile"], [1.0, 0.0, 0.0])


def test_bad_shapes_and_names_are_refused():
    with pytest.raises(ValueError, match="statistic"):
        stats.statistic_interval([0.1, 0.2], "mode")
    with pytest.raises(ValueError, match="same tasks"):
        stats.compare(np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="runs, episodes"):
        stats.curve_band([0.1, 0.2], window=1)
