"""Identify the arm's drives and dynamics from a release: `ftcollect identify`.

Per joint j and frame n (dynamics/model.py, dynamics/friction.py):

    k_j i_nj − Y_nj β − φ_nj f_j = −τ_ext,nj,        τ_ext = J_ftᵀ F

with β the base inertial parameters (armatures included), k_j the joint's effort gain (its
torque constant at the joint: Nm per A, or Nm per Nm where the release holds joint torques),
f_j its friction parameters and F the F/T label. The label's external torque makes the
system inhomogeneous, so data with pushes identifies β and k together; a release without
pushes (`fsds --no-pushes`, `excite`) leaves one scale free, which the CAD prior below
fixes: on such data only prior weights above 0 are tried, chosen on the residual in current
units (a torque residual would prefer the fit that shrinks every parameter).

Least squares on the training split, in two passes: the second weights each joint's rows by
the inverse of its first-pass residual RMS (Gautier's weighted least squares). The normal
equations are assembled from per-joint blocks (Y_jᵀY_j and the like), so the hyperparameters
cost little: the sigmoid's steepness φ2 and the Stribeck velocity v_S (friction.py), and the
weight λ of a prior pulling β towards the MJCF's CAD values (a ridge relative to the diagonal
of the normal matrix: λ = 0 is plain least squares), each from a grid, chosen by the wrench
error of the inverse-dynamics estimate on the validation split. The load-dependent model's
column |τ_s| s(q̇) needs τ_s = Yβ − τ_ext: it is taken from the previous fit, twice.

A drive reports its current filtered or averaged over the controller's period, so the
current describes a moment before the positions sampled at the period's end (half a frame
for a mean over the period, as the simulator reports it); the torque equation is then
evaluated that lag earlier, every signal but the current blended with the frame before
(Arrays.lagged), and the lag is chosen first, from a grid of fractions of a frame (0, ½,
1), by the same validation residual; the inverse-dynamics estimate uses it too. The
momentum observer needs none: its discrete form integrates the current over each period.

The period's mean current carries the period's mean acceleration, (q̇(t_k) − q̇(t_k−1))/T,
with the velocities at the sampling instants. A setpoint stream changes the commanded
velocity at each period's start and the servo follows within the period, so the velocity
at the instant is not the one the sampled positions give: on the simulator's 20 Hz servo
it is that of 1.8-3.3 ms earlier, by joint and posture (q̇(t_k) = q̇_positions(t_k) − δ q̈,
the same δ on sinusoids of 0.5 and 1 Hz), and
the inertial torque in the current is that much older than the positions say, beyond the
half frame of the friction's (the period's mean velocity). Left out, the difference is a
torque ∝ M q⃛, which on a sinusoid is ∝ q̇ and biases the viscous friction (14 % on 0.2-1
Hz excitation). So each joint i has one more shared column, −M(q)_{·i} q⃛_i (the CAD
model's M, q⃛ from the filtered q̈), whose coefficient δ_i is the lag of that joint's
acceleration in the current (`acceleration_lag`, seconds). It is a nuisance parameter of
the identification, reported and recorded; the estimators do not use it (they would need
q⃛ online).

Then the momentum observer's gain L is chosen from a grid by its wrench error on the
validation split. The run directory is the networks' (train/checkpoint.py) without a
model.pt: checkpoint.json holds the identified parameters (dynamics/run.py).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

import scipy.linalg
from scipy.optimize import lsq_linear
from scipy.signal import butter, sosfiltfilt

from ftcollect.datasets.registry import read_manifest
from ftcollect.datasets.signals import DerivativeFilter, Differentiator
from ftcollect.dynamics.friction import KINDS, Friction
from ftcollect.dynamics.model import ArmDynamics, BaseParameters, DynamicsError, physically_consistent
from ftcollect.dynamics.observer import external_torques, lagged, wrench_maps
from ftcollect.errors import DataError
from ftcollect.robots.model import RobotModel
from ftcollect.robots.scene import SceneConfig
from ftcollect.schemas.frames import AXES, CURRENT, Q, QD, QDD
from ftcollect.train.data import (Frames, Notify, load, notify_or_warn, parse_configs, release_ref, signal_settings,
                                  validation_frames)

INPUTS = CURRENT + Q + QD + QDD          # the networks' "paper" input set: one table holds both
# the external torque's RMS below this share of the torques' is no push (hands off: the
# label's noise mapped through J_ftᵀ)
UNPUSHED = 0.01
LOAD_PASSES = 2                          # refits with the load column from the previous fit
DERIVATIVE_ORDER = 3                     # the converter's (datasets/signals.py)
CURRENT_LEVEL_PASSES = 50                # coordinate descent on the current-level error (at most)


@dataclass(frozen=True)
class IdentifyConfig:
    friction: str = "load"                                            # friction.KINDS
    steepness: tuple[float, ...] = (50.0, 100.0, 200.0, 400.0, 800.0)  # φ2, s/rad
    stribeck_velocity: tuple[float, ...] = (0.03, 0.1, 0.3)            # v_S, rad/s
    prior: tuple[float, ...] = (0.0, 1e-5, 1e-4, 1e-3, 1e-2)           # λ, relative to the normal matrix
    gains: tuple[float, ...] = (5.0, 10.0, 20.0, 30.0, 50.0, 80.0)     # L, 1/s
    lag: tuple[float, ...] = (0.0, 0.5, 1.0)                           # frames the currents lag q (0 to 1)
    acceleration_lag: bool = True           # fit each joint's lag of its acceleration in the current (above)
    consistent: bool = True                 # hold the sign-bounded base parameters >= 0 (model.py)
    description: str | None = None          # the robot description; None: the release's
    tool: str | None = "release"            # the tool; "release": the release's

    def __post_init__(self) -> None:
        if self.friction not in KINDS:
            raise DataError(f"friction model {self.friction!r}: use one of {', '.join(KINDS)}")
        for name in ("steepness", "stribeck_velocity", "gains"):
            values = getattr(self, name)
            if not values or any(not v > 0 for v in values):
                raise DataError(f"{name} {values}: give one or more positive values")
        if not self.prior or any(v < 0 for v in self.prior):
            raise DataError(f"prior {self.prior}: give one or more weights >= 0")
        if not self.lag or any(not 0 <= v <= 1 for v in self.lag):
            raise DataError(f"lag {self.lag}: give one or more lags of the currents from 0 to 1 frame")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Arrays:
    """One split as float64 arrays, with what every fit reuses."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    current: np.ndarray
    wrench: np.ndarray
    starts: np.ndarray
    Y: np.ndarray = field(default_factory=lambda: np.zeros(0))        # (n, 6, base)
    # −M(q)_{·i} q⃛_i (n, 6, 6): the acceleration lags' columns (with_acceleration_lag); empty
    # without them
    lag_columns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    J: np.ndarray = field(default_factory=lambda: np.zeros(0))        # (n, 6, 6)
    external: np.ndarray = field(default_factory=lambda: np.zeros(0))  # J_ftᵀ F, (n, 6)
    # the zero-phase low-pass the currents went through (per episode), for the friction's
    # columns; None: the frames as recorded
    smooth: Callable[[np.ndarray], np.ndarray] | None = None
    # offline: q̇ by central differences, not low-passed, for the friction's columns
    qd_friction: np.ndarray | None = None
    # the low-passed columns of one friction shape (steepness, Stribeck velocity): the fits of
    # a shape (the load model's passes, the prior weights) reuse them
    _shape_columns: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, frames: Frames) -> Arrays:
        """The split as the release holds it: q̇ and q̈ from the converter's causal filter,
        as the estimator sees them online."""
        x = frames.x.astype(np.float64)
        col = {name: k for k, name in enumerate(INPUTS)}

        def take(names: tuple[str, ...]) -> np.ndarray:
            return np.ascontiguousarray(x[:, [col[n] for n in names]])
        return cls(take(Q), take(QD), take(QDD), take(CURRENT), frames.y.astype(np.float64), frames.starts)

    def zero_phase(self, period: float, cutoff: float) -> Arrays:
        """The same frames for the least squares, filtered offline as identification is
        (Gautier 1997): q̇ and q̈ from q through the converter's Butterworth run forward and
        backward, without its delay, and the currents and the label through the same
        low-pass, so that every signal of the equation has one bandwidth."""
        sos = butter(DERIVATIVE_ORDER, cutoff, btype="low", fs=1.0 / period, output="sos")
        diff = Differentiator(period, 6, DerivativeFilter(cutoff, DERIVATIVE_ORDER, causal=False))
        spans = [(int(a), int(b)) for a, b in zip(self.starts[:-1], self.starts[1:])]
        short = 3 * (2 * len(sos) + 1)                  # too short for filtfilt's padding: as recorded

        def smooth(x: np.ndarray) -> np.ndarray:
            out = x.copy()
            for a, b in spans:
                if b - a > short:
                    out[a:b] = sosfiltfilt(sos, x[a:b], axis=0)
            return out
        qd, qdd, qd_friction = self.qd.copy(), self.qdd.copy(), self.qd.copy()
        for a, b in spans:
            if b - a > short:
                qd[a:b], qdd[a:b] = diff.batch(self.q[a:b])
                qd_friction[a:b] = np.gradient(self.q[a:b], period, axis=0)
        return Arrays(self.q, qd, qdd, smooth(self.current), smooth(self.wrench), self.starts, smooth=smooth,
                      qd_friction=qd_friction)

    def friction_columns(self, friction: Friction, servo: np.ndarray | None) -> np.ndarray:
        """The friction's regressor (n, 6, columns) at these frames. Offline, from q̇ by
        central differences alone, then through the currents' low-pass, as the torque
        equation's other side went (Gautier's parallel filtering: the friction is nonlinear
        in q̇, and a sign change of q̇ shows in the filtered current smoothed, not sharp; a
        q̇ low-passed first would be filtered twice)."""
        if self.smooth is None or self.qd_friction is None:
            return friction.regressor(self.qd, servo)
        key = (friction.steepness, friction.stribeck_velocity)
        columns = self._shape_columns.get(key)
        if columns is None:                      # the columns without the load's, one shape kept
            columns = self.smooth(Friction("sigmoid", *key).regressor(self.qd_friction))
            self._shape_columns.clear()
            self._shape_columns[key] = columns
        if friction.kind != "load":
            return columns
        assert servo is not None, "the load model's column needs the transmitted torque"
        load = self.smooth(np.abs(servo) * friction.sign(self.qd_friction))
        return np.concatenate([columns, load[..., None]], axis=-1)

    def prepare(self, dynamics: ArmDynamics, base: BaseParameters) -> None:
        self.Y = dynamics.regressor(self.q, self.qd, self.qdd, base.independent)
        self.J = dynamics.sensor_jacobians(self.q)
        self.external = np.einsum("nkj,nk->nj", self.J, self.wrench)

    def with_acceleration_lag(self, dynamics: ArmDynamics, period: float) -> Arrays:
        """These frames with the acceleration lags' columns −M(q)_{·i} q⃛_i (the module
        docstring), M from `dynamics`, q⃛ from q̈ by central differences per episode."""
        jerk = np.zeros_like(self.qdd)
        for a, b in zip(self.starts[:-1], self.starts[1:]):
            if b - a > 2:
                jerk[a:b] = np.gradient(self.qdd[a:b], period, axis=0)
        out = copy.copy(self)
        out.lag_columns = -dynamics.mass_matrices(self.q) * jerk[:, None, :]
        return out

    def lag_torque(self, lags: np.ndarray) -> np.ndarray:
        """The acceleration lags' torque Σ_i δ_i (−M_{·i} q⃛_i) (n, 6); zeros without columns."""
        if not self.lag_columns.size:
            return np.zeros_like(self.current)
        return self.lag_columns @ lags

    def lagged(self, lag: float) -> Arrays:
        """The frames as a current that lags the positions by `lag` frames sees them: every
        signal but the current, and the regressors, blended with the frame before
        (observer.lagged). A drive that reports its current averaged over the period (the
        simulator's, and real drives' filters) lags by about half a frame."""
        if lag == 0.0:
            return self
        s = self.starts
        return Arrays(lagged(self.q, s, lag), lagged(self.qd, s, lag), lagged(self.qdd, s, lag), self.current,
                      lagged(self.wrench, s, lag), s, lagged(self.Y, s, lag),
                      lagged(self.lag_columns, s, lag) if self.lag_columns.size else self.lag_columns,
                      lagged(self.J, s, lag), lagged(self.external, s, lag), self.smooth,
                      None if self.qd_friction is None else lagged(self.qd_friction, s, lag))

    def __len__(self) -> int:
        return len(self.q)


