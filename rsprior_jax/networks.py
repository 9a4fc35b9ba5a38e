"""State-Net, Q-Net and the autoencoder's decoder (Flax linen).

State-Net: a camera branch (2 conv -> dense -> n) and a LiDAR branch (circular 1-D conv ->
dense -> n) each predict an n-dimensional state; the two are concatenated (with the
target's (x, y) in multi-target arenas) and a last dense layer gives the state.

A leaf module: it imports no simulator, so a trained policy runs without MuJoCo
(``rsprior_jax.policy``).
"""

from __future__ import annotations

import functools
import itertools
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

MODALITIES = ("camera+lidar", "camera", "lidar")
CONV_IMPLS = ("lax", "patches", "slices")
FUSIONS = ("concat", "layernorm", "rmsnorm")
# The fuse kernel's init scale with ``out_init="small"``: an exactly zero kernel makes every state equal,
# where every prior's gradient vanishes (a stationary point), so "zero-init" is this small instead.
SMALL_OUT_INIT_SCALE = 1e-2
# Equal to rsprior_jax.sim.sensors.LIDAR_MAX_RANGE (tested); repeated so this module needs no simulator.
LIDAR_MAX_RANGE = 3.5  # m


def _padded(x, window, strides, padding):
    """`x` (NHWC-like) padded as "SAME" / "VALID" asks -> (the padded `x`, the output's spatial sizes)."""
    spatial = x.shape[1:-1]
    pads = jax.lax.padtype_to_pads(spatial, window, strides, padding)
    out = [(n + lo + hi - k) // s + 1 for n, (lo, hi), k, s in zip(spatial, pads, window, strides)]
    return jnp.pad(x, [(0, 0), *pads, (0, 0)]), out


def offset_slices(x, window, strides, padding) -> list:
    """One strided slice of `x` (NHWC-like, "SAME" / "VALID" padding, no dilation) per window offset, in row-major
    offset order (the patch convolution's): slice o holds every output position's input at offset o, [B, *out, C]."""
    x, out = _padded(x, window, strides, padding)
    pieces = []
    for offset in itertools.product(*(range(k) for k in window)):
        start = (0, *offset, 0)
        limit = (x.shape[0], *[o + (m - 1) * s + 1 for o, m, s in zip(offset, out, strides)], x.shape[-1])
        pieces.append(jax.lax.slice(x, start, limit, (1, *strides, 1)))
    return pieces


def gathered_patches(x, window, strides, padding):
    """The offset-major patches of ``strided_patches(..., offsets_minor=False)``, the same values in the same layout,
    by one gather of the padded `x` at static indices. Cheaper to build than the concatenate of one slice per offset
    (measured by experiments/patch_layout_bench.py), but its transpose is a scatter-add: for a layer whose input needs
    no gradient (the camera's first, on the image)."""
    x, out = _padded(x, window, strides, padding)
    grid = np.meshgrid(*[np.arange(n) for n in (*out, *window)], indexing="ij")
    d = len(window)
    index = tuple((grid[i] * strides[i] + grid[d + i]).reshape(*out, -1) for i in range(d))
    patches = x[(slice(None), *index)]  # [B, *out, prod(window), C]
    return patches.reshape(*patches.shape[:-2], -1)


def strided_patches(x, window, strides, padding, offsets_minor: bool = True):
    """The image patches of ``lax.conv_general_dilated_patches`` (NHWC-like layout, "SAME" / "VALID"
    padding, no dilation), channel-major ([..., C * prod(window)]), built from one strided slice per window
    offset (``offset_slices``): exact copies with no arithmetic, and a backward pass that is pads and adds (the patch
    convolution's is a convolution with a 0/1 kernel, of more multiply-adds than the layer's own).
    ``offsets_minor=False``: the same values offset-major ([..., prod(window) * C], a kernel's own order)."""
    pieces = offset_slices(x, window, strides, padding)
    patches = jnp.stack(pieces, -1 if offsets_minor else -2)  # [B, *out, C, prod(window)] (or its last two swapped)
    return patches.reshape(*patches.shape[:-2], -1)


class PatchConv(nn.Module):
    """``nn.Conv``'s parameters (kernel [*window, in, out], bias [out]) and result, computed as
    image patches @ kernel. Under ``vmap`` over per-run weights this is a batched matmul, where
    ``nn.Conv`` becomes a grouped convolution. ``extract``: how the patches are taken, "conv"
    (``lax.conv_general_dilated_patches``, channel-major), "slices" (``strided_patches``, offset-major) or "gather"
    (``gathered_patches``: the patches of "slices", bit for bit, by a gather); the same values, multiplied by the
    kernel in each layout's order."""

    features: int
    kernel_size: Sequence[int]
    strides: Sequence[int]
    padding: str = "SAME"
    extract: str = "conv"

    @nn.compact
    def __call__(self, x):
        window = tuple(self.kernel_size)
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (*window, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        padding = self.padding
        if padding == "CIRCULAR":  # as nn.Conv: wrap-pad ((k - 1) // 2, k // 2), then VALID
            x = jnp.pad(x, [(0, 0), *[((k - 1) // 2, k // 2) for k in window], (0, 0)], mode="wrap")
            padding = "VALID"
        if self.extract in ("slices", "gather"):  # offset-major, the kernel's own order: faster than channel-major
            if self.extract == "gather":
                patches = gathered_patches(x, window, tuple(self.strides), padding)
            else:
                patches = strided_patches(x, window, tuple(self.strides), padding, offsets_minor=False)
            return patches @ kernel.reshape(-1, self.features) + bias
        spatial = "DHW"[-len(window) :]
        dims = (f"N{spatial}C", f"OI{spatial}", f"N{spatial}C")
        # HIGHEST: the patches are exact copies of the inputs (a TF32 extraction would round them).
        patches = jax.lax.conv_general_dilated_patches(
            x, window, tuple(self.strides), padding, dimension_numbers=dims, precision=jax.lax.Precision.HIGHEST
        )
        return patches @ jnp.moveaxis(kernel, -2, 0).reshape(-1, self.features) + bias  # patches: channel-major


def _conv(impl, on_input: bool = False):
    """The convolution module of `impl`; `on_input`: the layer sees the network's input (no gradient needed there),
    whose `slices` patches are then gathered (the same patches, cheaper to build, a dearer transpose)."""
    if impl not in CONV_IMPLS:
        raise ValueError(f"conv_impl {impl!r} is unknown; use one of {CONV_IMPLS}.")
    if impl == "lax":
        return nn.Conv
    if impl == "slices":
        return functools.partial(PatchConv, extract="gather" if on_input else "slices")
    return functools.partial(PatchConv, extract="conv")


class CameraBranch(nn.Module):
    state_dim: int
    hidden: int = 64
    conv_impl: str = "lax"

    @nn.compact
    def __call__(self, image):
        """image [B, H, W, 3] uint8 -> [B, n]."""
        x = image.astype(jnp.float32) / 255.0 - 0.5
        x = nn.relu(_conv(self.conv_impl, on_input=True)(16, (5, 5), strides=(2, 2), name="conv1")(x))
        x = nn.relu(_conv(self.conv_impl)(32, (3, 3), strides=(2, 2), name="conv2")(x))
        x = x.reshape(x.shape[0], -1)
        x = nn.relu(nn.Dense(self.hidden, name="dense")(x))
        return nn.Dense(self.state_dim, name="out")(x)


class LidarBranch(nn.Module):
    state_dim: int
    hidden: int = 64
    max_range: float = LIDAR_MAX_RANGE
    conv_impl: str = "lax"

    @nn.compact
    def __call__(self, ranges):
        """ranges [B, n_beams] float32 metres -> [B, n]."""
        x = (ranges / self.max_range)[..., None]
        # The scan is a ring: beam 0 and beam n-1 are neighbours.
        x = nn.relu(_conv(self.conv_impl)(8, (7,), strides=(2,), padding="CIRCULAR", name="conv")(x))
        x = x.reshape(x.shape[0], -1)
        x = nn.relu(nn.Dense(self.hidden, name="dense")(x))
        return nn.Dense(self.state_dim, name="out")(x)


def _normalise(x, fusion):
    """One branch's prediction [B, n] as the fuse layer sees it (no parameters: the tree stays the same).

    'layernorm': zero mean, unit variance over the n entries (drops 2 of n degrees of freedom);
    'rmsnorm': unit root-mean-square (drops only the scale). Per sample, no batch statistics.
    """
    if fusion == "layernorm":
        return nn.LayerNorm(use_scale=False, use_bias=False)(x)
    if fusion == "rmsnorm":
        return nn.RMSNorm(use_scale=False)(x)
    return x


class StateNet(nn.Module):
    state_dim: int
    modality: str = "camera+lidar"
    hidden: int = 64
    lidar_max_range: float = LIDAR_MAX_RANGE
    conv_impl: str = "lax"
    """'lax' (nn.Conv), 'patches' or 'slices' (PatchConv, its patches by a patch convolution or by strided
    slices): the same parameters, and results within float rounding."""
    fusion: str = "concat"
    """How the branches' predictions enter the fuse layer: 'concat' as they are, or each normalised
    first ('layernorm', 'rmsnorm'; see ``_normalise``). The same parameters either way."""
    lidar_hidden: int = 0
    """Width of the LiDAR branch's dense layer; 0: ``hidden``."""
    small_out_init: bool = False
    """Initialise the fuse kernel at ``SMALL_OUT_INIT_SCALE`` times its usual scale (bias zero as always)."""

    @nn.compact
    def __call__(self, camera, lidar, target=None, return_branches=False):
        """camera [B, H, W, 3] uint8, lidar [B, n_beams], target [B, 2] or None -> [B, n].

        ``return_branches``: -> (state [B, n], {branch name: its own prediction [B, n]}), the predictions
        before any fusion normalisation.
        """
        if self.modality not in MODALITIES:
            raise ValueError(f"modality {self.modality!r} is unknown; use one of {MODALITIES}.")
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion {self.fusion!r} is unknown; use one of {FUSIONS}.")
        branches = {}
        if "camera" in self.modality:
            branches["camera"] = CameraBranch(self.state_dim, self.hidden, self.conv_impl, name="camera")(camera)
        if "lidar" in self.modality:
            branches["lidar"] = LidarBranch(
                self.state_dim, self.lidar_hidden or self.hidden, self.lidar_max_range, self.conv_impl, name="lidar"
            )(lidar)
        parts = [_normalise(x, self.fusion) for x in branches.values()]
        if target is not None:
            parts.append(target)
        kernel_init = nn.initializers.lecun_normal()
        if self.small_out_init:
            kernel_init = nn.initializers.variance_scaling(SMALL_OUT_INIT_SCALE**2, "fan_in", "truncated_normal")
        state = nn.Dense(self.state_dim, kernel_init=kernel_init, name="fuse")(jnp.concatenate(parts, -1))
        return (state, branches) if return_branches else state


class QNet(nn.Module):
    num_actions: int = 3
    hidden: Sequence[int] = (64, 64)

    @nn.compact
    def __call__(self, state, target=None):
        """state [B, n] (and target [B, 2]) -> Q-values [B, num_actions]."""
        x = state if target is None else jnp.concatenate([state, target], -1)
        for i, h in enumerate(self.hidden):
            x = nn.relu(nn.Dense(h, name=f"hidden{i}")(x))
        return nn.Dense(self.num_actions, name="q")(x)


def pose_features(pose):
    """The true-pose baseline's Q-Net input: pose [B, 3] (x, y, yaw) -> [B, 4] (x, y, cos yaw, sin yaw)."""
    return jnp.concatenate([pose[:, :2], jnp.cos(pose[:, 2:]), jnp.sin(pose[:, 2:])], -1)


class Decoder(nn.Module):
    """The autoencoder's decoder: state [B, n] -> reconstructions of the modality's sensors.

    Returns {"camera": [B, H, W, 3] in [0, 1], "lidar": [B, n_beams] in [0, 1] (range / max range)},
    with only the keys of ``modality``.
    """

    image_shape: tuple  # (H, W)
    n_beams: int
    modality: str = "camera+lidar"
    hidden: int = 64

    @nn.compact
    def __call__(self, state):
        out = {}
        if "camera" in self.modality:
            H, W = self.image_shape
            h, w = -(-H // 4), -(-W // 4)  # two stride-2 up-convolutions, cropped to H x W
            x = nn.relu(nn.Dense(self.hidden, name="camera_dense")(state))
            x = nn.relu(nn.Dense(h * w * 32, name="camera_grid")(x)).reshape(-1, h, w, 32)
            x = nn.relu(nn.ConvTranspose(16, (3, 3), strides=(2, 2), name="camera_up1")(x))
            x = nn.ConvTranspose(3, (5, 5), strides=(2, 2), name="camera_up2")(x)
            out["camera"] = nn.sigmoid(x[:, :H, :W])
        if "lidar" in self.modality:
            x = nn.relu(nn.Dense(self.hidden, name="lidar_dense")(state))
            out["lidar"] = nn.sigmoid(nn.Dense(self.n_beams, name="lidar_out")(x))
        return out


def reconstruction_loss(recon, camera, lidar, lidar_max_range=LIDAR_MAX_RANGE):
    """Sum over the reconstructed sensors of the mean squared error in [0, 1] units.

    recon: ``Decoder`` output; camera [B, H, W, 3] uint8 (target: camera / 255);
    lidar [B, n_beams] metres (target: lidar / max range). Each sensor's MSE is a mean over
    its elements, so image and scan weigh alike whatever their sizes.
    """
    targets = {"camera": camera.astype(jnp.float32) / 255.0, "lidar": lidar / lidar_max_range}
    return sum(jnp.mean(jnp.square(recon[k] - targets[k])) for k in sorted(recon))
