"""RESULTS.md's reproduction tables, printed from a reproduction's summary.json.

    python experiments/results_tables.py [reports/summary.json]

Prints two Markdown tables: one row per experiment (success and crash over the last 100
training episodes, mean with its 95% stratified-bootstrap interval, IQM and per-seed values;
greedy evaluation; principal components per seed on the greedy rollouts and on the probe set;
training wall time) and the claims table with its verdict rule, both as `summary.json` holds
them (intervals: rliable, `stats.DEFAULT_REPS` resamples, seed `stats.DEFAULT_SEED`).
`tests/test_docs_numbers.py` checks the tables in RESULTS.md against the same file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rsprior_jax import stats, stats_text
from rsprior_jax.drivers import claims as K
from rsprior_jax.drivers import experiments as X

HEADER = ("experiment", "what", "success (last 100) mean [95% CI]", "success IQM", "per-seed success",
          "crash (last 100) mean [95% CI]", "per-seed crash", "greedy success", "greedy crash",
          "PCs per seed", "PCs per seed (probe set)", "train wall s")


def experiment_table(summary: dict) -> str:
    lines = ["| " + " | ".join(HEADER) + " |",
             "| --- | --- | --- | ---: | --- | --- | --- | ---: | ---: | --- | --- | ---: |"]
    for name in sorted(summary["results"], key=list(X.EXPERIMENTS).index):
        r = summary["results"][name]
        success = stats.summarize_seeds(K.per_seed(summary, name, "last_success"))
        crash = stats.summarize_seeds(K.per_seed(summary, name, "last_crash"))
        pcs = [K.per_seed(summary, name, f"{source}.n_components") for source in K.SOURCES]
        cells = [f"`{name}`", X.EXPERIMENTS[name]["about"].replace("|", "\\|"),
                 stats_text.fmt_interval(success["mean"], success["mean_ci"]), stats_text.fmt_interval(success["iqm"]),
                 stats_text.fmt_per_seed(success["per_seed"]), stats_text.fmt_interval(crash["mean"], crash["mean_ci"]),
                 stats_text.fmt_per_seed(crash["per_seed"]), stats_text.fmt_interval(r["eval_success_mean"]),
                 stats_text.fmt_interval(r["eval_crash_mean"]), *(stats_text.fmt_per_seed(v, 0) for v in pcs),
                 f"{r['wall_s']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def claims_table(summary: dict) -> str:
    rows, untested = K.evaluate(summary, previous=summary.get("claims", ()))
    return K.markdown(rows, untested)


def main(argv=None) -> None:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0] if args else "reports/summary.json")
    summary = json.loads(path.read_text())
    print(experiment_table(summary))
    print(claims_table(summary))


if __name__ == "__main__":
    main()
