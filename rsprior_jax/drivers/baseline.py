"""Sequential baseline: one environment, CPU MuJoCo, Python loops over beams and pixels.

``SequentialNavEnv`` reproduces ``NavEnv`` (``rsprior_jax.envs.nav``) the way a classic,
non-batched simulator would run it, and is what the batched JAX env is benchmarked against:

- physics: ``mujoco.mj_step`` per substep on ``MjData``, with the ctrl rule of the
  ``PlanarBase`` mjx backend (ctrl = clip([v cos yaw, v sin yaw, w]) recomputed every
  substep); the ``physics`` option is ignored (the kinematic backend is the same motion);
- LiDAR and camera: one ``mujoco.mj_ray`` call per beam and per pixel, with the same
  geomgroup masks, robot-body exclusion and shading rule as ``rsprior_jax.sim.sensors``;
- the action table (``robot.action_command``), the crash test (``sensors.footprint_crash``)
  and the reward (``envs.rewards.shaped_reward``) are the core's own functions, jitted once
  and called per step, so the baseline cannot drift from the env it is measured against.

Random draws (start pose, target, LiDAR noise) use a NumPy generator, so episodes are not
the same as the JAX env's for a given seed; everything deterministic matches (tested).
Unlike ``NavEnv.step``, which computes the reset observation for every step under vmap,
this env observes the next episode's start only when an episode ends.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from rsprior_jax import envs
from rsprior_jax.envs.rewards import shaped_reward
from rsprior_jax.sim import robot, sensors
from rsprior_jax.sim.arena import load_arena


def _rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def action_commands(action_table) -> np.ndarray:
    """[A, 2] (v, w) per action after the wheel-speed limits (``robot.action_command`` of every action)."""
    command = jax.vmap(lambda a: jnp.stack(robot.action_command(a, action_table)))
    return np.asarray(command(jnp.arange(len(action_table))), np.float64)


def transition_judge(spec, config):
    """Jitted ``(pose [3], distance, heading_error) -> (crashed, reached, reward)``: ``NavEnv.step``'s rule."""
    c = config

    def judge(pose, distance, heading_error):
        crashed = sensors.footprint_crash(spec, pose, c.crash_margin)
        reached = (distance <= c.reach_distance) & ~crashed
        reward = shaped_reward(c.reward, distance, heading_error, reached, crashed, c.r_reached, c.r_crashed,
                               c.eta_distance, c.eta_orientation)
        return crashed, reached, reward

    return jax.jit(judge)