@dataclass
class Fit:
    beta: np.ndarray
    gains: np.ndarray
    friction: Friction
    prior: float
    residual_rms: np.ndarray           # per joint, Nm, on the training split
    held: tuple[str, ...] = ()         # base parameters held at their bound (0), with the free fit's value
    score: float = math.inf            # validation: residual_score
    validation_rms: np.ndarray = field(default_factory=lambda: np.zeros(6))
    lag: float = 0.0                   # frames the currents lag the positions (Arrays.lagged)
    # s per joint: its acceleration in the current lags the positions' (module docstring)
    acceleration_lag: np.ndarray = field(default_factory=lambda: np.zeros(6))


class Problem:
    """The training split's normal-equation blocks per joint, for many fits. The shared
    columns are the base parameters' and, where the data has them, the acceleration lags'."""

    def __init__(self, data: Arrays, base: BaseParameters, cad_beta: np.ndarray) -> None:
        self.data, self.base, self.cad_beta = data, base, cad_beta
        Y, i, t = data.Y, data.current, data.external
        if data.lag_columns.size:
            Y = np.concatenate([Y, data.lag_columns], axis=2)
        self.rb = base.count                                        # β; then the lags
        self.r = Y.shape[2]
        self.Yt = np.ascontiguousarray(Y.transpose(1, 2, 0))        # (6, r, n): per joint for BLAS
        # per joint: Y_jᵀY_j, Y_jᵀi_j, Y_jᵀτ_j, i_jᵀi_j, i_jᵀτ_j, τ_jᵀτ_j
        self.YY = self.Yt @ self.Yt.transpose(0, 2, 1)
        self.Yi = np.einsum("njk,nj->jk", Y, i)
        self.Ytau = np.einsum("njk,nj->jk", Y, t)
        self.ii = np.einsum("nj,nj->j", i, i)
        self.it = np.einsum("nj,nj->j", i, t)
        self.tt = np.einsum("nj,nj->j", t, t)

    def solve(self, friction: Friction, prior: float, servo: np.ndarray | None,
              bounded: np.ndarray | None = None) -> Fit:
        """The parameters for one friction model's hyperparameters and prior weight
        (`servo`: τ_s for the load column), the error taken in the measured current.

        k i sits on the regressor side of the torque equation, and the current's noise there
        biases k towards zero by the noise's share of what the other columns leave of i (for
        joint 6, whose external torque is small, several per cent). So: a first joint least
        squares for k, then coordinate descent on Σ_j w_j² |i_j − (Y_j β + Φ_j f_j − τ_j)/k_j|²,
        the paper's current-level identification (its eq. 3) — β and f by weighted least
        squares given k (the current's error scaled by k on the left), then each 1/k_j by
        regressing i_j on the model torque — until k settles. Every sum comes from the
        per-joint blocks: no pass over the frames inside the iteration. `bounded`: indices
        of β held >= 0 (bounded least squares in the β, f step)."""
        d, r = self.data, self.r
        Phi = d.friction_columns(friction, servo)                # (n, 6, nf)
        nf = Phi.shape[2]
        Pj = np.ascontiguousarray(Phi.transpose(1, 0, 2))        # (6, n, nf)
        Yp = self.Yt @ Pj
        ip = (d.current.T[:, None, :] @ Pj)[:, 0]
        pp = Pj.transpose(0, 2, 1) @ Pj
        pt = (d.external.T[:, None, :] @ Pj)[:, 0]
        m = r + 6 * nf                                          # [β, f_1 .. f_6]
        fcols = [slice(r + nf * j, r + nf * (j + 1)) for j in range(6)]

        def ridge(G: np.ndarray, h: np.ndarray) -> None:
            if prior > 0:
                rb = self.rb
                add = prior * np.diag(G)[:rb]
                G[:rb, :rb] += np.diag(add)
                h[:rb] += add * self.cad_beta

        def solve(G: np.ndarray, h: np.ndarray) -> np.ndarray:
            scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
            return np.linalg.lstsq(G / np.outer(scale, scale), h / scale, rcond=1e-12)[0] / scale

        # the joint least squares, rows [−Y_j, i_j, −Φ_j] [β, k, f] = −τ_j: the first k
        G = np.zeros((m + 6, m + 6))
        h = np.zeros(m + 6)
        for j in range(6):
            kj, fj = m + j, fcols[j]
            G[:r, :r] += self.YY[j]
            G[:r, kj] -= self.Yi[j]
            G[kj, :r] -= self.Yi[j]
            G[:r, fj] += Yp[j]
            G[fj, :r] += Yp[j].T
            G[kj, kj] += self.ii[j]
            G[kj, fj] -= ip[j]
            G[fj, kj] -= ip[j]
            G[fj, fj] += pp[j]
            h[:r] += self.Ytau[j]
            h[kj] -= self.it[j]
            h[fj] += pt[j]
        ridge(G, h)
        k = solve(G, h)[m:]
        k = np.where(np.abs(k) > 1e-9, k, 1.0)
        sigma = np.ones(6)                                      # the current's residual RMS per joint, A
        for _ in range(CURRENT_LEVEL_PASSES):
            # β, f given k: rows [Y_j, Φ_j] [β, f_j] = k_j i_j + τ_j, weighted 1/(k_j σ_j)
            G = np.zeros((m, m))
            h = np.zeros(m)
            for j in range(6):
                w2 = 1.0 / (k[j] * sigma[j]) ** 2
                fj = fcols[j]
                G[:r, :r] += w2 * self.YY[j]
                G[:r, fj] += w2 * Yp[j]
                G[fj, :r] += w2 * Yp[j].T
                G[fj, fj] += w2 * pp[j]
                h[:r] += w2 * (k[j] * self.Yi[j] + self.Ytau[j])
                h[fj] += w2 * (k[j] * ip[j] + pt[j])
            ridge(G, h)
            u = solve(G, h)
            if bounded is not None and len(bounded) and (u[bounded] < 0).any():
                u = solve_bounded(G, h, bounded)
            beta = u[:r]
            # 1/k_j given β, f: i_j against the model torque y_j = Y_j β + Φ_j f_j − τ_j
            before = k.copy()
            for j in range(6):
                f = u[fcols[j]]
                yi = beta @ self.Yi[j] + f @ ip[j] - self.it[j]
                yy = (beta @ self.YY[j] @ beta + 2 * beta @ Yp[j] @ f + f @ pp[j] @ f
                      - 2 * beta @ self.Ytau[j] - 2 * f @ pt[j] + self.tt[j])
                c = yi / yy if yy > 0 else 1.0 / k[j]
                k[j] = 1.0 / c if abs(c) > 1e-12 else k[j]
                ee = self.ii[j] - 2 * c * yi + c * c * yy            # |i_j − c y_j|²
                sigma[j] = max(math.sqrt(max(ee, 0.0) / len(d)), 1e-9)
            if np.abs(k / before - 1).max() < 1e-7:
                break
        values = np.stack([u[fcols[j]] for j in range(6)])
        lags = beta[self.rb:].copy() if r > self.rb else np.zeros(6)
        return Fit(beta[:self.rb].copy(), k.copy(), friction.with_values(values), prior, np.abs(k) * sigma,
                   acceleration_lag=lags)


