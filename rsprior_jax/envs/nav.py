"""The navigation environment: one robot in one arena, pure ``reset`` / ``step``.

Single-environment functions, batched with ``jax.vmap``. ``step`` auto-resets: after a
terminal or truncated step, ``state.obs`` is the first observation of the next episode,
while ``state.next_obs`` keeps the observation the action actually led to (for replay).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rsprior_jax.envs.rewards import REWARD_KINDS, shaped_reward
from rsprior_jax.sim import on_device, robot, sensors
from rsprior_jax.sim.arena import ArenaSpec
from rsprior_jax.sim.physics import BACKENDS, PlanarBase


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static environment settings (hashable)."""

    n_beams: int = 360
    """LiDAR beams over 360 degrees (beam 0 forward, counter-clockwise)."""
    lidar_noise_std: float = 0.0
    """Std [m] of Gaussian noise added to every LiDAR range."""
    camera_width: int = 32
    camera_height: int = 24
    camera_fov: float = 60.0
    """Horizontal field of view [deg]."""
    reward: str = "distance"
    """'distance' or 'orientation' shaping."""
    r_reached: float = 20.0
    r_crashed: float = -50.0
    eta_distance: float = 0.15
    """eta_1 [1/m] of 1 - exp(eta_1 * d)."""
    eta_orientation: float = 0.3
    """eta_2 [1/rad] of 1 - exp(eta_2 * |theta|)."""
    reach_distance: float = 0.2
    """d_min [m]: the target is reached when the robot's axle centre is this close."""
    max_steps: int = 200
    """Episode step limit (a truncation, not a terminal state)."""
    substeps: int = 4
    """Physics substeps per control step; control period = substeps * MJCF timestep (0.05 s)."""
    physics: str = "kinematic"
    """'kinematic' (closed-form planar base, default) or 'mjx' (mjx.step per substep)."""
    crash_margin: float = 0.01
    """A crash is a footprint within this distance [m] of an obstacle."""
    start_yaw_range: float = math.pi
    """Start heading uniform in [-range, range] rad."""
    action_table: tuple = robot.DEFAULT_ACTION_TABLE
    """(v [m/s], w [rad/s]) per discrete action: forward, turn right, turn left."""
    raycast: str = "boxes"
    """LiDAR and camera ray cast: 'boxes' (the arena's planes and boxes tested directly, default)
    or 'mjx' (``mjx.ray``, the reference); the same ranges and images (tested on every arena)."""

    def validate(self):
        def bad(field, value, allowed):
            raise ValueError(f"env option {field}={value!r} is invalid; {allowed}.")

        for f in ("n_beams", "camera_width", "camera_height", "max_steps", "substeps"):
            v = getattr(self, f)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                bad(f, v, "it must be a positive integer")
        if not 0 < self.camera_fov < 180:
            bad("camera_fov", self.camera_fov, "it must be in (0, 180) degrees")
        if self.reward not in REWARD_KINDS:
            bad("reward", self.reward, f"use one of {REWARD_KINDS}")
        if self.physics not in BACKENDS:
            bad("physics", self.physics, f"use one of {BACKENDS}")
        if self.raycast not in sensors.RAYCASTS:
            bad("raycast", self.raycast, f"use one of {sensors.RAYCASTS}")
        for f in (
            "lidar_noise_std",
            "crash_margin",
            "reach_distance",
            "eta_distance",
            "eta_orientation",
            "start_yaw_range",
        ):
            if not float(getattr(self, f)) >= 0:
                bad(f, getattr(self, f), "it must be >= 0")
        if len(self.action_table) != robot.NUM_ACTIONS:
            bad("action_table", self.action_table, f"it needs {robot.NUM_ACTIONS} (v, w) pairs")


@struct.dataclass
class EnvState:
    """One environment. Shapes are per environment (vmap adds a leading batch axis)."""

    qpos: jax.Array  # [3] x, y, yaw
    qvel: jax.Array  # [3]
    target: jax.Array  # [2]
    obs: dict  # camera [H, W, 3] uint8, lidar [n_beams] float32: what the agent acts on next
    next_obs: dict  # the observation the last action led to (before any auto-reset)
    reward: jax.Array  # [] float32, reward of the last transition
    terminated: jax.Array  # [] bool, last transition reached the target or crashed
    truncated: jax.Array  # [] bool, last transition hit the step limit (not terminal)
    step_count: jax.Array  # [] int32, steps taken in the current episode
    lights_off: jax.Array  # [] bool, camera dark while set
    key: jax.Array
    info: dict  # ground truth, never a State-Net input (see NavEnv.step)


