"""Planar base dynamics: MJX physics or its closed form.

The base has three velocity-actuated joints (slide x, slide y, hinge yaw). At every
substep the diff-drive body command (v, w) is rotated into the world frame with the
current heading, so the base moves like a wheeled robot (no side slip).

Two backends give the same motion:

- ``"mjx"``: ``mjx.step`` per substep on the arena model (implicitfast integrator);
- ``"kinematic"``: the same implicit velocity-actuator update written out in closed form
  (diagonal mass matrix, no contacts), several times cheaper. Equality of the two is
  tested; the benchmark measures both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from rsprior_jax.sim import on_device
from rsprior_jax.sim.arena import ArenaSpec

BACKENDS = ("mjx", "kinematic")


class PlanarBase:
    """Steps (qpos [3], qvel [3]) = ((x, y, yaw), (vx, vy, w)) for one control period."""

    def __init__(self, spec: ArenaSpec, substeps: int, backend: str = "kinematic"):
        if backend not in BACKENDS:
            raise ValueError(f"physics backend {backend!r} is unknown; use one of {BACKENDS}.")
        if substeps < 1:
            raise ValueError(f"substeps={substeps} must be at least 1.")
        if list(spec.qpos_adr) != [0, 1, 2]:
            raise ValueError(f"arena {spec.path!r}: the robot's joints must be the model's only joints.")
        model = spec.model
        self.backend = backend
        self.substeps = int(substeps)
        self.timestep = float(model.opt.timestep)
        self.control_period = self.timestep * self.substeps
        self.ctrl_low = on_device(model.actuator_ctrlrange[:, 0], np.float32)
        self.ctrl_high = on_device(model.actuator_ctrlrange[:, 1], np.float32)
        if backend == "mjx":
            from mujoco import mjx  # imported here, as in ``sensors.RayScene``: the default backend never calls it

            self._mjx_step = mjx.step
            self.mjx_model = mjx.put_model(model, impl="jax")
            data = mjx.make_data(self.mjx_model)
            # A float32 time keeps the jitted step from compiling twice (weak typing).
            self.template = data.replace(time=jnp.zeros((), jnp.float32))
        else:
            if model.opt.integrator != mujoco.mjtIntegrator.mjINT_IMPLICITFAST:
                raise ValueError(
                    f"arena {spec.path!r}: the kinematic backend mirrors the implicitfast integrator; "
                    'set <option integrator="implicitfast"/>.'
                )
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            mass = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, data, mass)
            if not np.allclose(mass, np.diag(np.diag(mass))):
                raise ValueError(
                    f"arena {spec.path!r}: the robot's mass matrix is not diagonal; use the bundled waffle.xml."
                )
            kv = np.zeros(3)
            kv[model.actuator_trnid[:, 0]] = model.actuator_gainprm[:, 0]
            diag = np.diag(mass) + model.dof_armature
            h = self.timestep
            # implicitfast velocity update: (M + h*kv) dv = h*kv*(u - v)
            self.gain = on_device(h * kv / (diag + h * kv), np.float32)

    def _ctrl(self, qpos, v, w):
        yaw = qpos[2]
        ctrl = jnp.stack([v * jnp.cos(yaw), v * jnp.sin(yaw), w])
        return jnp.clip(ctrl, self.ctrl_low, self.ctrl_high)

    def step(self, qpos, qvel, v, w):
        """One control period under body command (v [m/s], w [rad/s]); returns (qpos, qvel)."""
        if self.backend == "mjx":

            def substep(carry, _):
                q, dq = carry
                d = self.template.replace(qpos=q, qvel=dq, ctrl=self._ctrl(q, v, w))
                d = self._mjx_step(self.mjx_model, d)
                return (d.qpos, d.qvel), None
        else:

            def substep(carry, _):
                q, dq = carry
                dq = dq + self.gain * (self._ctrl(q, v, w) - dq)
                return (q + self.timestep * dq, dq), None

        (qpos, qvel), _ = jax.lax.scan(substep, (qpos, qvel), None, length=self.substeps)
        return qpos, qvel
