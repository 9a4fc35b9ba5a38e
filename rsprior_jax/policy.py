"""Run an exported policy on one observation at a time: what a ROS node on the robot calls.

>>> from rsprior_jax import policy
>>> pi = policy.load("env4_policy.npz")          # written by `python -m rsprior_jax export`
>>> a = pi.act(image, scan)                      # image [H, W, 3] uint8, scan [n_beams] metres
>>> v, w = pi.command(a)                         # m/s, rad/s for the base

Needs only NumPy, JAX and Flax (no MuJoCo, no environment): the State-Net and Q-Net are
rebuilt from the configuration stored in the file.

File format (``FORMAT``): one ``.npz`` archive, readable with ``numpy.load(path)`` and no
pickle. Entry ``"config.json"`` is a 0-d unicode array holding a JSON object (``format``, the
networks' static config, sensor shapes and ranges, the action table, the arena's targets,
the env and train configs, hyperparameters and provenance); every other entry is one
parameter array, named ``"state_net/<flax path>"`` or ``"q_net/<flax path>"`` with the Flax
variable path joined by ``/`` (e.g. ``q_net/params/hidden0/kernel``). A ``true_pose`` policy
has no ``state_net/`` entries.
"""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

from rsprior_jax.networks import QNet, StateNet, pose_features

# config.PREDATED_FIELDS["fusion"]: the fusion of a policy file written before the field existed (config is not
# imported here: it needs MuJoCo, which a policy does not).
PREDATED_FUSION = "concat"

FORMAT = "rsprior_jax.policy/1"
CONFIG_ENTRY = "config.json"
NETS = ("state_net", "q_net")


def save(path: str, config: dict, state_params, q_params) -> None:
    """Write a policy file (atomically). ``config`` must hold the keys ``Policy`` reads; see ``export``."""
    arrays = {CONFIG_ENTRY: np.array(json.dumps({**config, "format": FORMAT}))}
    for net, params in zip(NETS, (state_params, q_params)):
        for name, value in traverse_util.flatten_dict(params, sep="/").items():
            arrays[f"{net}/{name}"] = np.asarray(value)
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:  # a file object, so numpy does not append ".npz" to the name
        np.savez(f, **arrays)
    os.replace(tmp, path)


def load(path: str) -> "Policy":
    """Read a policy file written by ``save`` (``python -m rsprior_jax export``); ValueError if it is not one."""
    if not os.path.isfile(path):
        raise ValueError(f"policy file {path!r} does not exist.")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {k: archive[k] for k in archive.files}
        config = json.loads(str(arrays.pop(CONFIG_ENTRY)))
    except Exception:  # zip, npz, pickle and JSON errors alike mean "not a policy file"; their text would mislead
        raise ValueError(f"{path!r} is not a policy file (an .npz written by `python -m rsprior_jax export`).") \
            from None
    if not isinstance(config, dict) or "format" not in config:
        raise ValueError(f"{path!r} is not a policy file (an .npz written by `python -m rsprior_jax export`).")
    if config["format"] != FORMAT:
        raise ValueError(f"{path!r} has format {config['format']!r}; this version reads {FORMAT!r}.")
    params = {net: {} for net in NETS}
    for name, value in arrays.items():
        net, _, rest = name.partition("/")
        if net not in params:
            raise ValueError(f"policy file {path!r} has an unexpected entry {name!r}.")
        params[net][rest] = value
    return Policy(config, *(traverse_util.unflatten_dict(params[n], sep="/") for n in NETS), source=path)