class SequentialNavEnv:
    """One ``NavEnv``-equivalent environment stepped on the CPU, Gymnasium-style API."""

    def __init__(self, name_or_path: str = "env1", **overrides):
        self.config = c = envs.env_config(**overrides)
        self.spec = spec = load_arena(envs.arena_path(name_or_path))
        if list(spec.qpos_adr) != [0, 1, 2]:
            raise ValueError(f"arena {spec.path!r}: the robot's joints must be the model's only joints.")
        self.name = name_or_path
        self.model = m = spec.model
        self.data = mujoco.MjData(m)
        mujoco.mj_forward(m, self.data)
        self.ctrl_low, self.ctrl_high = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        self.commands = action_commands(c.action_table)
        self._judge = transition_judge(spec, c)
        self._beams = sensors.lidar_directions(c.n_beams).astype(np.float64)
        self._pixels = sensors.camera_directions(c.camera_width, c.camera_height, c.camera_fov).astype(np.float64)
        self._lidar_groups = np.asarray(spec.obstacle_groups, np.uint8)
        self._camera_groups = np.asarray(spec.visible_groups, np.uint8)
        # Shading tables from the static arena (the last row stands for "no hit").
        d = self.data
        self._geom_rgb = np.concatenate([spec.geom_rgb, [sensors.BACKGROUND_RGB]]).astype(np.float64)
        self._geom_type = np.concatenate([m.geom_type, [-1]])
        self._geom_pos = np.concatenate([d.geom_xpos, [[0.0, 0.0, 0.0]]])
        self._geom_mat = np.concatenate([d.geom_xmat.reshape(-1, 3, 3), [np.eye(3)]])
        self._geom_size = np.concatenate([m.geom_size, [[1.0, 1.0, 1.0]]])
        self._light_pos = spec.light_pos.astype(np.float64)
        self._geomid = np.zeros(1, np.int32)
        self.rng = np.random.default_rng()
        self.qpos = np.zeros(3)
        self.qvel = np.zeros(3)
        self.target = spec.targets[0].astype(np.float64)
        self.step_count = 0
        self.episode_return = 0.0
        self.lights_off = False

    @property
    def num_actions(self) -> int:
        return robot.NUM_ACTIONS

    # --- sensors ---------------------------------------------------------------------
    def _cast(self, origin, dirs, groups):
        """One ``mj_ray`` per direction -> (dist [R], geom [R]); no hit: (-1, -1)."""
        m, d, gid, body = self.model, self.data, self._geomid, self.spec.robot_body
        dist = np.empty(len(dirs))
        geom = np.empty(len(dirs), np.int64)
        for i, vec in enumerate(dirs):
            dist[i] = mujoco.mj_ray(m, d, origin, vec, groups, 1, body, gid)
            geom[i] = gid[0]
        return dist, geom

    def lidar(self, pose) -> np.ndarray:
        rot = _rot_z(pose[2])
        origin = np.array([pose[0], pose[1], 0.0]) + rot @ self.spec.lidar_offset
        dirs2 = self._beams @ rot[:2, :2].T
        dirs = np.concatenate([dirs2, np.zeros((len(dirs2), 1))], -1)
        dist, _ = self._cast(origin, dirs, self._lidar_groups)
        dist = np.where(dist < 0, sensors.LIDAR_MAX_RANGE, dist)
        if self.config.lidar_noise_std > 0:
            dist = dist + self.config.lidar_noise_std * self.rng.standard_normal(dist.shape)
        return np.clip(dist, sensors.LIDAR_MIN_RANGE, sensors.LIDAR_MAX_RANGE).astype(np.float32)

    def _normal(self, geom, point, dirs):
        """NumPy ``RayScene.normal``: surface normal [R, 3] facing the ray."""
        rot = self._geom_mat[geom]
        local = np.einsum("rji,rj->ri", rot, point - self._geom_pos[geom])
        face = np.argmax(np.abs(local) / self._geom_size[geom], axis=-1)
        box_n = np.eye(3)[face] * np.sign(np.take_along_axis(local, face[:, None], -1))
        t = self._geom_type[geom][:, None]
        n_local = np.where(t == int(mujoco.mjtGeom.mjGEOM_BOX), box_n,
                           np.where(t == int(mujoco.mjtGeom.mjGEOM_SPHERE), local, np.array([0.0, 0.0, 1.0])))
        n = np.einsum("rij,rj->ri", rot, n_local)
        n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
        return np.where(np.sum(n * dirs, -1, keepdims=True) > 0, -n, n)

    def camera(self, pose, lights_off=False) -> np.ndarray:
        c = self.config
        rot = _rot_z(pose[2])
        origin = np.array([pose[0], pose[1], 0.0]) + rot @ self.spec.camera_offset
        dirs = self._pixels @ rot.T
        dist, geom = self._cast(origin, dirs, self._camera_groups)
        hit = geom >= 0
        geom = np.where(hit, geom, len(self._geom_rgb) - 1)
        point = origin + np.maximum(dist, 0)[:, None] * dirs
        n = self._normal(geom, point, dirs)
        to_light = self._light_pos - point
        to_light = to_light / np.maximum(np.linalg.norm(to_light, axis=-1, keepdims=True), 1e-9)
        diffuse = np.clip(np.sum(n * to_light, -1), 0.0, 1.0)
        light = np.where(hit, sensors.AMBIENT + (1 - sensors.AMBIENT) * diffuse, 1.0)
        if lights_off:
            light = np.full_like(light, sensors.DARK_LEVEL)
        rgb = self._geom_rgb[geom] * light[:, None]
        img = np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)
        return img.reshape(c.camera_height, c.camera_width, 3)

    def observe(self, pose, lights_off=False) -> dict:
        return {"camera": self.camera(pose, lights_off), "lidar": self.lidar(pose)}

    # --- physics ---------------------------------------------------------------------
    def physics_step(self, qpos, qvel, v, w):
        """One control period of ``mj_step`` substeps under (v, w); returns (qpos, qvel)."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        for _ in range(self.config.substeps):
            yaw = d.qpos[2]
            d.ctrl[:] = np.clip([v * np.cos(yaw), v * np.sin(yaw), w], self.ctrl_low, self.ctrl_high)
            mujoco.mj_step(m, d)
        return d.qpos.copy(), d.qvel.copy()

    def _geometry(self, pose):
        delta = self.target - pose[:2]
        distance = float(np.hypot(delta[0], delta[1]))
        heading_error = float(np.mod(np.arctan2(delta[1], delta[0]) - pose[2] + np.pi, 2 * np.pi) - np.pi)
        return distance, heading_error

    # --- episode API -----------------------------------------------------------------
    def set_state(self, qpos, qvel=None, target=None, lights_off=None):
        """Place the robot (for tests and comparisons); keeps the episode counters."""
        self.qpos = np.asarray(qpos, np.float64).copy()
        self.qvel = np.zeros(3) if qvel is None else np.asarray(qvel, np.float64).copy()
        if target is not None:
            self.target = np.asarray(target, np.float64).copy()
        if lights_off is not None:
            self.lights_off = bool(lights_off)

    def _start(self):
        spec, c = self.spec, self.config
        xy = spec.start_center + spec.start_half * self.rng.uniform(-1.0, 1.0, 2)
        yaw = c.start_yaw_range * self.rng.uniform(-1.0, 1.0)
        self.qpos = np.array([xy[0], xy[1], yaw])
        self.qvel = np.zeros(3)
        self.target = spec.targets[self.rng.integers(spec.num_targets)].astype(np.float64)
        self.step_count = 0
        self.episode_return = 0.0
        return self.observe(self.qpos, self.lights_off)

    def reset(self, seed=None, lights_off=False):
        """Start an episode; returns (obs, info)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.lights_off = bool(lights_off)
        obs = self._start()
        distance, heading_error = self._geometry(self.qpos)
        return obs, {"pose": self.qpos.copy(), "target": self.target.copy(), "distance": distance,
                     "heading_error": heading_error}

    def step(self, action):
        """Apply `action`; returns (obs, reward, terminated, truncated, info).

        On an episode end, ``obs`` is the next episode's first observation (auto-reset, as
        ``NavEnv.step``'s ``state.obs``) and ``info["next_obs"]`` the one the action led to.
        """
        c = self.config
        v, w = self.commands[int(action)]
        qpos, qvel = self.physics_step(self.qpos, self.qvel, v, w)
        qpos[2] = np.mod(qpos[2] + np.pi, 2 * np.pi) - np.pi
        self.qpos, self.qvel = qpos, qvel
        distance, heading_error = self._geometry(qpos)
        crashed, reached, reward = (x.item() for x in jax.device_get(
            self._judge(qpos.astype(np.float32), np.float32(distance), np.float32(heading_error))))
        terminated = crashed or reached
        self.step_count += 1
        self.episode_return += reward
        truncated = self.step_count >= c.max_steps and not terminated
        next_obs = self.observe(qpos, self.lights_off)
        info = {"next_pose": qpos.copy(), "crashed": crashed, "reached": reached,
                "episode_return": self.episode_return, "episode_length": self.step_count,
                "next_obs": next_obs}
        obs = self._start() if terminated or truncated else next_obs
        distance, heading_error = self._geometry(self.qpos)
        info.update(pose=self.qpos.copy(), target=self.target.copy(), distance=distance, heading_error=heading_error)
        return obs, reward, terminated, truncated, info


