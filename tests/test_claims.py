"""The reproduction's claims table and aggregates on made-up summaries: each verdict of the rule,
equality and paired rows, claims whose runs are missing, the catalogue of claims itself, and
aggregates equal to stats.summarize_seeds of the per-seed values."""

import math

import numpy as np
import pytest

from rsprior_jax import stats
from rsprior_jax.drivers import claims as K
from rsprior_jax.drivers import experiments as X
from rsprior_jax.drivers import reproduce_report as RR

REPS = 300  # small: these tests are about the rule, not the interval's precision


def _summary():
    """Three arms of 6 seeds: high (~0.9), low (~0.1), and one that overlaps both (spread 0.1-0.9)."""
    high, low, wide = [0.88, 0.9, 0.92, 0.91, 0.89, 0.9], [0.1, 0.12, 0.08, 0.11, 0.09, 0.1], \
        [0.1, 0.9, 0.5, 0.2, 0.8, 0.5]
    results = {name: {"last_success": v, "last_crash": [1 - x for x in v], "episodes": [40] * 6}
               for name, v in (("high", high), ("low", low), ("wide", wide))}
    analyses = {"high": {"robustness": {"success": [0.9] * 6, "lights_on_success": [0.95, 0.9, 1.0, 0.9, 0.95, 0.9],
                                        "crash_while_dark": [0.0, 0.01, None, 0.02, 0.0, 0.01]},
                         "probe_set": {"n_components": {"per_seed": [3, 3, 3, 3, 3, 3]}}},
                "low": {"probe_set": {"n_components": {"per_seed": [3, 3, 3, 4, 3, 3]}}},
                "wide": {"probe_set": {"n_components": {"per_seed": [5, 6, 5, 6, 5, 6]}}}}
    return {"results": results, "analyses": analyses, "alias": {"same_as_high": "high"}}


def _spec(claim, a, b=None, side="above", threshold=0.0, **kw):
    return dict(claim=claim, study="made_up", a=a, b=b, side=side, threshold=threshold, **kw)


def test_three_made_up_claims_get_the_three_verdicts():
    specs = [_spec("high beats low within {episodes} episodes", ("last_success", "high"), ("last_success", "low")),
             _spec("low beats high", ("last_success", "low"), ("last_success", "high")),
             _spec("wide beats high's alias by 0.4", ("last_success", "wide"), ("last_success", "same_as_high"),
                   threshold=-0.4)]
    rows, untested = K.evaluate(_summary(), specs, reps=REPS)
    assert [r["verdict"] for r in rows] == ["confirmed", "refuted", "inconclusive"] and untested == []
    first = rows[0]
    assert first["claim"] == "high beats low within 40 episodes"
    assert first["value"] == pytest.approx(np.mean(_summary()["results"]["high"]["last_success"]) - 0.1)
    assert first["ci"][0] <= first["value"] <= first["ci"][1]
    assert first["prob_improvement"] == 1.0 and rows[1]["prob_improvement"] == 0.0
    # The row is stats.claim_row's for the same arms.
    s = _summary()["results"]
    want = stats.claim_row("", "", s["wide"]["last_success"], s["high"]["last_success"], threshold=-0.4, reps=REPS)
    assert rows[2]["ci"] == pytest.approx(want["ci"]) and rows[2]["verdict"] == want["verdict"]
    # Crash ratios: lower beats higher in P(a beats b).
    (crash,), _ = K.evaluate(_summary(), [_spec("high crashes less", ("last_crash", "high"), ("last_crash", "low"),
                                                side="below")], reps=REPS)
    assert crash["verdict"] == "confirmed" and crash["prob_improvement"] == 1.0


