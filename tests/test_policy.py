"""Transfer: export a trained run to one file, run it with ``rsprior_jax.policy`` as a robot would."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import policy, rundir
from rsprior_jax.drivers import export, runner
from rsprior_jax.train import make_train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "rsprior_jax", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny trained priors run (2 seeds), exported by the CLI for seed index 1."""
    base = tmp_path_factory.mktemp("policy")
    run_dir, out = str(base / "run"), str(base / "nested" / "env1_policy")  # no suffix: the name is kept
    cfg = C.preset("tiny", episodes=8, random_episodes=4, state_update_every=2, chunk_steps=20)
    runner.train(cfg, C.hypers(), run_dir, progress=False, log=lambda *_: None)
    r = _cli("export", run_dir, out, "--seed-index", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "wrote" in r.stdout and os.path.isfile(out)
    return run_dir, out


def _observations(env, n=20, steps=3):
    """n observations from resets and a few random steps: (obs, pose, target)."""
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(11), n))
    for k in jax.random.split(jax.random.PRNGKey(12), steps):
        states = jax.vmap(env.step)(states, jax.random.randint(k, (n,), 0, env.num_actions))
    return jax.tree_util.tree_map(np.asarray, (states.obs, states.info["pose"], states.target))


def _trainer_greedy(trainer, runs, i, obs, pose, target):
    """Q-values of the jitted trainer's greedy policy for run i on a batch."""
    s_params, q_params = jax.tree_util.tree_map(lambda x: x[i], (runs.s_params, runs.q_params))
    multi = trainer.env.num_targets > 1
    q = trainer.q_net.apply(q_params, trainer.policy_features(s_params, obs, pose, target), target if multi else None)
    return np.asarray(q)


def _policy_q(pi, obs, pose, target, with_target, with_pose):
    q = [pi.q_values(obs["camera"][j], obs["lidar"][j], target[j] if with_target else None,
                     pose=pose[j] if with_pose else None) for j in range(len(pose))]
    acts = [pi.act(obs["camera"][j], obs["lidar"][j], target[j] if with_target else None,
                   pose=pose[j] if with_pose else None) for j in range(len(pose))]
    return np.stack(q), np.array(acts)


