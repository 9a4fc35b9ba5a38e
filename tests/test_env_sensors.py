"""LiDAR ranges and camera images against known geometry.

CPU, small batches; geometry and the shared compiled envs are in ``envcases``.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from rsprior_jax.sim import sensors
from envcases import KEY, LIDAR_OFF, E, pose_with_lidar_at, rot, square_range


# --------------------------------------------------------------------------- 2. LiDAR


def test_lidar_room_centre():
    e = E("env1")
    assert e.env.config.n_beams == 360
    for yaw in (0.0, 0.3, -2.0):
        r = e.lidar(pose_with_lidar_at(0.0, 0.0, yaw))
        assert r.shape == (360,) and r.dtype == np.float32
        if yaw == 0.0:
            for k in (0, 90, 180, 270):
                assert abs(r[k] - 1.5) < 0.01, (k, r[k])
            for k in (45, 135, 225, 315):
                assert abs(r[k] - 1.5 * math.sqrt(2)) < 0.01, (k, r[k])
        for k in range(0, 360, 15):
            assert abs(r[k] - square_range((0, 0), yaw + 2 * math.pi * k / 360)) < 0.01, (yaw, k)


@pytest.mark.parametrize("pose", [(0.4, -0.3, 2.2), (-0.9, 0.6, -0.7), (1.1, 1.0, 3.0)])
def test_lidar_off_centre_rotated(pose):
    e = E("env1")
    r = e.lidar(pose)
    lidar_xy = np.array(pose[:2]) + rot(pose[2]) @ LIDAR_OFF
    for k in (0, 37, 90, 133, 180, 200, 271, 315, 359):
        expected = min(square_range(lidar_xy, pose[2] + 2 * math.pi * k / 360), 3.5)
        assert abs(r[k] - expected) < 0.01, (k, r[k], expected)


def test_lidar_40_beams_and_max_range_clip():
    e = E("env1", n_beams=40)
    # LiDAR at (-1.2, -1.2), facing east: beam 5 (45 deg) sees the far corner 2.7*sqrt(2) > 3.5.
    pose = pose_with_lidar_at(-1.2, -1.2, 0.0)
    r = e.lidar(pose)
    assert r.shape == (40,)
    assert r[5] == pytest.approx(3.5, abs=1e-6)
    assert np.all(r <= 3.5)
    for k, expected in ((0, 2.7), (10, 2.7), (20, 0.3), (30, 0.3)):
        assert abs(r[k] - expected) < 0.01, (k, r[k])
    for k in range(40):
        expected = min(square_range((-1.2, -1.2), 2 * math.pi * k / 40), 3.5)
        assert abs(r[k] - expected) < 0.01, (k, r[k], expected)
    # The observation spec follows the option.
    assert e.env.observation_spec()["lidar"].shape == (40,)


def test_lidar_min_range_clip():
    e = E("env1", n_beams=40)
    r = e.lidar(pose_with_lidar_at(1.45, 0.0, 0.0))  # 5 cm from the east wall
    assert r[0] == pytest.approx(0.12, abs=1e-6)
    assert np.all(r >= 0.12)


def test_lidar_obstacle_env3():
    e = E("env3", n_beams=40)
    # Obstacle box x in [-0.1, 0.3], y in [-0.3, 0.3].
    r = e.lidar(pose_with_lidar_at(-1.0, 0.0, 0.0))
    assert abs(r[0] - 0.9) < 0.01
    assert abs(r[20] - 0.5) < 0.01  # west wall behind
    r = e.lidar(pose_with_lidar_at(0.1, -1.0, math.pi / 2))  # south of it, facing north
    assert abs(r[0] - 0.7) < 0.01
    assert abs(r[20] - 0.5) < 0.01


def test_lidar_noise():
    clean, noisy = E("env1", n_beams=40), E("env1", n_beams=40, lidar_noise_std=0.05)
    pose = pose_with_lidar_at(1.2, 1.1, 0.0)  # far corner beyond 3.5 m
    r0 = clean.lidar(pose)
    diffs, mins, maxs = [], [], []
    for i in range(8):
        r = noisy.lidar(pose, jax.random.PRNGKey(i))
        assert np.all(np.isfinite(r))
        assert r.min() >= 0.12 and r.max() <= 3.5
        mins.append(r.min())
        maxs.append(r.max())
        inside = (r0 > 0.35) & (r0 < 3.2)
        diffs.append((r - r0)[inside])
    d = np.concatenate(diffs)
    assert np.mean(np.abs(d)) > 0.01  # readings change
    assert 0.035 < np.std(d) < 0.065  # at the requested std
    assert abs(np.mean(d)) < 0.02
    assert max(maxs) == pytest.approx(3.5)  # beams beyond range still read the clip
    # Different keys -> different noise; same key -> same noise.
    a = noisy.lidar(pose, jax.random.PRNGKey(1))
    b = noisy.lidar(pose, jax.random.PRNGKey(2))
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, noisy.lidar(pose, jax.random.PRNGKey(1)))


# --------------------------------------------------------------------------- 3. camera


def _centre(img):
    return img[11:13, 15:17].reshape(-1, 3).astype(float).mean(0)


@pytest.mark.parametrize("yaw,colour", [(0.0, "red"), (math.pi / 2, "green"), (math.pi, "blue"),
                                        (-math.pi / 2, "yellow")])
def test_camera_sees_wall_colour(yaw, colour):
    e = E("env1")
    img = e.camera((0.0, 0.0, yaw))
    assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    r, g, b = _centre(img)
    if colour == "red":
        assert r > 80 and r > 3 * g and r > 3 * b
    elif colour == "green":
        assert g > 80 and g > 2.5 * r and g > 2.5 * b
    elif colour == "blue":
        assert b > 80 and b > 2.5 * r and b > 2.5 * g
    else:
        assert r > 80 and g > 80 and r > 4 * b and g > 4 * b


def test_camera_orientation():
    e = E("env1")
    img = e.camera((0.0, 0.0, math.pi / 4)).astype(float)  # facing the north-east corner
    left, right = img[12, 0], img[12, 31]
    assert left[1] > 2 * left[0] and left[1] > 2 * left[2]  # left of the image: north (green)
    assert right[0] > 3 * right[1] and right[0] > 3 * right[2]  # right: east (red)
    top, bottom = img[0, 16], img[23, 16]
    np.testing.assert_allclose(top, np.round(np.array(sensors.BACKGROUND_RGB) * 255), atol=1)  # over the wall
    assert np.ptp(bottom) < 15 and bottom.mean() > 60  # grey floor below


def test_camera_lights_off():
    e = E("env1")
    s_on = e.reset(KEY)
    s_off = e.reset(KEY, lights_off=True)
    on, off = np.asarray(s_on.obs["camera"]), np.asarray(s_off.obs["camera"])
    assert off.shape == (24, 32, 3) and off.dtype == np.uint8
    assert on.max() > 100
    assert off.max() < 15
    assert bool(s_off.lights_off) and not bool(s_on.lights_off)
    # The LiDAR does not care about the light.
    np.testing.assert_array_equal(s_on.obs["lidar"], s_off.obs["lidar"])
    # Stays dark over steps.
    s = s_off
    for _ in range(3):
        s = e.act(s, 2)
        assert np.asarray(s.obs["camera"]).max() < 15
        assert np.asarray(s.next_obs["camera"]).max() < 15
