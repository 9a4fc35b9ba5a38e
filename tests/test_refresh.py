"""The cached-state refresh with ``refresh_successors``: a transition's next state taken from the slot that
continues it (``buffer.continued``), computed only at the others. The same states as computing every next
observation, within float rounding (an image's state computed at another place of its batch)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import buffer
from rsprior_jax import config as C
from rsprior_jax.train import init_args, make_train


def _trajectory_replay(example_replay, ends_every, steps, seed=0):
    """A replay written as the trainer writes it: each env's obs is the previous transition's next obs, except
    after an episode end (every `ends_every` steps, offset per env), where a fresh observation starts."""
    rng = np.random.default_rng(seed)
    data = jax.tree_util.tree_map(np.asarray, example_replay.data)
    N = data["target"].shape[0]
    replay = example_replay.replace(data=jax.tree_util.tree_map(jnp.zeros_like, example_replay.data))
    image = lambda: {"camera": rng.integers(0, 256, (N, *data["obs"]["camera"].shape[2:]), dtype=np.uint8),
                     "lidar": rng.uniform(0.1, 3.5, (N, *data["obs"]["lidar"].shape[2:])).astype(np.float32)}
    obs = image()
    for t in range(steps):
        nxt = image()
        ended = (t + np.arange(N)) % ends_every == ends_every - 1
        step = {k: np.zeros(v.shape[:1] + v.shape[2:], v.dtype) for k, v in data.items() if not isinstance(v, dict)}
        step.update(obs=obs, next_obs=nxt, terminated=ended, truncated=np.zeros(N, bool),
                    reward=rng.uniform(-1, 1, N).astype(np.float32))
        replay = buffer.insert(replay, step)
        fresh = image()
        obs = {k: np.where(ended.reshape(-1, *[1] * (nxt[k].ndim - 1)), fresh[k], nxt[k]) for k in nxt}
    return replay


def test_continued_slots():
    replay = buffer.init({"x": jnp.zeros(())}, num_envs=2, capacity=5)
    for _ in range(3):
        replay = buffer.insert(replay, {"x": jnp.zeros(2)})
    ended = jnp.zeros((2, 5), bool).at[0, 1].set(True)
    got = np.asarray(buffer.continued(replay, ended))
    # slot 2 is the newest; slot 4 (unwritten) would be continued by the oldest slot 0; env 0's slot 1 ended
    np.testing.assert_array_equal(got, [[1, 0, 0, 1, 0], [1, 1, 0, 1, 0]])
    for _ in range(4):  # the ring wraps: head 2, newest 1; the last slot is continued by slot 0 now
        replay = buffer.insert(replay, {"x": jnp.zeros(2)})
    np.testing.assert_array_equal(np.asarray(buffer.continued(replay, jnp.zeros((2, 5), bool))),
                                  [[1, 0, 1, 1, 1], [1, 0, 1, 1, 1]])


@pytest.mark.parametrize("ends_every,steps,few", [(9, 30, True), (20, 45, True), (3, 30, False)])
def test_refresh_from_successors_equals_the_full_refresh(ends_every, steps, few):
    """Partly full and wrapped replays, whose slots not continued are computed alone, and one with too many episode
    ends (more than an eighth of the replay), computed in full."""
    base = C.preset("tiny", buffer_capacity=40)
    full = make_train(base)
    runs = full.init(*init_args(base, C.hypers(), 0))
    s_params = jax.tree_util.tree_map(lambda x: x[0], runs.s_params)
    replay = _trajectory_replay(jax.tree_util.tree_map(lambda x: x[0], runs.replay), ends_every, steps)
    ended = replay.data["terminated"] | replay.data["truncated"]
    cont = np.asarray(buffer.continued(replay, ended))
    assert ((~cont).sum() <= cont.size // 8) == few  # the path this case takes
    n = int(replay.count)
    for e, t in zip(*np.nonzero(cont[:, :n] if n < 40 else cont)):  # the rule holds on the written slots
        np.testing.assert_array_equal(replay.data["next_obs"]["camera"][e, t],
                                      replay.data["obs"]["camera"][e, (t + 1) % 40])
    want = jax.jit(full.refresh_features)(s_params, replay)
    got = jax.jit(make_train(base.replace(refresh_successors=True)).refresh_features)(s_params, replay)
    for k in ("feat", "next_feat"):
        np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-5, err_msg=k)  # rounding, RMS-normalised
