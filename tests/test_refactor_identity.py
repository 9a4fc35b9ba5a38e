"""A tiny CPU run gives bit-identical metrics, episode log and greedy evaluation to a stored reference.

The reference (tests/data/tiny_run_reference.json) holds the text of metrics.csv and episodes.csv
and the per-seed evaluation of the run below. A change meant to keep behaviour must keep this
test passing; a change meant to alter behaviour regenerates the file with
``python tests/test_refactor_identity.py`` and says so.
"""

import json
import os
import sys

from rsprior_jax import config as C
from rsprior_jax.drivers import runner

REFERENCE = os.path.join(os.path.dirname(__file__), "data", "tiny_run_reference.json")
CONFIG = dict(num_seeds=2, episodes=10, random_episodes=4, state_update_every=3, chunk_steps=20)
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
    import csv
    import io

    rows = list(csv.reader(io.StringIO(text)))
    index = [rows[0].index(n) for n in names]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[row[i] for i in index] for row in rows])
    return buf.getvalue()


def test_tiny_run_matches_reference(tmp_path):
    with open(REFERENCE) as f:
        ref = json.load(f)
    got = _run(str(tmp_path / "run"))
    # Columns added to metrics.csv after the reference was stored are left out of the comparison.
    assert _columns(got["metrics.csv"], ref["metrics.csv"].splitlines()[0].split(",")) == ref["metrics.csv"]
    assert got["episodes.csv"] == ref["episodes.csv"]
    assert got["eval"] == ref["eval"]


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        ref = _run(os.path.join(d, "run"))
    with open(sys.argv[1] if len(sys.argv) > 1 else REFERENCE, "w") as f:
        json.dump(ref, f, indent=1)
