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


def test_tiny_run_matches_reference(tmp_path):
    with open(REFERENCE) as f:
        ref = json.load(f)
    got = _run(str(tmp_path / "run"))
    assert got["metrics.csv"] == ref["metrics.csv"]
    assert got["episodes.csv"] == ref["episodes.csv"]
    assert got["eval"] == ref["eval"]


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        ref = _run(os.path.join(d, "run"))
    with open(sys.argv[1] if len(sys.argv) > 1 else REFERENCE, "w") as f:
        json.dump(ref, f, indent=1)