class NavEnv:
    """Navigation in one arena. ``reset(key)`` and ``step(state, action)`` are pure."""

    def __init__(self, name: str, spec: ArenaSpec, config: EnvConfig):
        config.validate()
        self.name = name
        self.spec = spec
        self.config = config
        self.physics = PlanarBase(spec, config.substeps, config.physics)
        self.scene = sensors.RayScene(spec, config.raycast)
        self._beams = on_device(sensors.lidar_directions(config.n_beams), np.float32)
        self._pixels = on_device(
            sensors.camera_directions(config.camera_width, config.camera_height, config.camera_fov), np.float32)
        self._targets = on_device(spec.targets, np.float32)

    @property
    def num_actions(self) -> int:
        return robot.NUM_ACTIONS

    @property
    def num_targets(self) -> int:
        return self.spec.num_targets

    @property
    def control_period(self) -> float:
        return self.physics.control_period

    def observation_spec(self) -> dict:
        c = self.config
        return {
            "camera": jax.ShapeDtypeStruct((c.camera_height, c.camera_width, 3), jnp.uint8),
            "lidar": jax.ShapeDtypeStruct((c.n_beams,), jnp.float32),
        }

    def observe(self, pose, lights_off, key):
        c = self.config
        return {
            "camera": sensors.camera_image(self.scene, pose, self._pixels, c.camera_width, c.camera_height, lights_off),
            "lidar": sensors.lidar_ranges(self.scene, pose, self._beams, key, c.lidar_noise_std),
        }

    def _geometry(self, pose, target):
        delta = target - pose[:2]
        distance = jnp.linalg.norm(delta)
        bearing = jnp.arctan2(delta[1], delta[0])
        heading_error = jnp.mod(bearing - pose[2] + jnp.pi, 2 * jnp.pi) - jnp.pi
        return distance, heading_error

    def _start(self, key, lights_off):
        """A new episode's state without its observation -> (state, observation key)."""
        k_pos, k_yaw, k_target, k_obs, k_next = jax.random.split(key, 5)
        xy = self.spec.start_center + self.spec.start_half * jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0)
        yaw = self.config.start_yaw_range * jax.random.uniform(k_yaw, (), minval=-1.0, maxval=1.0)
        qpos = jnp.concatenate([xy, yaw[None]]).astype(jnp.float32)
        target = self._targets[jax.random.randint(k_target, (), 0, self.num_targets)]
        lights_off = jnp.asarray(lights_off, bool)
        distance, heading_error = self._geometry(qpos, target)
        false = jnp.zeros((), bool)
        info = {
            "pose": qpos,
            "next_pose": qpos,
            "target": target,
            "distance": distance,
            "heading_error": heading_error,
            "crashed": false,
            "reached": false,
            "episode_return": jnp.zeros((), jnp.float32),
            "episode_length": jnp.zeros((), jnp.int32),
        }
        blank = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), self.observation_spec())
        state = EnvState(
            qpos=qpos,
            qvel=jnp.zeros(3, jnp.float32),
            target=target,
            obs=blank,
            next_obs=blank,
            reward=jnp.zeros((), jnp.float32),
            terminated=false,
            truncated=false,
            step_count=jnp.zeros((), jnp.int32),
            lights_off=lights_off,
            key=k_next,
            info=info,
        )
        return state, k_obs

    def reset(self, key, lights_off=False) -> EnvState:
        state, k_obs = self._start(key, lights_off)
        obs = self.observe(state.qpos, state.lights_off, k_obs)
        return state.replace(obs=obs, next_obs=obs)

    def _advance(self, state: EnvState, action):
        """The step without the next episode's first observation.

        -> (stepped: the transition's state, obs = next_obs; restarted: the next episode's start
        with ``obs`` still to be observed at ``restarted.qpos`` with key ``k_reset_obs``; done).
        """
        c = self.config
        key, k_obs, k_reset = jax.random.split(state.key, 3)
        v, w = robot.action_command(action, c.action_table)
        qpos, qvel = self.physics.step(state.qpos, state.qvel, v, w)
        qpos = qpos.at[2].set(jnp.mod(qpos[2] + jnp.pi, 2 * jnp.pi) - jnp.pi)
        distance, heading_error = self._geometry(qpos, state.target)
        crashed = sensors.footprint_crash(self.spec, qpos, c.crash_margin)
        reached = (distance <= c.reach_distance) & ~crashed
        reward = shaped_reward(
            c.reward,
            distance,
            heading_error,
            reached,
            crashed,
            c.r_reached,
            c.r_crashed,
            c.eta_distance,
            c.eta_orientation,
        )
        terminated = crashed | reached
        step_count = state.step_count + 1
        truncated = (step_count >= c.max_steps) & ~terminated
        next_obs = self.observe(qpos, state.lights_off, k_obs)
        # step_count == 0: first step of an episode (after reset or auto-reset), whose info
        # still holds the previous episode's final return.
        ep_return = jnp.where(state.step_count == 0, 0.0, state.info["episode_return"]) + reward

        stepped = state.replace(
            qpos=qpos,
            qvel=qvel,
            obs=next_obs,
            next_obs=next_obs,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            step_count=step_count,
            key=key,
            info={
                "pose": qpos,
                "next_pose": qpos,
                "target": state.target,
                "distance": distance,
                "heading_error": heading_error,
                "crashed": crashed,
                "reached": reached,
                "episode_return": ep_return,
                "episode_length": step_count,
            },
        )
        fresh, k_reset_obs = self._start(k_reset, state.lights_off)
        restarted = stepped.replace(
            qpos=fresh.qpos,
            qvel=fresh.qvel,
            target=fresh.target,
            step_count=fresh.step_count,
            key=key,
            info={
                **stepped.info,
                "pose": fresh.info["pose"],
                "target": fresh.target,
                "distance": fresh.info["distance"],
                "heading_error": fresh.info["heading_error"],
            },
        )
        return stepped, restarted, k_reset_obs, terminated | truncated

    @staticmethod
    def _select(done, restarted, stepped):
        return jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), restarted, stepped)

    def step(self, state: EnvState, action) -> EnvState:
        """Apply `action` [] int32, then auto-reset if the episode ended.

        ``info`` after a step: ``next_pose`` is the pose the action led to; ``crashed``,
        ``reached``, ``episode_return`` and ``episode_length`` describe that transition and
        its episode so far; ``pose``, ``target``, ``distance`` and ``heading_error`` describe
        the state of ``obs`` (the new episode's start after a reset).
        """
        stepped, restarted, k_obs, done = self._advance(state, action)
        restarted = restarted.replace(obs=self.observe(restarted.qpos, restarted.lights_off, k_obs))
        return self._select(done, restarted, stepped)

    def step_batch(self, states: EnvState, actions, reset_fraction: float = 1 / 16) -> EnvState:
        """``jax.vmap(step)`` over a batch [N], observing the next episodes' starts only where one began.

        Under ``vmap``, ``step`` observes every env twice (the action's result and a fresh
        start, kept only where the episode ended). Here the fresh starts are observed for at
        most ``ceil(reset_fraction * N)`` envs gathered by ``jnp.nonzero``; if more episodes
        ended in this step, all N are observed. Same result as ``jax.vmap(step)``.
        """
        n = actions.shape[0]
        m = max(1, min(n, math.ceil(reset_fraction * n)))
        stepped, restarted, k_obs, done = jax.vmap(self._advance)(states, actions)
        observe = jax.vmap(self.observe)

        def few(_):
            (idx,) = jnp.nonzero(done, size=m, fill_value=n)  # n: out of range, dropped on scatter
            safe = jnp.minimum(idx, n - 1)  # padding gathers a real env; its result is dropped
            sub = observe(restarted.qpos[safe], restarted.lights_off[safe], k_obs[safe])
            return jax.tree_util.tree_map(lambda full, part: full.at[idx].set(part, mode="drop"), stepped.obs, sub)

        def every(_):
            return observe(restarted.qpos, restarted.lights_off, k_obs)

        obs = jax.lax.cond(jnp.sum(done) <= m, few, every, None)
        return jax.vmap(self._select)(done, restarted.replace(obs=obs), stepped)
