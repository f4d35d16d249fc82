"""Joint friction as the identification fits it, per joint, on the motor current's side:

    k_t i = τ_s + τ_f,    τ_f = C_C s(q̇) + C_S exp(−(q̇/v_S)²) s(q̇) + C_V q̇ + c_0  [+ μ_L |τ_s| s(q̇)]

τ_s is the torque the drive passes to the link (the rigid-body dynamics minus the external
torque), k_t i the motor torque the current stands for.

- `sigmoid`, the paper's model (Shan & Pham 2024, eqs. 4-5): Coulomb, stiction with a
  Stribeck velocity v_S and viscous friction after Wahrburg et al. 2018, the sign function
  replaced by Gaz et al.'s sigmoid φ1/(1 + e^(−φ2 (q̇ + φ3))) − φ1/(1 + e^(φ2 φ3)) (Gaz et
  al. 2019). With φ3 = 0 that is (φ1/2) tanh(φ2 q̇/2): s(q̇) = tanh(φ2 q̇/2), C_C = φ1/2.
  φ3's asymmetry is taken by the constant c_0, which also holds a current sensor's offset.
- `load`: the same with a Coulomb term that grows with the transmitted torque, μ_L |τ_s|,
  as harmonic drives show (their tooth friction rises with load; Tadese et al., the
  simulator's model in robots/vs060/README.md).

φ2 and v_S enter nonlinearly: the identification picks them from a grid on the validation
split, and fits the rest by least squares. `servo_torque` inverts the model for τ_s from a
measured current: the momentum observer needs only τ_s = k_t i − τ_f, and with the load term
τ_f depends on τ_s itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("sigmoid", "load")
COLUMNS = ("coulomb", "stiction", "viscous", "offset")


def _zeros() -> np.ndarray:
    return np.zeros(6)


@dataclass(frozen=True)
class Friction:
    """One friction model with its parameters per joint (Nm, Nm s/rad, fractions)."""

    kind: str = "load"
    steepness: float = 200.0            # φ2 of the sigmoid, s/rad
    stribeck_velocity: float = 0.1      # v_S, rad/s
    coulomb: np.ndarray = field(default_factory=_zeros)      # C_C, Nm
    stiction: np.ndarray = field(default_factory=_zeros)     # C_S, Nm
    viscous: np.ndarray = field(default_factory=_zeros)      # C_V, Nm s/rad
    offset: np.ndarray = field(default_factory=_zeros)       # c_0, Nm
    load: np.ndarray = field(default_factory=_zeros)         # μ_L, Nm per Nm

    @property
    def columns(self) -> int:
        """Parameters per joint the least squares fits."""
        return len(COLUMNS) + (self.kind == "load")

    def sign(self, qd: np.ndarray) -> np.ndarray:
        return np.tanh(0.5 * self.steepness * qd)

    def regressor(self, qd: np.ndarray, servo: np.ndarray | None = None) -> np.ndarray:
        """(..., joints, columns): the columns of each joint's friction, in COLUMNS order and
        then |τ_s| s(q̇) for the load model (`servo`: τ_s, needed then)."""
        s = self.sign(qd)
        cols = [s, np.exp(-(qd / self.stribeck_velocity) ** 2) * s, qd, np.ones_like(qd)]
        if self.kind == "load":
            assert servo is not None, "the load model's column needs the transmitted torque"
            cols.append(np.abs(servo) * s)
        return np.stack(cols, axis=-1)

    def with_values(self, values: np.ndarray) -> Friction:
        """The same model with its parameters from a (joints, columns) array."""
        v = np.asarray(values, dtype=float)
        load = v[:, 4] if self.kind == "load" else np.zeros(len(v))
        return Friction(self.kind, self.steepness, self.stribeck_velocity, v[:, 0].copy(), v[:, 1].copy(),
                        v[:, 2].copy(), v[:, 3].copy(), load.copy())

    def values(self) -> np.ndarray:
        cols = [self.coulomb, self.stiction, self.viscous, self.offset] + ([self.load] if self.kind == "load" else [])
        return np.stack(cols, axis=-1)

    def torque_at_rest_load(self, qd: np.ndarray) -> np.ndarray:
        """τ_f without the load term."""
        s = self.sign(qd)
        return (self.coulomb + self.stiction * np.exp(-(qd / self.stribeck_velocity) ** 2)) * s \
            + self.viscous * qd + self.offset

    def servo_torque(self, qd: np.ndarray, motor: np.ndarray) -> np.ndarray:
        """τ_s from the motor torque k_t i: τ_s + μ_L |τ_s| s = k_t i − τ_f0 has, for
        |μ_L s| < 1, the one solution x / (1 + μ_L s sign(x)), x = k_t i − τ_f0."""
        x = motor - self.torque_at_rest_load(qd)
        if self.kind != "load":
            return x
        return x / (1.0 + self.load * self.sign(qd) * np.sign(x))

    rows: list = field(init=False, repr=False, compare=False)     # (C_C, C_S, C_V, c_0, μ_L) per joint, floats

    def __post_init__(self) -> None:
        # the per-joint parameters as float rows, once: the observer's step (observer.py)
        # computes servo_torque from them in floats every period
        rows = list(zip(self.coulomb.tolist(), self.stiction.tolist(), self.viscous.tolist(), self.offset.tolist(),
                        (self.load if self.kind == "load" else np.zeros(len(self.coulomb))).tolist()))
        object.__setattr__(self, "rows", rows)

    def as_dict(self) -> dict:
        out: dict = {"kind": self.kind, "steepness": self.steepness, "stribeck_velocity": self.stribeck_velocity}
        for name in ("coulomb", "stiction", "viscous", "offset", "load"):
            out[name] = getattr(self, name).tolist()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Friction:
        arrays = {k: np.asarray(d.get(k, [0.0] * 6), dtype=float)
                  for k in ("coulomb", "stiction", "viscous", "offset", "load")}
        return cls(str(d["kind"]), float(d["steepness"]), float(d["stribeck_velocity"]), **arrays)
