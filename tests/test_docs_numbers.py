"""RESULTS.md's reproduction tables say what reports/summary.json says.

The tables are found by their header and keyed on the experiment names of summary.json
(`priors_reward`, ...), so they can be regenerated, reordered or shortened; every cell of a
known column is checked to the rounding it is printed with, and intervals and verdicts are
recomputed with rsprior_jax.stats (same resamples and seed as printed in RESULTS.md).
"""

import json
import math
import re
from pathlib import Path

import pytest

from rsprior_jax import stats
from rsprior_jax.drivers import claims as K

ROOT = Path(__file__).resolve().parents[1]
RESULTS_MD = ROOT / "RESULTS.md"
SUMMARY = ROOT / "reports" / "summary.json"
DOCS_REPS = stats.DEFAULT_REPS
"""Bootstrap resamples behind RESULTS.md's intervals (seed stats.DEFAULT_SEED), as in REPORT.md."""
NUMBER = re.compile(r"[-+]?\d[\d,]*\.?\d*(?:e[-+]?\d+)?")


def load_summary():
    return json.loads(SUMMARY.read_text())


def cells(line):
    """The cells of a Markdown table row (an escaped pipe, \\|, stays in its cell)."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def tables(text):
    """Markdown tables of `text` as (header cells, [row cells]) in order."""
    out, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and re.match(r"^\|\s*:?-{3}", lines[i + 1]):
            header = cells(lines[i])
            rows, i = [], i + 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(cells(lines[i]))
                i += 1
            out.append((header, rows))
        else:
            i += 1
    return out


def key_of(cell):
    m = re.search(r"`([a-z0-9_]+)`", cell)
    return m.group(1) if m else None


def numbers(cell):
    return [float(x.replace(",", "")) for x in NUMBER.findall(cell)]


def decimals(token):
    return len(token.split(".")[1]) if "." in token else 0


def assert_printed(cell, expected, what):
    """Each number of `cell` equals the matching expected value to its printed rounding."""
    tokens = NUMBER.findall(cell)
    assert len(tokens) == len(expected), f"{what}: cell {cell!r} holds {len(tokens)} numbers, expected {len(expected)}"
    for tok, want in zip(tokens, expected):
        got = float(tok.replace(",", ""))
        tol = 0.5 * 10 ** -decimals(tok) + 1e-9
        assert abs(got - want) <= tol, f"{what}: printed {tok}, source {want:.6g}"


# ---- the reproduction table -------------------------------------------------------------

def _mean_ci_cell(values, digits=2):
    s = stats.summarize_seeds(values, reps=DOCS_REPS, seed=stats.DEFAULT_SEED)
    return [s["mean"], *s["mean_ci"]]


COLUMNS = {
    # header: (expected numbers of the cell) from (summary, experiment)
    "success (last 100) mean [95% CI]": lambda s, e: _mean_ci_cell(K.per_seed(s, e, "last_success")),
    "crash (last 100) mean [95% CI]": lambda s, e: _mean_ci_cell(K.per_seed(s, e, "last_crash")),
    "success IQM": lambda s, e: [stats.summarize_seeds(K.per_seed(s, e, "last_success"), reps=DOCS_REPS)["iqm"]],
    "per-seed success": lambda s, e: K.per_seed(s, e, "last_success"),
    "per-seed crash": lambda s, e: K.per_seed(s, e, "last_crash"),
    "greedy success": lambda s, e: [s["results"][e]["eval_success_mean"]],
    "greedy crash": lambda s, e: [s["results"][e]["eval_crash_mean"]],
    "PCs per seed": lambda s, e: K.per_seed(s, e, "own_rollouts.n_components"),
    "PCs per seed (probe set)": lambda s, e: K.per_seed(s, e, "probe_set.n_components"),
    "train wall s": lambda s, e: [s["results"][e]["wall_s"]],
}


def reproduction_tables():
    """Tables headed 'experiment' whose rows name summary.json's experiments as `key`
    (tables of other sources, e.g. an earlier reproduction, name them in words)."""
    return [(h, rows) for h, rows in tables(RESULTS_MD.read_text())
            if h and h[0] == "experiment" and any(c in COLUMNS for c in h)
            and rows and all(key_of(r[0]) for r in rows)]


def test_results_md_has_a_reproduction_table_with_every_experiment():
    summary = load_summary()
    found = reproduction_tables()
    assert found, "RESULTS.md has no table headed 'experiment' with a known column"
    keys = {key_of(r[0]) for _, rows in found for r in rows}
    assert keys == set(summary["results"]), f"experiments in RESULTS.md {sorted(keys)} vs summary.json"


def test_reproduction_table_cells_equal_summary_json():
    summary = load_summary()
    checked = 0
    for header, rows in reproduction_tables():
        for row in rows:
            experiment = key_of(row[0])
            assert experiment in summary["results"], f"{experiment!r} is not in reports/summary.json"
            for col, cell in zip(header, row):
                if col in COLUMNS:
                    assert_printed(cell, COLUMNS[col](summary, experiment), f"{experiment} / {col}")
                    checked += 1
    assert checked >= 17 * 4


# ---- the claims table -------------------------------------------------------------------

QUANTITY = re.compile(r"`([\w.]+)\[(\w+)\](?: - ([\w.]+)\[(\w+)\])?`")
RULE = re.compile(r"(\\\|)?(mean|iqm|median|std)(?:\(a\) - \2\(b\))?(?:\\\|)? ([<>]) (-?[\d.]+)")


def claim_from_cells(summary, quantity_cell, rule_cell):
    """Recompute a claims-table row from its quantity and rule cells (`\\|...\\| < m`: an equality claim)."""
    q, r = QUANTITY.search(quantity_cell), RULE.search(rule_cell)
    assert q and r, f"unparsed claim cells {quantity_cell!r} / {rule_cell!r}"
    field_a, exp_a, field_b, exp_b = q.groups()
    within, statistic, sign, threshold = r.group(1), r.group(2), r.group(3), float(r.group(4))
    assert not within or sign == "<", rule_cell
    spec = dict(claim="", study="", a=(field_a, exp_a), b=None if field_b is None else (field_b, exp_b),
                statistic=statistic, threshold=threshold,
                side="within" if within else "above" if sign == ">" else "below")
    b = None if field_b is None else K.per_seed(summary, exp_b, field_b)
    return K.judge(spec, K.per_seed(summary, exp_a, field_a), b, reps=DOCS_REPS, seed=stats.DEFAULT_SEED)


def claims_tables():
    return [(h, rows) for h, rows in tables(RESULTS_MD.read_text()) if h and h[0] == "claim" and "verdict" in h]


def test_claims_table_values_and_verdicts_follow_from_summary_json():
    summary = load_summary()
    found = claims_tables()
    assert found, "RESULTS.md has no claims table (header 'claim' ... 'verdict')"
    checked = 0
    for header, rows in found:
        col = {name: i for i, name in enumerate(header)}
        for row in rows:
            want = claim_from_cells(summary, row[col["quantity"]], row[col["rule"]])
            what = row[col["claim"]]
            assert_printed(row[col["measured [95% CI]"]], [want["value"], *want["ci"]], what)
            pi = row[col["P(a beats b) [95% CI]"]]
            if want["prob_improvement"] is None:
                assert pi == "-", what
            else:
                assert_printed(pi, [want["prob_improvement"], *want["prob_improvement_ci"]], what)
            assert row[col["verdict"]].strip("* ") == want["verdict"], what
            checked += 1
    assert checked >= 8


# ---- the parsing itself -----------------------------------------------------------------

def test_the_checker_catches_a_wrong_figure():
    summary = load_summary()
    true_mean = summary["results"]["true_pose"]["last_success_mean"]
    assert_printed(f"{true_mean:.2f}", [true_mean], "ok")
    with pytest.raises(AssertionError, match="printed"):
        assert_printed(f"{true_mean + 0.01:.2f}", [true_mean], "off by 0.01")
    with pytest.raises(AssertionError, match="holds"):
        assert_printed("0.99 [0.98, 1.00]", [true_mean], "extra numbers")
    header, rows = tables("| experiment | x |\n| --- | ---: |\n| `a` | 1 |\n\ntext\n")[0]
    assert header == ["experiment", "x"] and key_of(rows[0][0]) == "a"
    assert math.isclose(numbers("1,234.5 and -0.25")[0], 1234.5)


def test_method_study_tables_in_results_md_are_the_generated_ones():
    """The reliability study's tables in RESULTS.md are, row for row, experiments/method_study_report.py's."""
    text = RESULTS_MD.read_text()
    for name in ("report_table.md", "select_table.md"):
        path = ROOT / "results" / "method_study" / name
        assert path.is_file(), path
        for row in path.read_text().strip().splitlines():
            assert row in text, f"{name}: {row[:80]}"


def test_reproduction_tables_in_results_md_are_the_printed_ones():
    """RESULTS.md's reproduction and claims tables are, row for row, experiments/results_tables.py's."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("results_tables", ROOT / "experiments" / "results_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    summary, text = load_summary(), RESULTS_MD.read_text()
    for table in (module.experiment_table(summary), module.claims_table(summary)):
        for row in (r for r in table.splitlines() if r.startswith("| ")):
            assert row in text, row[:80]
