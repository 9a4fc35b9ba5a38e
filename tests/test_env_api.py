"""The env registry and its errors: every arena makes, jits and steps; bad input fails clearly.

CPU, small batches; geometry and the shared compiled envs are in ``envcases``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rsprior_jax import envs
from envcases import WAFFLE_XML, E


# --------------------------------------------------------------------------- 8. registry / errors


@pytest.mark.parametrize("name", envs.names())
def test_every_registered_env_makes_jits_steps(name):
    e = E(name)
    env = e.env
    assert env.num_actions == 3
    s = e.breset(jax.random.split(jax.random.PRNGKey(1), 2))
    assert s.qpos.shape == (2, 3)
    for a in ([0, 1], [2, 0], [1, 1]):
        s = e.bstep(s, jnp.asarray(a, jnp.int32))
    assert e.traces == 1
    assert s.obs["camera"].shape == (2, 24, 32, 3) and s.obs["camera"].dtype == jnp.uint8
    assert s.obs["lidar"].shape == (2, 360) and s.obs["lidar"].dtype == jnp.float32
    assert s.reward.shape == (2,) and s.target.shape == (2, 2)
    for leaf in jax.tree.leaves(s):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isfinite(np.asarray(leaf)))
    assert env.spec.num_targets == (2 if name == "env1_two_targets" else 1)


def test_make_unknown_name():
    with pytest.raises(ValueError, match="env_does_not_exist"):
        envs.make("env_does_not_exist")


def test_make_missing_file(tmp_path):
    path = str(tmp_path / "nope" / "arena.xml")
    with pytest.raises(ValueError) as ei:
        envs.make(path)
    assert path in str(ei.value)


def test_make_malformed_xml(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><geom type='box' size='1 1 1'></worldbody></mujoco>")
    with pytest.raises(Exception) as mj:
        mujoco.MjModel.from_xml_path(str(path))
    with pytest.raises(ValueError) as ei:
        envs.make(str(path))
    msg = str(ei.value)
    assert str(path) in msg
    assert str(mj.value).strip() and str(mj.value).strip() in msg


def _arena_xml(start=True, target=True):
    sites = ""
    if start:
        sites += '<site name="start" type="box" pos="-0.5 0 0.002" size="0.2 0.2 0.001"/>'
    if target:
        sites += '<site name="target" pos="0.5 0 0.002" size="0.1"/>'
    return f"""<mujoco model="tmp_arena">
  <include file="{WAFFLE_XML}"/>
  <option timestep="0.05" integrator="implicitfast" gravity="0 0 0"><flag contact="disable"/></option>
  <worldbody>
    <geom name="wall_east" type="box" pos="1.55 0 0.25" size="0.05 1.55 0.25" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_west" type="box" pos="-1.55 0 0.25" size="0.05 1.55 0.25" group="0" contype="0" conaffinity="0"/>
    {sites}
  </worldbody>
</mujoco>"""


def test_make_tmp_arena_and_missing_sites(tmp_path):
    good = tmp_path / "good.xml"
    good.write_text(_arena_xml())
    env = envs.make(str(good), n_beams=8)  # the positive control: the file itself is fine
    assert env.name == "good" and env.num_targets == 1
    np.testing.assert_allclose(env.spec.targets, [[0.5, 0.0]])
    np.testing.assert_allclose(env.spec.start_center, [-0.5, 0.0])
    for what, kw in (("target", dict(target=False)), ("start", dict(start=False))):
        p = tmp_path / f"no_{what}.xml"
        p.write_text(_arena_xml(**kw))
        with pytest.raises(ValueError) as ei:
            envs.make(str(p))
        msg = str(ei.value)
        assert f"'{what}'" in msg and str(p) in msg, msg


@pytest.mark.parametrize("overrides,word", [
    (dict(no_such_option=1), "no_such_option"),
    (dict(n_beams=0), "n_beams"),
    (dict(n_beams=2.5), "n_beams"),
    (dict(reward="foo"), "reward"),
    (dict(physics="warp"), "physics"),
    (dict(lidar_noise_std=-0.1), "lidar_noise_std"),
    (dict(action_table=((0.1, 0.0),)), "action_table"),
])
def test_make_bad_overrides(overrides, word):
    with pytest.raises(ValueError, match=word):
        envs.make("env1", **overrides)
