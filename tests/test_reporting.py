"""What a run folder reports: the State-Net diagnostics in metrics.csv and TensorBoard, eval.json's
aggregates over seeds, the learning-curve figure from arrays, and the resume of a folder whose
config.json predates some hyperparameters or config fields."""

import csv
import dataclasses
import glob
import json
import math
import os
import struct

import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import policy, rundir, stats
from rsprior_jax.drivers import plots, runner, sweep
from rsprior_jax.train import DIAGNOSTICS

TINY = dict(episodes=10, random_episodes=4, state_update_every=3, chunk_steps=20)
NEW_HYPERS = ("dynamics_pair_frac", "causality_pair_frac", "max_state_updates", "w_reg_sum", "align_states",
              "w_branch")


@pytest.fixture(scope="module")
def resumed_old_run(tmp_path_factory):
    """A tiny run stopped after 2 chunks, its config.json stripped of the newer hyperparameters (as a folder
    written before they existed), then resumed to the end."""
    out = str(tmp_path_factory.mktemp("run") / "tiny")
    quiet = dict(progress=False, log=lambda *_: None)
    first = runner.train(C.preset("tiny", **TINY), C.hypers(), out, seed=5, max_chunks=2, **quiet)
    assert first["stopped"]
    path = os.path.join(out, "config.json")
    payload = json.load(open(path))
    payload["hypers"] = {k: v for k, v in payload["hypers"].items() if k not in NEW_HYPERS}
    with open(path, "w") as f:
        json.dump(payload, f)
    summary = runner.train(None, None, out, resume=True, **quiet)
    return out, summary


def _metrics(out):
    with open(os.path.join(out, "metrics.csv")) as f:
        return list(csv.DictReader(f))


def test_old_config_resumes_with_default_hypers(resumed_old_run):
    out, summary = resumed_old_run
    assert summary["episodes"] == [TINY["episodes"]] * 2
    config, hypers, seed = rundir.load_config(out)
    assert seed == 5 and set(hypers) == set(C.DEFAULT_HYPERS)
    assert all(hypers[k] == C.DEFAULT_HYPERS[k] for k in NEW_HYPERS)


def test_fusion_default_and_files_that_predate_the_field(tmp_path):
    """rmsnorm is the default (the paper preset keeps the paper's concat); a run folder, sweep manifest or
    policy file written before the field existed ran with concat, and is read as such."""
    assert C.preset("default").fusion == C.preset("tiny").fusion == "rmsnorm"
    assert C.preset("paper").fusion == "concat" and C.PREDATED_FIELDS["fusion"] == "concat"
    assert policy.PREDATED_FUSION == C.PREDATED_FIELDS["fusion"]
    old = {k: v for k, v in dataclasses.asdict(C.preset("tiny")).items() if k != "fusion"}
    (tmp_path / "config.json").write_text(json.dumps({"config": old, "hypers": {}, "seed": 3}))
    config, _, seed = rundir.load_config(str(tmp_path))
    assert config.fusion == "concat" and seed == 3
    assert sweep.with_defaults({"config": old, "base_hypers": {}})["config"]["fusion"] == "concat"
    stored = {"config": {**old, "fusion": "layernorm"}, "base_hypers": {}}
    assert sweep.with_defaults(stored)["config"]["fusion"] == "layernorm"


def test_metrics_csv_has_the_diagnostics(resumed_old_run):
    out, _ = resumed_old_run
    rows = _metrics(out)
    assert tuple(rows[0]) == rundir.METRIC_COLUMNS and set(DIAGNOSTICS) <= set(rows[0])
    before = [r for r in rows if float(r["state_updates"]) == 0]
    after = [r for r in rows if float(r["state_updates"]) >= 1]
    assert before and after, [r["state_updates"] for r in rows]
    assert all(math.isnan(float(r[k])) for r in before for k in DIAGNOSTICS)  # no update yet
    last = rows[-1]
    assert all(math.isfinite(float(last[k])) for k in DIAGNOSTICS), {k: last[k] for k in DIAGNOSTICS}
    assert 0.0 <= float(last["dynamics_pair_frac"]) <= 1.0 and float(last["state_norm_mean"]) > 0


def _tb_scalars(folder):
    """{tag: [values]} of the TensorBoard event files under `folder` (TFRecord framing, read by hand)."""
    from tensorboardX.proto import event_pb2

    out = {}
    for path in glob.glob(os.path.join(folder, "events.*")):
        data = open(path, "rb").read()
        pos = 0
        while pos < len(data):
            (length,) = struct.unpack("<Q", data[pos:pos + 8])
            event = event_pb2.Event.FromString(data[pos + 12:pos + 12 + length])
            pos += 12 + length + 4
            for v in event.summary.value:
                out.setdefault(v.tag, []).append(v.simple_value)
    return out