class Policy:
    """A trained State-Net + Q-Net. ``act`` and ``state`` take one observation as NumPy arrays."""

    def __init__(self, config: dict, state_params, q_params, source: str = "<memory>"):
        self.config = config
        self.source = source
        try:
            self.representation = config["representation"]
            self.num_targets = int(config["num_targets"])
            self.camera_shape = tuple(config["camera_shape"])
            self.n_beams = int(config["n_beams"])
            self.lidar_min_range = float(config["lidar_min_range"])
            self.lidar_max_range = float(config["lidar_max_range"])
            self.action_table = tuple(tuple(a) for a in config["action_table"])
            # Fields of the State-Net added later are read from the stored train config; a file written before
            # one existed ran with the value it had then (0 for lidar_hidden, PREDATED_FUSION for fusion).
            train_config = config.get("train_config") or {}
            fusion = train_config.get("fusion", PREDATED_FUSION)
            self.state_net = StateNet(int(config["state_dim"]), config["modality"], int(config["hidden"]),
                                      self.lidar_max_range, fusion=fusion,
                                      lidar_hidden=int(train_config.get("lidar_hidden", 0)))
            self.q_net = QNet(int(config["num_actions"]), tuple(config["q_hidden"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"policy {source!r} has an incomplete config ({type(e).__name__}: {e}).") from None
        self.modality = config["modality"]
        self.multi = self.num_targets > 1
        self._params = (state_params, q_params)
        self._check_params()
        self._features = jax.jit(self._features_fn)
        self._q = jax.jit(self._q_fn)

    def _features_fn(self, state_params, camera, lidar, target, pose):
        if self.representation == "true_pose":
            return pose_features(pose)
        return self.state_net.apply(state_params, camera, lidar, target)

    def _q_fn(self, params, camera, lidar, target, pose):
        return self.q_net.apply(params[1], self._features_fn(params[0], camera, lidar, target, pose), target)

    def _check_params(self):
        """The stored arrays must be exactly the parameters the config's networks expect."""
        cam = jax.ShapeDtypeStruct((1, *self.camera_shape), jnp.uint8)
        lidar = jax.ShapeDtypeStruct((1, self.n_beams), jnp.float32)
        tgt = jax.ShapeDtypeStruct((1, 2), jnp.float32) if self.multi else None
        key = jax.random.PRNGKey(0)
        s_shapes = ({} if self.representation == "true_pose"
                    else jax.eval_shape(self.state_net.init, key, cam, lidar, tgt))
        n = 4 if self.representation == "true_pose" else self.state_net.state_dim
        q_shapes = jax.eval_shape(self.q_net.init, key, jax.ShapeDtypeStruct((1, n), jnp.float32), tgt)
        for net, expected, got in zip(NETS, (s_shapes, q_shapes), self._params):
            expected = {k: v.shape for k, v in traverse_util.flatten_dict(expected, sep="/").items()}
            got = {k: np.shape(v) for k, v in traverse_util.flatten_dict(got, sep="/").items()}
            if expected != got:
                diff = sorted(set(expected.items()) ^ set(got.items()))
                raise ValueError(f"policy {self.source!r}: the {net} parameters do not match its config "
                                 f"(first difference: {diff[0][0]!r}).")

    def _inputs(self, image, scan, target, pose):
        """Validated single observation -> batched arrays of one."""
        rep = self.representation
        needs_camera = rep != "true_pose" and "camera" in self.modality
        needs_lidar = rep != "true_pose" and "lidar" in self.modality
        if image is None:
            if needs_camera:
                raise ValueError(f"image is required: a uint8 array of shape {self.camera_shape} (H, W, RGB).")
            image = np.zeros(self.camera_shape, np.uint8)
        image = np.asarray(image)
        if image.shape != self.camera_shape or image.dtype != np.uint8:
            raise ValueError(f"image must be a uint8 array of shape {self.camera_shape} (H, W, RGB); "
                             f"got {image.dtype} {image.shape}.")
        if scan is None:
            if needs_lidar:
                raise ValueError(f"scan is required: a float array of shape ({self.n_beams},) in metres.")
            scan = np.full(self.n_beams, self.lidar_max_range, np.float32)
        scan = np.asarray(scan)
        if scan.shape != (self.n_beams,) or not np.issubdtype(scan.dtype, np.floating):
            raise ValueError(f"scan must be a float array of shape ({self.n_beams},) in metres (beam 0 forward, "
                             f"counter-clockwise); got {scan.dtype} {scan.shape}.")
        # A real LiDAR reports inf/NaN for no return; the simulator reads the maximum range there.
        scan = np.clip(np.where(np.isfinite(scan), scan, self.lidar_max_range), self.lidar_min_range,
                       self.lidar_max_range).astype(np.float32)
        if self.multi:
            target = self._vector("target", target, 2, "the goal's (x, y) in metres, arena frame")
        elif target is not None:
            raise ValueError("this policy was trained in a single-target arena; pass target=None.")
        if rep == "true_pose":
            pose = self._vector("pose", pose, 3, "(x, y, theta) in metres and radians, arena frame")
        else:
            pose = np.zeros(3, np.float32)
        return image[None], scan[None], None if target is None else target[None], pose[None]

    @staticmethod
    def _vector(name, value, size, meaning):
        if value is None:
            raise ValueError(f"{name} is required for this policy: {size} numbers, {meaning}.")
        value = np.asarray(value)
        if value.shape != (size,) or not np.issubdtype(value.dtype, np.number) or not np.all(np.isfinite(value)):
            raise ValueError(f"{name} must be {size} finite numbers, {meaning}; got {value.dtype} {value.shape}.")
        return value.astype(np.float32)

    def state(self, image, scan, target=None, pose=None) -> np.ndarray:
        """The Q-Net's input state [n] float32 (for true_pose: x, y, cos theta, sin theta)."""
        return np.asarray(self._features(self._params[0], *self._inputs(image, scan, target, pose)))[0]

    def q_values(self, image, scan, target=None, pose=None) -> np.ndarray:
        """Q-values [num_actions] float32 of one observation."""
        return np.asarray(self._q(self._params, *self._inputs(image, scan, target, pose)))[0]

    def act(self, image, scan, target=None, pose=None) -> int:
        """Greedy action of one observation: 0 forward, 1 turn right, 2 turn left.

        image [H, W, 3] uint8; scan [n_beams] metres (non-finite -> max range); target (x, y)
        for multi-target policies; pose (x, y, theta) for true_pose policies only.
        """
        return int(np.argmax(self.q_values(image, scan, target, pose)))

    def command(self, action: int) -> tuple[float, float]:
        """The base velocity (v [m/s], w [rad/s]) the action stands for."""
        if not 0 <= int(action) < len(self.action_table):
            raise ValueError(f"action {action!r} is invalid; use 0 ... {len(self.action_table) - 1}.")
        v, w = self.action_table[int(action)]
        return float(v), float(w)