def test_equality_paired_and_missing_claims():
    specs = [_spec("as many components in low as in high", ("probe_set.n_components", "low"),
                   ("probe_set.n_components", "high"), side="within", threshold=1.0),
             _spec("as many components in wide as in high", ("probe_set.n_components", "wide"),
                   ("probe_set.n_components", "high"), side="within", threshold=0.5),
             _spec("as many in wide as in low, within 5", ("probe_set.n_components", "wide"),
                   ("probe_set.n_components", "low"), side="within", threshold=5.0),
             _spec("the dark costs little", ("robustness.success", "high"), ("robustness.lights_on_success", "high"),
                   threshold=-0.1),
             _spec("no crash while blind", ("robustness.crash_while_dark", "high"), side="below", threshold=0.05),
             _spec("a run that was not made", ("last_success", "nowhere"), ("last_success", "high"))]
    rows, untested = K.evaluate(_summary(), specs, reps=REPS)
    assert [r["verdict"] for r in rows] == ["confirmed", "refuted", "confirmed", "confirmed", "confirmed"]
    assert rows[0]["claimed_side"] == "within" and rows[0]["rule"].startswith("|mean(a) - mean(b)| < 1")
    paired = rows[3]
    assert paired["paired"] and paired["n_b"] is None and paired["prob_improvement"] is None
    assert paired["value"] == pytest.approx(np.mean([-0.05, 0, -0.1, 0, -0.05, 0]))
    assert rows[4]["n_a"] == 5  # the None (NaN) seed is left out
    assert [s["claim"] for s in untested] == ["a run that was not made"]
    text = K.markdown(rows, untested)
    assert text.startswith(stats.VERDICT_RULE_MD) and K.NOTES_MD in text
    assert "| claim | quantity | measured [95% CI]" in text and "6 (paired)" in text and "\\|mean(a)" in text
    assert "Not tested here" in text and "a run that was not made (made_up)" in text
    assert "4 confirmed, 1 refuted, 0 inconclusive of 5 claims tested" in text


def test_a_row_of_an_earlier_report_is_reused_only_for_the_same_values():
    spec = _spec("high beats low", ("last_success", "high"), ("last_success", "low"))
    (row,), _ = K.evaluate(_summary(), [spec], reps=REPS)
    marked = {**row, "measured": "from before"}
    (again,), _ = K.evaluate(_summary(), [spec], reps=REPS, previous=[marked])
    assert again["measured"] == "from before"
    changed = _summary()
    changed["results"]["low"]["last_success"][0] = 0.5
    (fresh,), _ = K.evaluate(changed, [spec], reps=REPS, previous=[marked])
    assert fresh["measured"] != "from before"


def test_the_catalogue_of_claims_names_real_experiments_of_its_study():
    assert len(X.CLAIMS) >= 14
    for spec in X.CLAIMS:
        assert spec["study"] in X.STUDIES and spec["side"] in ("above", "below", "within"), spec
        for arm in (spec["a"], spec.get("b")):
            if arm is not None:
                field, experiment = arm
                assert experiment in X.STUDIES[spec["study"]], spec
                assert field.split(".")[0] in (*K.SOURCES, "robustness") or "." not in field, spec
        assert math.isfinite(spec["threshold"]) and "{" not in spec["claim"].format(episodes=1200)


def test_aggregates_equal_summarize_seeds_of_the_per_seed_values():
    s = _summary()
    results = {k: {**v, "eval_success": [0.5, float("nan"), 1.0, 0.0, 0.5, 0.5]} for k, v in s["results"].items()}
    agg = RR.aggregates(results, s["analyses"])
    for name in results:
        for field in ("last_success", "last_crash", "eval_success"):
            want = stats.summarize_seeds(results[name][field])
            got = agg[name][field]
            assert got["mean"] == pytest.approx(want["mean"]) and got["iqm"] == pytest.approx(want["iqm"])
            assert got["mean_ci"] == pytest.approx(list(want["mean_ci"])) and got["n"] == want["n"]
        assert agg[name]["probe_set.n_components"]["per_seed"] == \
            s["analyses"][name]["probe_set"]["n_components"]["per_seed"]
    assert agg["high"]["eval_success"]["n_nan"] == 1
    # An earlier entry with the same per-seed values is reused; one with other values is not.
    prev = {"high": {"last_success": {**agg["high"]["last_success"], "mean": -1.0},
                     "last_crash": {**agg["high"]["last_crash"], "per_seed": [0.0] * 6, "mean": -1.0}}}
    again = RR.aggregates(results, s["analyses"], prev)
    assert again["high"]["last_success"]["mean"] == -1.0 and again["high"]["last_crash"]["mean"] != -1.0
    record = RR.seeds_record(results, 7)
    assert record["base_seed"] == 7 and record["per_experiment"]["low"] == list(range(6))
