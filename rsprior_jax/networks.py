"""State-Net and Q-Net (Flax linen).

State-Net: a camera branch (2 conv -> dense -> n) and a LiDAR branch (circular 1-D conv ->
dense -> n) each predict an n-dimensional state; the two are concatenated (with the
target's (x, y) in multi-target arenas) and a last dense layer gives the state.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax.numpy as jnp

from rsprior_jax.sim.sensors import LIDAR_MAX_RANGE

MODALITIES = ("camera+lidar", "camera", "lidar")


class CameraBranch(nn.Module):
    state_dim: int
    hidden: int = 64

    @nn.compact
    def __call__(self, image):
        """image [B, H, W, 3] uint8 -> [B, n]."""
        x = image.astype(jnp.float32) / 255.0 - 0.5
        x = nn.relu(nn.Conv(16, (5, 5), strides=(2, 2), name="conv1")(x))
        x = nn.relu(nn.Conv(32, (3, 3), strides=(2, 2), name="conv2")(x))
        x = x.reshape(x.shape[0], -1)
        x = nn.relu(nn.Dense(self.hidden, name="dense")(x))
        return nn.Dense(self.state_dim, name="out")(x)


class LidarBranch(nn.Module):
    state_dim: int
    hidden: int = 64

    @nn.compact
    def __call__(self, ranges):
        """ranges [B, n_beams] float32 metres -> [B, n]."""
        x = (ranges / LIDAR_MAX_RANGE)[..., None]
        # The scan is a ring: beam 0 and beam n-1 are neighbours.
        x = nn.relu(nn.Conv(8, (7,), strides=(2,), padding="CIRCULAR", name="conv")(x))
        x = x.reshape(x.shape[0], -1)
        x = nn.relu(nn.Dense(self.hidden, name="dense")(x))
        return nn.Dense(self.state_dim, name="out")(x)


class StateNet(nn.Module):
    state_dim: int
    modality: str = "camera+lidar"
    hidden: int = 64

    @nn.compact
    def __call__(self, camera, lidar, target=None):
        """camera [B, H, W, 3] uint8, lidar [B, n_beams], target [B, 2] or None -> [B, n]."""
        if self.modality not in MODALITIES:
            raise ValueError(f"modality {self.modality!r} is unknown; use one of {MODALITIES}.")
        parts = []
        if "camera" in self.modality:
            parts.append(CameraBranch(self.state_dim, self.hidden, name="camera")(camera))
        if "lidar" in self.modality:
            parts.append(LidarBranch(self.state_dim, self.hidden, name="lidar")(lidar))
        if target is not None:
            parts.append(target)
        return nn.Dense(self.state_dim, name="fuse")(jnp.concatenate(parts, -1))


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
