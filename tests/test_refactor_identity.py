"""A tiny CPU run gives bit-identical metrics, episode log and greedy evaluation to a stored reference.

The reference (tests/data/tiny_run_reference.json) holds the text of metrics.csv and episodes.csv
and the per-seed evaluation of the run below. A change meant to keep behaviour must keep this
test passing; a change meant to alter behaviour regenerates the file with
``python tests/test_refactor_identity.py`` and says so.

A CPU that rounds a few sums differently in the last bit gives another, equally valid run
(learning turns one ulp into other episodes): tests/data/tiny_run_reference_NAME.json holds the
run of such a CPU, recorded from code that matched tiny_run_reference.json on its own CPU
(``python tests/test_refactor_identity.py tests/data/tiny_run_reference_NAME.json``, which stores
the CPU too). On a CPU with a reference the run must equal it; elsewhere it must equal one
reference. On a CPU that matches none, metrics.csv is compared row by row up to its first
difference, which must be rounding (1e-5 relative), and the test is skipped with what was unchecked.
"""

import csv
import glob
import io
import json
import os
import sys

import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax.drivers import runner

from cpu_rounding import cpu_description, equals_a_reference

REFERENCE = os.path.join(os.path.dirname(__file__), "data", "tiny_run_reference.json")
OTHER_CPUS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "data", "tiny_run_reference_*.json")))
# fusion="concat": the references were recorded with it (the default until 2026-12-21).
CONFIG = dict(num_seeds=2, episodes=10, random_episodes=4, state_update_every=3, chunk_steps=20, fusion="concat")
SEED = 5


def _run(out):
    cfg = C.preset("tiny", **CONFIG)
    runner.train(cfg, C.hypers(), out, seed=SEED, overwrite=True, progress=False, log=lambda *_: None)
    with open(os.path.join(out, "eval.json")) as f:
        ev = json.load(f)
    got = {}
    for name in ("metrics.csv", "episodes.csv"):
        with open(os.path.join(out, name)) as f:
            got[name] = f.read()
    got["eval"] = {k: ev[k] for k in ("eval_return", "eval_success", "eval_crash", "eval_length")}
    return got


def _columns(text, names):
    """CSV `text` with only the columns `names`, in that order (lines read back in text mode end in "\\n")."""
    rows = list(csv.reader(io.StringIO(text)))
    index = [rows[0].index(n) for n in names]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[row[i] for i in index] for row in rows])
    return buf.getvalue()


def _matches(got, ref):
    # Columns added to metrics.csv after the reference was stored are left out of the comparison.
    return (
        _columns(got["metrics.csv"], ref["metrics.csv"].splitlines()[0].split(",")) == ref["metrics.csv"]
        and got["episodes.csv"] == ref["episodes.csv"]
        and got["eval"] == ref["eval"]
    )


def _first_row_difference(got, ref):
    """(index of metrics.csv's first row that differs from `ref`'s, or None, the two rows as lists)."""
    header = ref["metrics.csv"].splitlines()[0].split(",")
    mine = list(csv.reader(io.StringIO(_columns(got["metrics.csv"], header))))
    theirs = list(csv.reader(io.StringIO(ref["metrics.csv"])))
    assert len(mine) == len(theirs) and mine[0] == theirs[0]
    row = next((i for i, (a, b) in enumerate(zip(mine, theirs)) if a != b), None)
    return row, (None if row is None else mine[row]), (None if row is None else theirs[row])


def test_tiny_run_matches_reference(tmp_path):
    refs = {}
    for path in [REFERENCE, *OTHER_CPUS]:
        with open(path) as f:
            refs[os.path.basename(path)] = json.load(f)
    got = _run(str(tmp_path / "run"))
    differences = {name: "" if _matches(got, ref) else "metrics.csv, episodes.csv or the evaluation"
                   for name, ref in refs.items()}
    if equals_a_reference(refs, differences):
        return  # equal to one reference (this CPU's own, where it has one)
    # A CPU of unrecorded rounding: metrics.csv up to its first differing row, which must be rounding.
    firsts = {name: _first_row_difference(got, ref) for name, ref in refs.items()}
    assert all(row is not None for row, _, _ in firsts.values()), "metrics.csv equal, episodes or evaluation not"
    name, (row, mine, theirs) = max(firsts.items(), key=lambda kv: kv[1][0])
    numeric = [j for j, v in enumerate(theirs) if _is_number(v)]
    assert [v for j, v in enumerate(mine) if j not in numeric] == [v for j, v in enumerate(theirs) if j not in numeric]
    np.testing.assert_allclose([float(mine[j]) for j in numeric], [float(theirs[j]) for j in numeric], rtol=1e-5,
                               atol=0)
    pytest.skip(
        f"no reference of this CPU's rounding: metrics.csv equals {name} up to row {row}, which differs by "
        "rounding; later rows, episodes.csv and the evaluation unchecked. "
        "`python tests/test_refactor_identity.py tests/data/tiny_run_reference_NAME.json` records this CPU's run."
    )


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        ref = _run(os.path.join(d, "run"))
    if len(sys.argv) > 1:  # another CPU's reference names its CPU
        ref["cpu"] = cpu_description()
    with open(sys.argv[1] if len(sys.argv) > 1 else REFERENCE, "w") as f:
        json.dump(ref, f, indent=1)
