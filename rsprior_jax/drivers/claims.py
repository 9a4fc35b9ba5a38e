"""The reproduction's claims table: ``experiments.CLAIMS`` judged on the per-seed values of ``summary.json``.

Each claim's measured quantity, 95% interval, probability of improvement (two arms) and
verdict come from ``stats.claim_row`` (rliable's stratified bootstrap over seeds, the rule of
``stats.verdict``); an equality claim ("within") is the pair of one-sided claims of ``NOTES_MD``.
A claim whose runs (or analysis) are not in the summary is listed as not tested, never guessed.
The same code judges the tiny CPU preset (few seeds and episodes: mostly "inconclusive") and
the GPU default.
"""

from __future__ import annotations

import math

import numpy as np

from rsprior_jax import stats, stats_text
from rsprior_jax.drivers import experiments as X

SOURCES = ("own_rollouts", "probe_set")

NOTES_MD = """\
An equality claim (`|a - b| < m`) is the pair of one-sided claims `a - b > -m` and `a - b < m`
on the same interval: **confirmed** when the whole interval lies inside (-m, m), **refuted**
when it lies wholly beyond -m or m, **inconclusive** otherwise. A paired row (two fields of
the same runs, e.g. lights off and on from the same starts) bootstraps the per-seed
differences. In P(a beats b) a seed of arm a beats one of arm b with a higher value (a lower
one for crash ratios); ties count one half. "own rollouts": the analysis of each seed's greedy
rollouts; "probe set": the same seed's states of the arena's fixed random-exploration set.
The claims, their quantities, sides and thresholds are fixed in code
(`rsprior_jax.drivers.experiments.CLAIMS`) before the numbers they judge.
"""


def per_seed(summary: dict, experiment: str, field: str) -> list[float]:
    """Per-seed values of `field` for `experiment` in a reproduction summary (its alias resolved).

    field: a key of ``results[run]`` (last_success, last_crash, return_auc, eval_success, ...),
    ``own_rollouts.X`` / ``probe_set.X`` (``analyses[run][source][X]["per_seed"]``),
    ``n_components`` / ``gtc_mean`` / ``knn_mse`` (own rollouts, ``analyses[run]["per_seed"]``)
    or ``robustness.X``. Missing (None) values are NaN. KeyError when the summary lacks it.
    """
    name = summary.get("alias", {}).get(experiment, experiment)
    head, _, rest = field.partition(".")
    if head == "robustness":
        values = summary["analyses"][name]["robustness"][rest]
    elif head in SOURCES:
        values = summary["analyses"][name][head][rest]["per_seed"]
    elif field in ("n_components", "gtc_mean", "knn_mse"):
        values = summary["analyses"][name]["per_seed"][field]["per_seed"]
    else:
        values = summary["results"][name][field]
    return [math.nan if v is None else float(v) for v in values]


def _budget(summary, experiment):
    episodes = summary["results"].get(summary.get("alias", {}).get(experiment, experiment), {}).get("episodes")
    return max(episodes) if episodes else "the budget of"


