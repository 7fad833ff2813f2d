"""The rig's MuJoCo physics with named accessors for the few quantities the task needs."""

from __future__ import annotations

import math

import numpy as np
from dm_control import mujoco
from mujoco import mj_initCtrlHistory

from twin import models


class RigPhysics(mujoco.Physics):
    """Cart on ``cart_slide``, pole on ``pole_hinge`` (θ = 0 upright), speed servo ``cart_servo``.

    Accessors read by address (resolved once) rather than through ``self.named``: they run on
    every control step, and the named indexers cost microseconds each.
    """

    def _reload_from_data(self, data):
        super()._reload_from_data(data)
        model = self.model
        self._x_adr = model.jnt_qposadr[model.name2id("cart_slide", "joint")]
        self._theta_adr = model.jnt_qposadr[model.name2id("pole_hinge", "joint")]
        self._v_adr = model.jnt_dofadr[model.name2id("cart_slide", "joint")]
        self._omega_adr = model.jnt_dofadr[model.name2id("pole_hinge", "joint")]
        servo = model.name2id("cart_servo", "actuator")
        self._servo = servo
        self._servo_act_adr = model.actuator_actadr[servo]
        self._servo_lead_s = -model.actuator_biasprm[servo, 2] / model.actuator_gainprm[servo, 0]
        self._servo_history = int(model.actuator_history[servo, 0])
        self._theta_offset_rad = models.theta_offset_rad(model.ptr)
        self._omega0_rad_s = math.sqrt(-model.opt.gravity[2] / models.rod_length_m(model.ptr))

    def cart_position_m(self) -> float:
        return float(self.data.qpos[self._x_adr])

    def cart_velocity_m_s(self) -> float:
        return float(self.data.qvel[self._v_adr])

    def pole_angle_rad(self) -> float:
        """θ wrapped to [-π, π]; 0 is upright."""
        return math.remainder(float(self.data.qpos[self._theta_adr]), 2 * math.pi)

    def pole_angular_velocity_rad_s(self) -> float:
        return float(self.data.qvel[self._omega_adr])

    def swing_frequency_rad_s(self) -> float:
        """ω0 = √(g/l), the small-swing frequency of the pole as a point mass at the weight's
        height l (the rod and the weight's size add under 0.2 %)."""
        return self._omega0_rad_s

    def theta_encoder_offset_rad(self) -> float:
        """How far this rig's angle encoder is mounted off: it reads θ + offset (the model's)."""
        return self._theta_offset_rad

    def set_state(self, x_m: float, theta_rad: float, v_m_s: float = 0.0, omega_rad_s: float = 0.0):
        """Place cart and pole, moving at (v, ω), with the speed servo in steady state at v: its
        position reference leads x by (kv/kp)·v, and its command (and delay line) hold v."""
        self.data.qpos[self._x_adr] = x_m
        self.data.qpos[self._theta_adr] = theta_rad
        self.data.qvel[self._v_adr] = v_m_s
        self.data.qvel[self._omega_adr] = omega_rad_s
        self.data.act[self._servo_act_adr] = x_m + self._servo_lead_s * v_m_s
        self.set_speed_command(v_m_s)
        if self._servo_history:
            samples = np.full((self._servo_history, 1), v_m_s)
            mj_initCtrlHistory(self.model.ptr, self.data.ptr, self._servo, None, samples)

    def dynamic_state(self) -> np.ndarray:
        """(x, θ, v, ω, the servo's position reference), θ not wrapped: what, with the speed
        command, sets the next step, if the servo has no delay line (``servo_delayed``)."""
        data = self.data
        return np.array(
            [
                data.qpos[self._x_adr],
                data.qpos[self._theta_adr],
                data.qvel[self._v_adr],
                data.qvel[self._omega_adr],
                data.act[self._servo_act_adr],
            ]
        )

    def set_dynamic_state(self, state: np.ndarray) -> None:
        """Set what ``dynamic_state`` reads."""
        data = self.data
        data.qpos[self._x_adr], data.qpos[self._theta_adr] = state[0], state[1]
        data.qvel[self._v_adr], data.qvel[self._omega_adr] = state[2], state[3]
        data.act[self._servo_act_adr] = state[4]

    def servo_delayed(self) -> bool:
        """Whether the servo follows the command after a delay (the model's servo_delay_s)."""
        return bool(self._servo_history)

    def set_speed_command(self, v_star_m_s: float) -> None:
        """The servo's speed reference v* [m/s]; the servo clips it at its ctrlrange (±v_max)."""
        self.data.ctrl[self._servo] = v_star_m_s

    def servo_speed_limit_m_s(self) -> float:
        return float(self.model.actuator_ctrlrange[self._servo, 1])
