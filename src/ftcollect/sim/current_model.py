"""Motor-current model: from the torque the servo delivers to the current the controller reports.

Per joint (equations and parameter sources in robots/vs060/README.md):

    tau_c   = (F_c + mu_L |tau_s| + F_s exp(-(qd/v_s)^2)) tanh(qd/v_eps)      Coulomb, load, Stribeck
    tau_v   = F_v qd                                                           viscous
    tau_h   = sum_i k_i delta_i,  delta_i <- clip(delta_i + dq, -w_i, w_i)     Maxwell-slip hysteresis
    tau_r   = A_r sin(p N q)                                                   position ripple
    tau_m   = tau_s + tau_c + tau_v + tau_h + tau_r                            motor torque (joint side)
    i       = Q(tau_m / k_t + sigma xi),  xi ~ N(0, 1),  Q = rounding to the current LSB

tau_s is the torque the servo transmits to the link (rigid-body dynamics minus J^T F_ext);
the friction is on the motor side of the gear, which the servo's integral action covers,
so it shapes the current but not the motion. The Maxwell-slip update with the joint travel
dq of one control period is exact as long as a joint does not reverse inside the period.
The update runs every control period, so it is written as a few whole-array operations.
"""

from __future__ import annotations

import numpy as np

from ftcollect.robots.params import DriveParams


class MotorCurrentModel:
    """Stateful current model of n joints. Call `reset(q)` before the first `update`."""

    def __init__(self, drive: DriveParams) -> None:
        self.drive = drive
        d = drive
        n = len(d.coulomb)
        self._element_torque = d.hysteresis_stiffness * d.hysteresis_widths  # (n, m) Nm at +-1
        # the update keeps each element's torque k_ij delta_ij (elements x joints), which
        # saturates at +-k_ij w_j: the bank's torque is then one sum
        self._bound = self._element_torque.T.copy()
        self._neg_bound = -self._bound
        self._stiffness = d.hysteresis_stiffness.T.copy()
        self._torque = np.zeros_like(self._bound)
        self._q_prev = np.zeros(n)
        self._inv_kt = 1.0 / d.torque_constant
        self._neg_inv_vs2 = -1.0 / d.stribeck_velocity ** 2
        self._inv_veps = 1.0 / d.smoothing_velocity
        self._ripple_wavenumber = d.ripple_per_motor_rev * d.gear_ratio
        self._noise_over_lsb = d.current_noise / d.current_lsb
        self._inv_kt_lsb = self._inv_kt / d.current_lsb
        self.friction_torque = np.zeros(n)
        self.motor_torque = np.zeros(n)

    def reset(self, q: np.ndarray, slip: np.ndarray | None = None) -> None:
        """Start at joint positions q (rad) with relaxed hysteresis elements (or the given
        slip, (n, m) fractions of each element's width)."""
        self._q_prev = np.array(q, dtype=float)
        fraction = np.zeros_like(self._element_torque) if slip is None \
            else np.clip(np.array(slip, dtype=float), -1.0, 1.0)
        self._torque = (fraction * self._element_torque).T.copy()

    @property
    def hysteresis_torque(self) -> np.ndarray:
        """The present torque of each joint's Maxwell-slip bank (Nm)."""
        return self._torque.sum(axis=0)

    def noise_counts(self, draws: np.ndarray) -> np.ndarray:
        """Current noise in LSB counts from standard normal draws (..., n): sigma xi / LSB."""
        return draws * self._noise_over_lsb

    def update(self, q: np.ndarray, qd: np.ndarray, tau_servo: np.ndarray,
               noise_counts: np.ndarray) -> np.ndarray:
        """Advance to the sample at (q rad, qd rad/s) and return the reported currents (A).

        tau_servo: (n,) Nm transmitted by the servo. noise_counts: (n,) from `noise_counts`.
        """
        d = self.drive
        torque = self._torque                    # (m, n): element torques k_ij delta_ij
        torque += (q - self._q_prev) * self._stiffness
        np.minimum(torque, self._bound, out=torque)
        np.maximum(torque, self._neg_bound, out=torque)
        self._q_prev = q
        coulomb = d.coulomb + d.load_coefficient * np.abs(tau_servo)
        coulomb += d.stribeck * np.exp(qd * qd * self._neg_inv_vs2)
        friction = coulomb * np.tanh(qd * self._inv_veps)
        friction += d.viscous * qd
        friction += np.add.reduce(torque, axis=0)
        self.friction_torque = friction
        motor = d.ripple_amplitude * np.sin(self._ripple_wavenumber * q)
        motor += tau_servo
        motor += friction
        self.motor_torque = motor
        return np.rint(motor * self._inv_kt_lsb + noise_counts) * d.current_lsb