def solve_bounded(G: np.ndarray, h: np.ndarray, bounded: np.ndarray) -> np.ndarray:
    """min ½ uᵀGu − hᵀu with u[bounded] >= 0: as least squares ‖R u − c‖² (G = RᵀR, c = R⁻ᵀh,
    columns scaled), by bounded-variable least squares."""
    scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
    Gs = G / np.outer(scale, scale)
    R = scipy.linalg.cholesky(Gs + 1e-12 * np.eye(len(G)))
    c = scipy.linalg.solve_triangular(R, h / scale, trans="T")
    lower = np.full(len(G), -np.inf)
    lower[bounded] = 0.0
    return lsq_linear(R, c, bounds=(lower, np.inf), method="bvls").x / scale


def predicted_external(fit: Fit, data: Arrays) -> np.ndarray:
    """τ_ext = Yβ − τ_s(i) (n, 6), τ_s from the measured current as online."""
    return data.Y @ fit.beta - fit.friction.servo_torque(data.qd, fit.gains * data.current)


def residual_score(fit: Fit, data: Arrays, scale: np.ndarray, *, in_current: bool = False) -> float:
    """How well a fit explains other frames of the same signals: the mean over joints of the
    torque residual k i − Yβ − τ_f + τ_ext's RMS, each over the joint's torque scale (the
    hyperparameters' criterion: a model of the drives, judged as one). `in_current`: the
    residual over k, each joint's over its current's std, which does not change when every
    parameter is scaled alike (the criterion for data without an external torque, whose
    torque residual a fit would shrink by shrinking all of them)."""
    servo = data.Y @ fit.beta + data.lag_torque(fit.acceleration_lag) - data.external
    friction = (data.friction_columns(fit.friction, servo) * fit.friction.values()).sum(-1)
    residual = fit.gains * data.current - servo - friction
    if in_current:
        residual = residual / np.abs(fit.gains)
        scale = np.maximum(data.current.std(axis=0), 1e-9)
    return float(np.mean(np.sqrt(np.mean(residual ** 2, axis=0)) / scale))