def test_exported_policy_acts_like_the_trainer(trained):
    run_dir, out = trained
    trainer, runs, config, _, _ = rundir.load_run(run_dir)
    pi = policy.load(out)
    assert pi.config["seed_index"] == 1 and pi.config["episodes_trained"] == 8
    assert pi.config["source_run"] == os.path.abspath(run_dir)
    obs, pose, target = _observations(trainer.env)
    q_ref = _trainer_greedy(trainer, runs, 1, obs, pose, target)
    q, acts = _policy_q(pi, obs, pose, target, False, False)
    np.testing.assert_allclose(q, q_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(acts, q_ref.argmax(-1))
    assert not np.allclose(q_ref, _trainer_greedy(trainer, runs, 0, obs, pose, target))  # seed 1, not seed 0
    s_ref = trainer.policy_features(jax.tree_util.tree_map(lambda x: x[1], runs.s_params), obs, pose, target)
    np.testing.assert_allclose(pi.state(obs["camera"][0], obs["lidar"][0]), np.asarray(s_ref)[0], rtol=1e-5, atol=1e-6)
    assert pi.command(0) == tuple(map(float, trainer.env.config.action_table[0]))


@pytest.mark.parametrize("variant", [dict(representation="true_pose"), dict(env="env1_two_targets", modality="lidar")])
def test_variant_policies_match_the_trainer(variant, tmp_path):
    """true_pose (pose input) and two targets (target input); fresh nets suffice to compare the forward passes."""
    trainer = make_train(C.preset("tiny", **variant))
    hyp = {k: jnp.broadcast_to(v, (2,)) for k, v in C.hypers().items()}
    runs = trainer.init(jax.random.split(jax.random.PRNGKey(3), 2), hyp)
    out = str(tmp_path / "p.npz")
    export.export_run(trainer, runs, 0, out)
    pi = policy.load(out)
    obs, pose, target = _observations(trainer.env)
    multi, true_pose = trainer.env.num_targets > 1, variant.get("representation") == "true_pose"
    q_ref = _trainer_greedy(trainer, runs, 0, obs, pose, target)
    q, acts = _policy_q(pi, obs, pose, target, multi, true_pose)
    np.testing.assert_allclose(q, q_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(acts, q_ref.argmax(-1))
    if true_pose:
        assert not any(k.startswith("state_net/") for k in np.load(out).files)
        with pytest.raises(ValueError, match="pose is required"):
            pi.act(obs["camera"][0], obs["lidar"][0])
        assert pi.act(None, None, pose=pose[0]) == acts[0]  # sensors unused by the true-pose baseline
    else:
        assert len(np.unique(target, axis=0)) == 2  # both targets drawn
        with pytest.raises(ValueError, match="target is required"):
            pi.act(obs["camera"][0], obs["lidar"][0])
        assert pi.act(None, obs["lidar"][0], target[0]) == acts[0]  # lidar-only: no image needed


def test_policy_runs_without_mujoco(trained):
    _, out = trained
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "import numpy as np\nfrom rsprior_jax import policy\n"
            f"pi = policy.load({out!r})\n"
            "a = pi.act(np.zeros(pi.camera_shape, np.uint8), np.full(pi.n_beams, 2.0, np.float32))\n"
            "assert 'rsprior_jax.envs' not in sys.modules and 'rsprior_jax.sim' not in sys.modules\n"
            "print('action', a)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() in ("action 0", "action 1", "action 2")


def test_bad_inputs_are_value_errors(trained):
    _, out = trained
    pi = policy.load(out)
    H, W, _ = pi.camera_shape
    image, scan = np.zeros((H, W, 3), np.uint8), np.full(pi.n_beams, 1.0, np.float32)
    for args, needle in [((image.astype(np.float32), scan), "image must be a uint8"),
                         ((image[:-1], scan), "image must be a uint8"),
                         ((image, scan[:-1]), "scan must be a float array"),
                         ((image, scan.astype(np.int32)), "scan must be a float array"),
                         ((image, None), "scan is required"),
                         ((image, scan, (0.0, 1.0)), "single-target")]:
        with pytest.raises(ValueError, match=needle):
            pi.act(*args)
    with pytest.raises(ValueError, match="action 3"):
        pi.command(3)
    # A real LiDAR's inf (no return) reads as the maximum range, as in the simulator.
    inf_scan = scan.copy()
    inf_scan[::3] = np.inf
    np.testing.assert_array_equal(pi.q_values(image, inf_scan),
                                  pi.q_values(image, np.where(np.isinf(inf_scan), pi.lidar_max_range, scan)))


def test_bad_files_are_value_errors(trained, tmp_path):
    _, out = trained
    with pytest.raises(ValueError, match="does not exist"):
        policy.load(str(tmp_path / "missing.npz"))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="is not a policy file"):
        policy.load(str(junk))
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **{"config.json": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ValueError, match="is not a policy file"):
        policy.load(str(pickled))
    with np.load(out) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["config.json"]))
    for change, needle in [(dict(format="other/9"), "format"), (dict(state_dim=meta["state_dim"] + 1), "do not match"),
                           ({"hidden": None}, "incomplete config")]:
        bad = tmp_path / "bad.npz"
        np.savez(bad, **{**arrays, "config.json": np.array(json.dumps({**meta, **change}))})
        with pytest.raises(ValueError, match=needle):
            policy.load(str(bad))


def test_export_cli_errors_are_one_sentence(trained, tmp_path):
    run_dir, _ = trained
    for args, needle in [((str(tmp_path), str(tmp_path / "p.npz")), "not a run folder"),
                         ((run_dir, str(tmp_path / "p.npz"), "--seed-index", "2"), "seed index 2")]:
        r = _cli("export", *args, timeout=120)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
