"""Analysis: the PCA rule, GTC and KNN-MSE on known cases, the lights-off bookkeeping, and
an end-to-end analysis of a tiny trained run (in process and through the CLI)."""

import json
import math
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import rundir
from rsprior_jax.analysis import fit_pca, gtc, knn_mse, pearson, robustness, rollouts
from rsprior_jax.drivers import runner
from rsprior_jax.drivers.analyze import analyze_run, collect, make_rollout

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
rng = np.random.default_rng(0)


def test_pca_rule_counts_the_informative_directions():
    signal = rng.normal(size=(2000, 2)) * [3.0, 2.0]
    noise = 0.01 * rng.normal(size=(2000, 3))
    mixed = np.concatenate([signal, noise], 1) @ np.linalg.qr(rng.normal(size=(5, 5)))[0]  # rotated
    assert fit_pca(mixed)[1] == 2
    pca, k = fit_pca(mixed, threshold=0.5)
    assert k == 1 and pca.explained_variance_ratio_[0] > 0.5
    assert fit_pca(np.ones((50, 4))) == (None, 0)


def test_gtc_is_one_for_a_per_dimension_linear_map_and_low_for_noise():
    truth = rng.normal(size=(3000, 4))
    states = truth[:, [2, 0, 3, 1]] * [2.0, -0.5, 3.0, -1.0] + 7.0
    per_dim, mean = gtc(states, truth)
    np.testing.assert_allclose(per_dim, 1.0, atol=1e-9)
    assert mean == pytest.approx(1.0)
    per_dim, mean = gtc(rng.normal(size=(3000, 5)), truth)
    assert per_dim.max() < 0.1 and mean < 0.1


def test_pearson_gives_zero_for_a_constant_column():
    a = np.stack([np.arange(10.0), np.ones(10)], 1)
    np.testing.assert_allclose(pearson(a, a[:, :1]), [[1.0], [0.0]])


def test_knn_mse_exact_on_a_grid_and_large_for_noise():
    h, n = 0.5, 101
    grid = (np.arange(n) * h)[:, None]
    # Interior points: neighbours at +-h; the two ends: at h and 2h.
    expected = h ** 2 * ((n - 2) + 2 * 2.5) / n
    assert knn_mse(3.0 * grid - 1.0, grid, k=2) == pytest.approx(expected)
    truth = rng.normal(size=(2000, 4))
    # Neighbours at random: E||g_i - g_j||^2 = 2 * trace(cov) = 8.
    at_random = knn_mse(rng.normal(size=(2000, 3)), truth, k=5)
    assert at_random == pytest.approx(8.0, rel=0.1)
    assert knn_mse(2.0 * truth, truth, k=5) < 0.1 * at_random


def _records(live, crashed, reached):
    return {"live": np.array(live, bool)[None], "crashed": np.array(crashed, bool)[None],
            "reached": np.array(reached, bool)[None]}


def test_lights_off_summary_counts_the_right_episodes():
    # 3 episodes, 6 steps, dark at steps 2 and 3. Episode 2 ends before the dark window.
    live = [[1, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1], [1, 1, 0, 0, 0, 0]]
    dark = _records(live, [[0, 0, 1, 0, 0, 0], [0] * 6, [0, 1, 0, 0, 0, 0]],
                    [[0] * 6, [0, 0, 0, 0, 0, 1], [0] * 6])
    lit = _records([[1, 1, 1, 1, 1, 0], [1] * 6, [1, 1, 0, 0, 0, 0]],
                   [[0] * 6, [0] * 6, [0, 1, 0, 0, 0, 0]], [[0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1], [0] * 6])
    out = robustness.summarize(lit, dark, dark_start=2, dark_steps=2)
    assert out["tested"] == [2] and out["running_when_lights_on"] == [1]
    assert out["crash_while_dark"] == [0.5] and out["reached_while_dark"] == [0.0]
    assert out["success_after_lights_on"] == [1.0]
    assert out["success"] == [0.5] and out["crash"] == [0.5]
    assert out["lights_on_success"] == [1.0] and out["lights_on_crash"] == [0.0]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("analysis") / "run")
    runner.train(C.preset("tiny", episodes=8), C.hypers(), out, progress=False, log=lambda *_: None)
    return out


def test_dark_window_darkens_exactly_the_chosen_steps(tiny_run):
    trainer, runs, *_ = rundir.load_run(tiny_run)
    rollout = make_rollout(trainer, 4)
    key = jax.random.PRNGKey(0)
    lit = collect(rollout, runs, key)
    dark = collect(rollout, runs, key, (10, 15))
    t = np.arange(trainer.env.config.max_steps)
    np.testing.assert_array_equal(dark["dark"][0, 0], (t >= 10) & (t < 25))
    assert not lit["dark"].any()
    # Same starts, same states until the lights go off; the first dark image changes the state.
    np.testing.assert_array_equal(lit["state"][..., :10, :], dark["state"][..., :10, :])
    running = dark["live"][..., 10]
    assert running.any()
    changed = np.abs(lit["state"][..., 10, :] - dark["state"][..., 10, :]).max(-1)
    assert np.all(changed[running] > 0)
    states, truth, names = rollouts.samples(lit, 0)
    assert len(states) == lit["live"][0].sum() and truth.shape == (len(states), len(names))