def wrench_score(estimate: np.ndarray, measured: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean over axes of RMSE / the label's std, RMSE per axis)."""
    rmse = np.sqrt(np.mean((estimate - measured) ** 2, axis=0))
    return float(np.mean(rmse / np.maximum(measured.std(axis=0), 1e-9))), rmse


@dataclass
class Identified:
    """What `identify` found and wrote."""

    path: Path
    fit: Fit
    theta: np.ndarray
    cad: np.ndarray
    base: BaseParameters
    gain: float
    condition: float
    report: str
    meta: dict


Progress = Callable[[str], None]


def _scene(release: str | Path, names: tuple[str, ...], config: IdentifyConfig,
           notify: Notify | None = None) -> tuple[str, str | None]:
    """The robot description and tool the configs' logs were recorded with (the manifest's
    sources say; an older release: vs060 with the sphere unless the config names them)."""
    manifest = read_manifest(release)
    episodes = {e for c in names for ids in (manifest.get("splits", {}).get(c) or {}).values() for e in ids}
    sources = [s for s in manifest.get("sources", []) if not episodes or s.get("episode") in episodes]
    descriptions = {s.get("description") for s in sources if s.get("description")}
    tools = {s.get("tool") for s in sources if "tool" in s}
    if len(descriptions) > 1 or len(tools) > 1:
        raise DataError(f"the configs {', '.join(names)} mix robots or tools ({sorted(map(str, descriptions))}, "
                        f"{sorted(map(str, tools))}): one identification is of one arm with one tool; name configs "
                        "of one in --configs")
    description = config.description or next(iter(descriptions), None) or "vs060"
    if config.tool != "release":
        tool = config.tool
    elif tools:
        tool = next(iter(tools))
    else:
        tool = "sphere50"
        notify_or_warn(notify, f"{release} does not record the robot and tool its logs were made with (a release "
                               f"converted before it did, or from bags): identified as {description} with the "
                               "sphere50 tool; its CAD values are the prior and the reference")
    return description, tool


def identify(release: str | Path, configs: str | tuple[str, ...], config: IdentifyConfig, out: str | Path, *,
             overwrite: bool = False, verify: bool = True, notify: Notify | None = None,
             progress: Progress | None = None) -> Identified:
    """Identify on `configs` of `release` and write the run to `out` (see the module docstring)."""
    from ftcollect.dynamics.run import describe_fit, save_dynamics_run
    from ftcollect.train.rundir import check_run_dir

    say = progress or (lambda text: None)
    names = parse_configs(configs)
    check_run_dir(out, overwrite)
    begin = time.perf_counter()
    train_frames = load(release, names, "train", INPUTS, verify=verify)
    train_frames, val_frames, validation = validation_frames(release, names, INPUTS, train_frames, verify, notify)
    description, tool = _scene(release, names, config, notify)
    try:
        robot = RobotModel.load(SceneConfig(robot=description, tool=tool))     # type: ignore[arg-type]
    except (ValueError, TypeError) as exc:
        raise DataError(f"the arm of {release} ({description}, tool {tool}) cannot be loaded: {exc}") from exc
    dynamics = ArmDynamics(robot)
    base = dynamics.base_parameters()
    cad_beta = base.of(dynamics.cad)
    period = train_frames.period or 0.01
    cutoff = float(((read_manifest(release).get("converter") or {}).get("derivative") or {}).get("cutoff", 10.0))
    train, val = Arrays.of(train_frames).zero_phase(period, cutoff), Arrays.of(val_frames)
    val_offline = val.zero_phase(period, cutoff)
    for part in (train, val, val_offline):
        part.prepare(dynamics, base)
    if config.acceleration_lag:                  # once: each lag blends them as the regressors
        train = train.with_acceleration_lag(dynamics, period)
        val_offline = val_offline.with_acceleration_lag(dynamics, period)
    torque_scale = np.maximum((train.Y @ cad_beta).std(axis=0), 1e-6)    # each joint's share in the score
    # without pushes (no external torque beyond the label's noise) the torque equation is
    # homogeneous: only the CAD prior sets the scale between current and torque
    pushed = float(np.sqrt(np.mean(train.external ** 2))) > UNPUSHED * float(np.sqrt(np.mean(torque_scale ** 2)))
    if not pushed:
        kept = tuple(p for p in config.prior if p > 0)
        if not kept:
            raise DataError(f"{', '.join(names)} holds no external torque (nobody pushed on the tool), so the "
                            "currents' scale to torque is free and only the CAD prior fixes it: give a prior weight "
                            "above 0 (IdentifyConfig.prior), or add data with pushes (fsds)")
        config = replace(config, prior=kept)
        say("no external torque in the data (no pushes): the CAD prior sets the scale of the torque constants; "
            "prior weights above 0 only, chosen on the residual in current units")
    say(f"regressors of {len(train):,} training and {len(val):,} validation frames: {base.count} base parameters "
        f"({time.perf_counter() - begin:.1f} s)")
    priors = sorted(config.prior)
    middle = priors[len(priors) // 2]
    steps = sorted(config.steepness)
    speeds = sorted(config.stribeck_velocity)

    def fit_at(lag: float) -> tuple[Callable[..., Fit], Problem]:
        lag_train, lag_val, lag_offline = train.lagged(lag), val.lagged(lag), val_offline.lagged(lag)
        problem = Problem(lag_train, base, cad_beta)
        val_maps = wrench_maps(lag_val.J)

        def fit_one(steep: float, vs: float, prior: float, bounded: np.ndarray | None = None) -> Fit:
            fit = problem.solve(Friction("sigmoid", steep, vs), prior, None, bounded)
            for _ in range(LOAD_PASSES if config.friction == "load" else 0):
                servo = lag_train.Y @ fit.beta + lag_train.lag_torque(fit.acceleration_lag) - lag_train.external
                fit = problem.solve(Friction(config.friction, steep, vs), prior, servo, bounded)
            fit.score = residual_score(fit, lag_offline, torque_scale, in_current=not pushed)
            estimate = np.einsum("nij,nj->ni", val_maps, predicted_external(fit, lag_val))
            fit.validation_rms = wrench_score(estimate, val.wrench)[1]
            fit.lag = lag
            return fit
        return fit_one, problem

    # the currents' lag at the middle friction shape and prior weight; then, at that lag, the
    # friction's shape at the middle prior weight, then the prior weight for that shape
    lag, (fit_one, problem) = config.lag[0], fit_at(config.lag[0])
    if len(config.lag) > 1:
        scores = {lag: fit_one(steps[len(steps) // 2], speeds[len(speeds) // 2], middle).score}
        for other in config.lag[1:]:           # (one lag's arrays held at a time)
            candidate = fit_at(other)
            scores[other] = candidate[0](steps[len(steps) // 2], speeds[len(speeds) // 2], middle).score
            if scores[other] < scores[lag]:
                lag, (fit_one, problem) = other, candidate
            del candidate
        say("the currents' lag on validation: " + ", ".join(f"{v:g} frame {scores[v]:.4f}" for v in config.lag)
            + f"; {lag:g} ({time.perf_counter() - begin:.1f} s)")
    shapes = [fit_one(steep, vs, middle) for steep in config.steepness for vs in config.stribeck_velocity]
    shape = min(shapes, key=lambda f: f.score).friction
    best = min([fit_one(shape.steepness, shape.stribeck_velocity, p) for p in priors if p != middle]
               + [min(shapes, key=lambda f: f.score)], key=lambda f: f.score)
    say(f"least squares over {len(shapes)} friction shapes and {len(priors)} prior weights "
        f"({time.perf_counter() - begin:.1f} s)")
    signed = base.sign_bounded()
    if config.consistent and (best.beta[signed] < 0).any():
        free = best
        best = fit_one(free.friction.steepness, free.friction.stribeck_velocity, free.prior, signed)
        labels = base.labels()
        best.held = tuple(f"{labels[k]} (free fit: {free.beta[k]:.3g})" for k in signed
                          if free.beta[k] < 0 and best.beta[k] <= 1e-12)
        say(f"held at >= 0: {', '.join(best.held)}")
    theta = base.lift(best.beta, dynamics.cad)
    try:
        identified = dynamics.with_parameters(theta)
        identified.check()
    except DynamicsError as exc:
        raise DataError(f"{exc} (the data of {', '.join(names)} does not pin the parameters down: give more or more "
                        "varied motion)") from exc
    gain, gain_scores = _choose_gain(identified, best, val, period, config.gains)
    say(f"observer gain {gain:g} 1/s on validation ({time.perf_counter() - begin:.1f} s)")
    # the conditioning of the problem solved: the weighted, column-scaled regressor
    condition = _condition(problem, best)
    report = describe_fit(best, theta, dynamics.cad, base, cad_beta, robot, condition, gain, gain_scores,
                          physically_consistent(theta, dynamics.joints), len(train), len(val))
    meta: dict[str, Any] = {
        "model": {"kind": "gmo", "friction": best.friction.kind, "observer_gain": gain},
        "identify": config.as_dict(),
        "inputs": list(INPUTS),
        "target": list(AXES),
        "dataset": release_ref(release, names).as_dict(),
        "frames": {"train": len(train), "validation": len(val)},
        "validation": validation,
        "verified": verify,
        "signals": signal_settings(release, train_frames),
        "robot": {"description": description, "tool": tool, "model_hash": robot.model_hash},
        "metrics": {"validation_wrench_rmse": best.validation_rms.tolist(),
                    "held_at_bound": list(best.held),
                    "validation_score": best.score,
                    "residual_rms_nm": best.residual_rms.tolist(),
                    "condition_number": condition,
                    "observer_gain_scores": gain_scores,
                    "seconds": time.perf_counter() - begin},
    }
    path = save_dynamics_run(out, meta, best, theta, base, cad_beta, dynamics.cad, report, overwrite=overwrite)
    return Identified(path, best, theta, dynamics.cad, base, gain, condition, report, meta)


def _choose_gain(dynamics: ArmDynamics, fit: Fit, val: Arrays, period: float, gains: tuple[float, ...]
                 ) -> tuple[float, dict[str, float]]:
    """The observer gain of `gains` whose wrench error on the validation split is least,
    with each one's score; the observer runs every gain at once over the episodes."""
    r_all, maps = external_torques(dynamics, fit.gains, fit.friction, val.q, val.current, val.starts, period,
                                   gains)
    scores = {}
    for g, r in zip(gains, r_all):
        scores[f"{g:g}"] = wrench_score(np.einsum("nij,nj->ni", maps, r), val.wrench)[0]
    best = min(gains, key=lambda g: scores[f"{g:g}"])
    return float(best), scores


def _condition(problem: Problem, fit: Fit) -> float:
    """The condition number of the column-scaled base regressor of the training split
    (the inertial part of the problem; friction and gains are one joint's columns each)."""
    G = problem.YY.sum(axis=0)[:problem.rb, :problem.rb]
    scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
    ev = np.linalg.eigvalsh(G / np.outer(scale, scale))
    return float(math.sqrt(max(ev[-1], 0.0) / max(ev[0], 1e-300)))