def test_tensorboard_has_the_diagnostics(resumed_old_run):
    out, _ = resumed_old_run
    scalars = _tb_scalars(os.path.join(out, "tb"))
    for name in DIAGNOSTICS:
        assert scalars.get(f"diagnostics/{name}"), name
    assert "charts/success_rate" in scalars and "losses/td_loss" in scalars


def test_eval_json_aggregates_equal_summarize_seeds(resumed_old_run):
    out, _ = resumed_old_run
    ev = json.load(open(os.path.join(out, "eval.json")))
    for key in rundir.AGGREGATED:
        agg = ev["aggregates"][key]
        ref = stats.summarize_seeds(ev[key])
        assert agg["per_seed"] == pytest.approx(ev[key]) and len(agg["per_seed"]) == 2
        for k in ("mean", "iqm"):
            assert agg[k] == pytest.approx(ref[k], nan_ok=True)
            assert agg[f"{k}_ci"] == pytest.approx(list(ref[f"{k}_ci"]), nan_ok=True)
        assert agg["n"] == ref["n"] and agg["few_seeds"] == ref["few_seeds"]
        assert agg["mean_ci"][0] <= agg["mean"] <= agg["mean_ci"][1]
    assert os.path.isfile(os.path.join(out, "curves.png"))


def test_read_metric_rows_fills_columns_a_folder_predates(tmp_path):
    path = tmp_path / "metrics.csv"
    old_columns = [c for c in rundir.METRIC_COLUMNS if c not in DIAGNOSTICS]
    path.write_text(rundir.csv_text(old_columns, [[i] + [0.5] * (len(old_columns) - 1) for i in (1, 2, 3)]))
    rows = rundir.read_metric_rows(str(path), upto=2)
    assert len(rows) == 2 and all(len(r) == len(rundir.METRIC_COLUMNS) for r in rows)
    col = {c: i for i, c in enumerate(rundir.METRIC_COLUMNS)}
    assert rows[1][col["chunk"]] == "2" and rows[1][col["success_rate"]] == "0.5"
    assert all(rows[0][col[k]] == "nan" for k in DIAGNOSTICS)


def test_learning_curves_band_from_arrays(tmp_path):
    rng = np.random.default_rng(0)
    n = np.array([120, 100, 90])
    log = {f: np.zeros((3, 120)) for f in ("return", "reached", "crashed")}
    log["reached"] = (rng.random((3, 120)) < 0.7).astype(float)
    log["crashed"] = 1.0 - log["reached"]
    per = plots.per_episode(log, n, "reached")
    assert per.shape == (3, 120) and np.isnan(per[1, 100:]).all() and np.isnan(per[2, 90:]).all()
    assert np.array_equal(per[0], log["reached"][0])
    mean, lo, hi = stats.curve_band(per[:, :90], plots.CURVE_WINDOW)  # what the figure plots: 90 episodes
    assert mean.shape == (2,) and np.all(lo <= mean + 1e-12) and np.all(mean <= hi + 1e-12)
    assert mean[0] == pytest.approx(log["reached"][:, :50].mean())
    assert mean[1] == pytest.approx(log["reached"][:, 50:90].mean())
    png = tmp_path / "curves.png"
    plots.learning_curves(log, n, str(png), title="synthetic")
    assert png.stat().st_size > 1000


def test_update_defaults_and_files_that_predate_the_fields(tmp_path):
    """The GPU default updates with 'coalesce', G = 4 and 'slices' (the tiny preset keeps 'map' and 'patches'); a
    run folder written before those fields existed ran with nn.Conv ('lax'), per-run updates ('map') and no groups."""
    default, tiny = C.preset("default"), C.preset("tiny")
    assert (default.state_update_mode, default.coalesce_group, default.conv_impl) == ("coalesce", 4, "slices")
    assert (tiny.state_update_mode, tiny.conv_impl) == ("map", "patches")
    # since 2026-12-24 the default also has 16-wide groups and the refresh from successors; tiny keeps neither
    assert (default.coalesce_wide_group, default.refresh_successors) == (16, True)
    assert (tiny.coalesce_wide_group, tiny.refresh_successors, tiny.pair_forward) == (0, False, "apart")
    fields = ("conv_impl", "state_update_mode", "coalesce_group", "coalesce_wide_group", "refresh_successors")
    old = {k: v for k, v in dataclasses.asdict(C.preset("default")).items() if k not in fields}
    (tmp_path / "config.json").write_text(json.dumps({"config": old, "hypers": {}, "seed": 1}))
    config, _, _ = rundir.load_config(str(tmp_path))
    assert (config.conv_impl, config.state_update_mode, config.coalesce_group) == ("lax", "map", 0)
    assert (config.coalesce_wide_group, config.refresh_successors) == (0, False)