def test_cli_writes_the_analysis_folder(tiny_run):
    env = dict(os.environ, PYTHONUNBUFFERED="1")  # the suite's compile cache: tests/conftest.py
    r = subprocess.run([sys.executable, "-m", "rsprior_jax.analyze", tiny_run, "--episodes", "4"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "GTC mean" in r.stdout
    out = os.path.join(tiny_run, "analysis")
    for name in ("pca.json", "correlations.csv", "metrics.json", "robustness.json", "pca_variance.png",
                 "tsne_distance.png", "tsne_heading_error.png", "learning_curves.png", "robustness.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    m = json.load(open(os.path.join(out, "metrics.json")))
    pca = json.load(open(os.path.join(out, "pca.json")))
    rob = json.load(open(os.path.join(out, "robustness.json")))
    assert 1 <= pca["n_components"] <= 5 and pca["n_components"] == m["n_components"]
    assert sum(pca["explained_variance_ratio"]) == pytest.approx(1.0)
    assert 0.0 <= m["gtc_mean"] <= 1.0 and math.isfinite(m["knn_mse"]) and m["knn_mse"] >= 0
    assert set(m["gtc"]) == set(rollouts.GROUND_TRUTH)
    assert len(m["rollout"]["crash"]["per_seed"]) == 2
    assert rob["dark_start_step"] == 10 and rob["dark_steps"] == 15
    assert all(0.0 <= v <= 1.0 for v in rob["crash_while_dark"] if v is not None)
    rows = open(os.path.join(out, "correlations.csv")).read().splitlines()
    assert rows[0].split(",")[3:] == list(rollouts.GROUND_TRUTH) and len(rows) == 1 + 5
    # Every seed on both sources, labelled.
    for name in ("correlations_probe.csv", "correlations_seeds.csv", "seeds.csv", "pca_variance_probe.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    assert m["own_rollouts"]["label"] == "own rollouts" and m["probe_set"]["label"] == "probe set"
    for source in ("own_rollouts", "probe_set"):
        s = m[source]
        assert len(s["n_components"]["per_seed"]) == 2 and s["n_components"]["min"] <= s["n_components"]["max"]
        assert set(s["ridge_r2"]) == set(rollouts.GROUND_TRUTH) and set(s["correlations"]) >= {"PC1"}
        assert all(0 <= v <= 1 for v in s["correlations"]["PC1"]["distance"]["per_seed"])  # |r|
    assert m["own_rollouts"]["n_components"]["per_seed"] == m["per_seed"]["n_components"]["per_seed"]
    assert m["probe_set"]["samples"]["per_seed"] == [256, 256]
    assert pca["probe_set"]["n_components_per_seed"]["per_seed"] == m["probe_set"]["n_components"]["per_seed"]
    seeds_rows = open(os.path.join(out, "seeds.csv")).read().splitlines()
    assert [r.split(",")[:2] for r in seeds_rows[1:]] == [["own rollouts", "0"], ["own rollouts", "1"],
                                                         ["probe set", "0"], ["probe set", "1"]]


def test_probe_set_is_the_same_for_every_run_and_seed_of_an_arena(tiny_run, tmp_path):
    """Two runs of env1 (other seed, representation and seed count) are analysed on the same probe
    observations, which are probe.probe_dataset's; their states of it differ."""
    from rsprior_jax import probe
    from rsprior_jax.analysis import seeds
    from rsprior_jax.drivers.analyze import probe_states

    other = str(tmp_path / "other")
    runner.train(C.preset("tiny", episodes=4, num_seeds=3, representation="true_pose"), C.hypers(), other, seed=5,
                 progress=False, log=lambda *_: None)
    found = {}
    for folder in (tiny_run, other):
        trainer, runs, config, _, _ = rundir.load_run(folder)
        found[folder] = probe_states(trainer, runs, config.probe_size)
        truth = probe.probe_dataset(trainer.env, config.probe_size)["truth"]
        np.testing.assert_array_equal(found[folder]["truth"], truth)
        per_seed = [rollouts.probe_samples(found[folder], r) for r in range(config.num_seeds)]
        for states, t, names, split in per_seed[1:]:  # every seed: the same ground truth, rows and split
            np.testing.assert_array_equal(t, per_seed[0][1])
            assert names == per_seed[0][2] and split == config.probe_size // 2
    a, b = found[tiny_run], found[other]
    assert a["fingerprint"] == b["fingerprint"] and a["probe_seed"] == probe.PROBE_SEED
    np.testing.assert_array_equal(a["truth"], b["truth"])
    assert a["state"].shape[:2] == (2, 256) and b["state"].shape[:2] == (3, 256)
    assert not np.allclose(a["state"][0], a["state"][1])  # two seeds' State-Nets, one probe set
    # Through the analysis: metrics.json names the same set.
    got = analyze_run(other, episodes=2, tsne_points=20, out=str(tmp_path / "analysis"), log=lambda *_: None)
    assert got["probe_set"]["fingerprint"] == a["fingerprint"]
    assert got["probe_set"]["label"] == seeds.LABELS[seeds.PROBE]
    assert len(got["probe_set"]["n_components"]["per_seed"]) == 3
    saved = json.load(open(tmp_path / "analysis" / "metrics.json"))
    assert saved["probe_set"]["fingerprint"] == a["fingerprint"] and saved["probe_set"]["size"] == 256


def test_bad_arguments_are_one_sentence(tiny_run, tmp_path):
    with pytest.raises(ValueError, match="seed index 2 is out of range"):
        analyze_run(tiny_run, seed_index=2)
    with pytest.raises(ValueError, match="lights-off window 50,20 is invalid"):
        analyze_run(tiny_run, lights_off=(50, 20))
    with pytest.raises(ValueError, match="not a run folder"):
        analyze_run(str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "rsprior_jax.analyze", str(tmp_path / "missing")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "does not exist" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