def judge(spec: dict, a, b=None, episodes="", reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED) -> dict:
    """One claims-table row of `spec` (an ``experiments.CLAIMS`` entry) from per-seed values a (and b).

    Returns ``stats.claim_row``'s dict plus study, paired, fields (the spec's arms); for an
    equality claim threshold is the margin m and claimed_side "within".
    """
    (field_a, exp_a), arm_b = spec["a"], spec.get("b")
    a = np.asarray(a, np.float64)
    b = None if b is None else np.asarray(b, np.float64)
    paired = arm_b is not None and arm_b[1] == exp_a
    if paired:
        a, b = a - b, None
    quantity = f"`{field_a}[{exp_a}]" + ("" if arm_b is None else f" - {arm_b[0]}[{arm_b[1]}]") + "`"
    side, threshold, statistic = spec["side"], float(spec["threshold"]), spec.get("statistic", "mean")
    within = side == "within"
    if side not in (*stats.SIDES, "within"):
        raise ValueError(f"claim {spec['claim']!r}: side must be 'above', 'below' or 'within'; got {side!r}.")
    row = stats.claim_row(spec["claim"].format(episodes=episodes), quantity, a, b,
                          threshold=-threshold if within else threshold, claimed_side="above" if within else side,
                          statistic=statistic, higher_is_better="crash" not in field_a, reps=reps, seed=seed)
    if within:
        enough = row["n_a"] >= 2 and (row["n_b"] is None or row["n_b"] >= 2)
        low = row["verdict"]
        high = stats.verdict(row["ci"], threshold, "below") if enough else "inconclusive"
        word = "confirmed" if low == high == "confirmed" else "refuted" if "refuted" in (low, high) else "inconclusive"
        what = statistic if b is None else f"{statistic}(a) - {statistic}(b)"
        row.update(threshold=threshold, claimed_side="within", verdict=word,
                   rule=f"|{what}| < {threshold:g}, 95% interval")
    row.update(study=spec["study"], paired=paired, fields=[list(spec["a"]), None if arm_b is None else list(arm_b)])
    return row


def _same_row(old: dict, spec: dict, a, b) -> bool:
    """Is `old` (a row of an earlier report) this claim on these per-seed values?"""
    same = lambda x, y: (x is None) == (y is None) and (x is None or np.array_equal(
        np.asarray(x, float), np.asarray(y, float), equal_nan=True))
    return (old.get("fields") == [list(spec["a"]), list(spec["b"]) if spec.get("b") else None]
            and old.get("study") == spec["study"] and old.get("statistic") == spec.get("statistic", "mean")
            and old.get("claimed_side") == spec["side"] and old.get("threshold") == float(spec["threshold"])
            and same(old.get("raw_a"), a) and same(old.get("raw_b"), b))


def evaluate(summary: dict, claims=X.CLAIMS, reps: int = stats.DEFAULT_REPS, seed: int = stats.DEFAULT_SEED,
             previous=()) -> tuple[list[dict], list[dict]]:
    """-> (rows of the claims whose values the summary holds, the specs of those it does not).

    A row of `previous` (an earlier report's) for the same claim and per-seed values is reused
    (the bootstrap is deterministic, so it would come out the same)."""
    rows, untested = [], []
    for spec in claims:
        try:
            a = per_seed(summary, spec["a"][1], spec["a"][0])
            b = per_seed(summary, spec["b"][1], spec["b"][0]) if spec.get("b") else None
        except KeyError:
            untested.append(spec)
            continue
        episodes = _budget(summary, spec["a"][1])
        old = next((r for r in previous if _same_row(r, spec, a, b)
                    and r.get("claim") == spec["claim"].format(episodes=episodes)), None)
        row = old if old is not None and old.get("reps") == reps and old.get("seed") == seed else \
            judge(spec, a, b, episodes=episodes, reps=reps, seed=seed)
        rows.append({**row, "raw_a": a, "raw_b": b, "reps": reps, "seed": seed})
    return rows, untested


def markdown(rows: list[dict], untested: list[dict]) -> str:
    """The rule (``stats.VERDICT_RULE_MD`` and ``NOTES_MD``), the table and the claims not tested."""
    shown = [dict(r, n_a=f"{r['n_a']} (paired)" if r["paired"] else r["n_a"], rule=r["rule"].replace("|", "\\|"))
             for r in rows]
    text = stats.VERDICT_RULE_MD + "\n" + NOTES_MD + "\n"
    text += stats_text.claims_table_markdown(shown) if rows else "No claim's runs are in this report.\n"
    if untested:
        text += ("\nNot tested here (their runs or analyses are not in this report): "
                 + "; ".join(f"{s['claim'].format(episodes='N')} ({s['study']})" for s in untested) + ".\n")
    counts = {w: sum(r["verdict"] == w for r in rows) for w in stats.VERDICTS}
    text += "\n" + ", ".join(f"{n} {w}" for w, n in counts.items()) + f" of {len(rows)} claims tested.\n"
    return text