def run_sequential(env: SequentialNavEnv, policy_fn, steps: int, seed: int = 0) -> float:
    """Reset, then `steps` Python steps with ``action = policy_fn(obs)``; returns steps/s.

    The reset is not timed; the policy call is (a sequential "with nets" variant passes a
    network's forward pass as `policy_fn`).
    """
    obs, _ = env.reset(seed)
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(policy_fn(obs))
    return steps / (time.perf_counter() - start)


class SequentialLearner:
    """The training loop the classic way, for the benchmark's baseline.

    One ``SequentialNavEnv`` (CPU MuJoCo, Python loops over beams and pixels), a NumPy
    replay, and the trainer's State-Net, Q-Net and State-Net loss (``make_train(config)``)
    with its default hyperparameters (or ``hypers``): per env step one jitted forward pass for the
    epsilon-greedy action, and jitted DDQN updates (``ddqn.double_q_target``, ``ddqn.td_loss``)
    on minibatches gathered from the NumPy replay at the trainer's ratio (``updates_per_step``
    per ``num_envs`` transitions). The State-Net update (``state_update_steps`` jitted steps
    of the trainer's ``state_loss`` on consecutive replay pairs) is timed apart by
    :meth:`time_state_update` and amortised by the caller at the trainer's schedule.
    """

    def __init__(self, config, seed: int = 0, hypers: dict | None = None):
        import optax

        from rsprior_jax import ddqn
        from rsprior_jax import config as C
        from rsprior_jax.train import make_train

        self.config, self.env = config, SequentialNavEnv(config.env, **dict(config.env_overrides))
        self.rng = np.random.default_rng(seed)
        obs, _ = self.env.reset(seed=seed)
        trainer = make_train(config.replace(num_seeds=1))
        state_net, q_net, state_loss = trainer.state_net, trainer.q_net, trainer.state_loss
        k_s, k_q = jax.random.split(jax.random.PRNGKey(seed))
        cam, lid = obs["camera"][None], obs["lidar"][None]
        self.s_params = state_net.init(k_s, cam, lid)
        self.q_params = q_net.init(k_q, state_net.apply(self.s_params, cam, lid))
        self.q_target = self.q_params
        h = C.hypers() if hypers is None else hypers  # default: the trainer's defaults
        adam = lambda lr: optax.chain(optax.clip_by_global_norm(10.0), optax.adam(float(lr)))  # as the trainer's
        q_tx, s_tx = adam(h["lr_q"]), adam(h["lr_state"])
        self.q_opt, self.s_opt = q_tx.init(self.q_params), s_tx.init(self.s_params)
        cap = config.buffer_capacity
        self.replay = {"camera": np.zeros((cap, *cam.shape[1:]), np.uint8),
                       "lidar": np.zeros((cap, lid.shape[1]), np.float32),
                       "next_camera": np.zeros((cap, *cam.shape[1:]), np.uint8),
                       "next_lidar": np.zeros((cap, lid.shape[1]), np.float32), "action": np.zeros(cap, np.int32),
                       "reward": np.zeros(cap, np.float32), "terminated": np.zeros(cap, bool),
                       "truncated": np.zeros(cap, bool), "target": np.zeros((cap, 2), np.float32)}
        self.size = self.head = self.updates = 0
        self.owed = 0.0
        self.obs, self.episode_lengths = obs, []

        @jax.jit
        def act(s_params, q_params, camera, lidar):
            return q_net.apply(q_params, state_net.apply(s_params, camera, lidar))[0]

        @jax.jit
        def q_update(q_params, q_target, q_opt, s_params, b):
            def loss_fn(p):
                s = state_net.apply(s_params, b["camera"], b["lidar"])
                s2 = state_net.apply(s_params, b["next_camera"], b["next_lidar"])
                target = ddqn.double_q_target(jax.lax.stop_gradient(q_net.apply(p, s2)), q_net.apply(q_target, s2),
                                              b["reward"], b["terminated"], h["gamma"])
                return ddqn.td_loss(q_net.apply(p, s), b["action"], target, h["huber_delta"])[0]
            grads = jax.grad(loss_fn)(q_params)
            updates, q_opt = q_tx.update(grads, q_opt, q_params)
            return optax.apply_updates(q_params, updates), q_opt

        def as_transitions(b):
            """NumPy replay rows -> the trainer's transition layout (what ``state_loss`` reads)."""
            return {"obs": {"camera": b["camera"], "lidar": b["lidar"]},
                    "next_obs": {"camera": b["next_camera"], "lidar": b["next_lidar"]},
                    **{k: b[k] for k in ("action", "reward", "terminated", "truncated", "target")}}

        @jax.jit
        def s_update(s_params, s_opt, first, second):
            batch = (as_transitions(first), as_transitions(second))
            grads = jax.grad(lambda p: state_loss(p, batch, h)[0])(s_params)
            updates, s_opt = s_tx.update(grads, s_opt, s_params)
            return optax.apply_updates(s_params, updates), s_opt

        self._act, self._q_update, self._s_update = act, q_update, s_update

    def _batch(self, idx):
        return {k: v[idx] for k, v in self.replay.items()}

    def step(self, eps: float = 0.1):
        """One env step: act, simulate, store, and the DDQN updates it is owed once a batch is stored."""
        q = np.asarray(self._act(self.s_params, self.q_params, self.obs["camera"][None], self.obs["lidar"][None]))
        action = int(self.rng.integers(len(q))) if self.rng.random() < eps else int(np.argmax(q))
        target = self.env.target.copy()  # the episode's target (a reset in the step draws the next one)
        obs, reward, terminated, truncated, info = self.env.step(action)
        h = self.head
        next_obs = info["next_obs"]
        for k, v in (("camera", self.obs["camera"]), ("lidar", self.obs["lidar"]),
                     ("next_camera", next_obs["camera"]), ("next_lidar", next_obs["lidar"]), ("action", action),
                     ("reward", reward), ("terminated", terminated), ("truncated", truncated),
                     ("target", target)):
            self.replay[k][h] = v
        self.head, self.size = (h + 1) % self.config.buffer_capacity, min(self.size + 1, self.config.buffer_capacity)
        if terminated or truncated:
            self.episode_lengths.append(info["episode_length"])
        self.obs = obs
        if self.size >= self.config.batch_size:
            # The trainer does updates_per_step updates per lockstep step of num_envs transitions:
            # the same number of updates per transition here.
            self.owed += self.config.updates_per_step / self.config.num_envs
            while self.owed >= 1.0:
                self.owed -= 1.0
                b = self._batch(self.rng.integers(self.size, size=self.config.batch_size))
                self.q_params, self.q_opt = self._q_update(self.q_params, self.q_target, self.q_opt, self.s_params, b)
                self.updates += 1
                if self.updates % self.config.target_period == 0:
                    self.q_target = self.q_params
        jax.block_until_ready(self.q_params)

    def time_state_update(self) -> float:
        """Seconds for one State-Net update (``state_update_steps`` prior-loss steps) on the replay."""
        n, B = self.size, min(self.config.state_batch_size, max(self.size - 1, 1))
        idx = self.rng.integers(max(n - 1, 1), size=B)
        first, second = self._batch(idx), self._batch(idx + 1)
        # The first call compiles; it is not timed.
        self.s_params, self.s_opt = jax.block_until_ready(self._s_update(self.s_params, self.s_opt, first, second))
        start = time.perf_counter()
        for _ in range(self.config.state_update_steps):
            idx = self.rng.integers(max(n - 1, 1), size=B)
            first, second = self._batch(idx), self._batch(idx + 1)
            self.s_params, self.s_opt = self._s_update(self.s_params, self.s_opt, first, second)
        jax.block_until_ready(self.s_params)
        return time.perf_counter() - start
