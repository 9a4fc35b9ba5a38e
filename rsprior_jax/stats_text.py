"""Aggregates over seeds as text: a value with its interval, per-seed values, Markdown cells and CSV columns of a
``stats.summarize_seeds`` result, and the claims table of ``stats.claim_row`` results. Pure string formatting; the
numbers come from ``rsprior_jax.stats``."""

from __future__ import annotations

import math
from typing import Sequence


def fmt_interval(value: float, interval: Sequence[float] | None = None, digits: int = 2) -> str:
    """'0.80 [0.71, 0.88]' (or '0.80' without an interval; 'n/a' for NaN)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    text = f"{value:.{digits}f}"
    if interval is None:
        return text
    lo, hi = interval
    if math.isnan(lo) or math.isnan(hi):
        return f"{text} [n/a]"
    return f"{text} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fmt_per_seed(per_seed: Sequence[float], digits: int = 2) -> str:
    """'0.17, 0.91, 0.50' (NaN as 'nan')."""
    return ", ".join("nan" if math.isnan(v) else f"{v:.{digits}f}" for v in per_seed)


def summary_cells(summary: dict, digits: int = 2) -> dict:
    """Markdown cells of a `summarize_seeds` result: mean, iqm (each with its interval),
    per_seed, n (with '+k NaN' and a flag for a single seed)."""
    n = f"{summary['n']}" + (f" (+{summary['n_nan']} NaN)" if summary["n_nan"] else "")
    if summary["single_seed"]:
        n += " (one seed: no interval)"
    return dict(mean=fmt_interval(summary["mean"], summary["mean_ci"], digits),
                iqm=fmt_interval(summary["iqm"], summary["iqm_ci"], digits),
                per_seed=fmt_per_seed(summary["per_seed"], digits), n=n)


def summary_csv_fields(summary: dict, prefix: str) -> dict:
    """Flat CSV columns of a `summarize_seeds` result: {prefix}_mean, _mean_lo, _mean_hi,
    _iqm, _iqm_lo, _iqm_hi, _n, _n_nan, _per_seed (values joined by ';')."""
    return {
        f"{prefix}_mean": summary["mean"], f"{prefix}_mean_lo": summary["mean_ci"][0],
        f"{prefix}_mean_hi": summary["mean_ci"][1], f"{prefix}_iqm": summary["iqm"],
        f"{prefix}_iqm_lo": summary["iqm_ci"][0], f"{prefix}_iqm_hi": summary["iqm_ci"][1],
        f"{prefix}_n": summary["n"], f"{prefix}_n_nan": summary["n_nan"],
        f"{prefix}_per_seed": ";".join(repr(float(v)) for v in summary["per_seed"]),
    }


def claims_table_markdown(rows: Sequence[dict], digits: int = 2) -> str:
    """A Markdown table of `claim_row` results (claim, quantity, measured, P(a beats b),
    rule, seeds, verdict), followed by nothing else; put VERDICT_RULE_MD above it."""
    lines = ["| claim | quantity | measured [95% CI] | P(a beats b) [95% CI] | rule | seeds | verdict |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        pi = "-" if r["prob_improvement"] is None else fmt_interval(
            r["prob_improvement"], r["prob_improvement_ci"], digits)
        seeds = f"{r['n_a']}" if r["n_b"] is None else f"{r['n_a']} vs {r['n_b']}"
        lines.append(f"| {r['claim']} | {r['quantity']} | {r['measured']} | {pi} | {r['rule']} "
                     f"| {seeds} | **{r['verdict']}** |")
    return "\n".join(lines) + "\n"
