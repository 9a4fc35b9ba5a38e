"""Host-side reading of an arena MJCF into the static arrays the jitted env needs.

An arena is an MJCF file that includes the robot (``<include file=".../waffle.xml"/>``)
and marks, by name:

- a ``box`` site ``start``: the robot's start region (its x-y extent; heading is random);
- one site ``target``, or several ``target0``, ``target1``, ...: the target location(s);
- obstacles: every geom of group 0 outside the robot. They must be boxes standing upright
  (rotated about z only): LiDAR, camera and crash detection all use them;
- optionally the floor: geoms of group 1 (seen by the camera only).
"""

from __future__ import annotations

import dataclasses
import os
import re

import mujoco
import numpy as np

ROBOT_BODY = "waffle"
ROBOT_JOINTS = ("base_x", "base_y", "base_yaw")
OBSTACLE_GROUP = 0
FLOOR_GROUP = 1


@dataclasses.dataclass(frozen=True, eq=False)
class ArenaSpec:
    """Everything static about one arena, as NumPy arrays (float32 unless noted)."""

    path: str
    model: mujoco.MjModel
    robot_body: int
    qpos_adr: np.ndarray  # [3] int, qpos addresses of x, y, yaw
    start_center: np.ndarray  # [2]
    start_half: np.ndarray  # [2]
    targets: np.ndarray  # [T, 2]
    lidar_offset: np.ndarray  # [3] in the robot frame
    camera_offset: np.ndarray  # [3] in the robot frame
    footprint_offset: np.ndarray  # [2] in the robot frame
    footprint_half: np.ndarray  # [2]
    obstacle_center: np.ndarray  # [K, 2]
    obstacle_half: np.ndarray  # [K, 2]
    obstacle_yaw: np.ndarray  # [K]
    geom_rgb: np.ndarray  # [ngeom, 3] colour the camera shades
    light_pos: np.ndarray  # [3]
    obstacle_groups: tuple  # mjx.ray geomgroup mask for the LiDAR
    visible_groups: tuple  # mjx.ray geomgroup mask for the camera

    @property
    def num_targets(self) -> int:
        return int(self.targets.shape[0])


def _fail(path, msg):
    raise ValueError(f"arena {path!r}: {msg}")


def _compile(path: str) -> mujoco.MjModel:
    if not os.path.isfile(path):
        raise ValueError(
            f"arena MJCF {path!r} does not exist; give a registered env name or the path of an arena MJCF file."
        )
    try:
        return mujoco.MjModel.from_xml_path(path)
    except Exception as e:  # mujoco raises a bare ValueError with its parser message
        raise ValueError(f"arena MJCF {path!r} could not be loaded: {e}") from None


def _site(model, name):
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    return None if sid < 0 else sid


def load_arena(path: str) -> ArenaSpec:
    """Compile and check an arena MJCF; errors name the file and what is missing."""
    path = os.path.abspath(path)
    model = _compile(path)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODY)
    if body < 0:
        _fail(path, f'no body named {ROBOT_BODY!r}; include the robot with <include file="waffle.xml"/>.')
    adr = []
    for j in ROBOT_JOINTS:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if jid < 0:
            _fail(path, f"the robot has no joint {j!r}; use the bundled waffle.xml.")
        adr.append(model.jnt_qposadr[jid])
    if model.nu != 3 or model.nv != 3:
        _fail(path, f"expected the robot's 3 planar joints and 3 actuators only, found nv={model.nv}, nu={model.nu}.")
    if model.nmat == 0:
        _fail(path, "declares no <material>; MJX ray casting needs at least one.")

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)

    start = _site(model, "start")
    if start is None:
        _fail(path, "no site named 'start' (a box site marking the robot's start region).")
    if model.site_type[start] != mujoco.mjtGeom.mjGEOM_BOX:
        _fail(path, "site 'start' must be of type box (its x-y half sizes give the region).")
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) or "" for i in range(model.nsite)]
    target_ids = [i for i, n in enumerate(names) if n == "target"]
    target_ids += sorted(
        (i for i, n in enumerate(names) if re.fullmatch(r"target\d+", n)), key=lambda i: int(names[i][6:])
    )
    if not target_ids:
        _fail(path, "no site named 'target' (or 'target0', 'target1', ...).")

    def robot_site(name):
        sid = _site(model, name)
        if sid is None or model.site_bodyid[sid] != body:
            _fail(path, f"the robot has no site {name!r}; use the bundled waffle.xml.")
        return sid

    lidar, camera, foot = (robot_site(n) for n in ("lidar", "camera", "footprint"))

    obstacles = [
        g for g in range(model.ngeom) if model.geom_group[g] == OBSTACLE_GROUP and model.geom_bodyid[g] != body
    ]
    if not obstacles:
        _fail(path, "has no obstacle geoms (group 0); walls are needed for LiDAR and crashes.")
    centers, halves, yaws = [], [], []
    for g in obstacles:
        gname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            _fail(
                path,
                f"obstacle geom {gname!r} is a {mujoco.mjtGeom(model.geom_type[g]).name[7:].lower()}; "
                "only boxes are allowed (MJX rays miss cylinders and crash checks use boxes).",
            )
        xmat = data.geom_xmat[g].reshape(3, 3)
        if abs(xmat[2, 2]) < 1 - 1e-6:
            _fail(path, f"obstacle geom {gname!r} is tilted; obstacles may only be rotated about z.")
        centers.append(data.geom_xpos[g][:2])
        halves.append(model.geom_size[g][:2])
        yaws.append(np.arctan2(xmat[1, 0], xmat[0, 0]))

    rgb = np.where(
        model.geom_matid[:, None] >= 0, model.mat_rgba[np.maximum(model.geom_matid, 0), :3], model.geom_rgba[:, :3]
    )
    light = data.light_xpos[0] if model.nlight else np.array([0.0, 0.0, 3.0])
    mask_obst = tuple(int(i == OBSTACLE_GROUP) for i in range(mujoco.mjNGROUP))
    mask_vis = tuple(int(i in (OBSTACLE_GROUP, FLOOR_GROUP)) for i in range(mujoco.mjNGROUP))
    f32 = lambda x: np.asarray(x, np.float32)
    return ArenaSpec(
        path=path,
        model=model,
        robot_body=body,
        qpos_adr=np.asarray(adr),
        start_center=f32(model.site_pos[start][:2]),
        start_half=f32(model.site_size[start][:2]),
        targets=f32([model.site_pos[i][:2] for i in target_ids]),
        lidar_offset=f32(model.site_pos[lidar]),
        camera_offset=f32(model.site_pos[camera]),
        footprint_offset=f32(model.site_pos[foot][:2]),
        footprint_half=f32(model.site_size[foot][:2]),
        obstacle_center=f32(centers),
        obstacle_half=f32(halves),
        obstacle_yaw=f32(yaws),
        geom_rgb=f32(rgb),
        light_pos=f32(light),
        obstacle_groups=mask_obst,
        visible_groups=mask_vis,
    )
