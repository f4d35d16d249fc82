"""Exciting trajectories for identification: finite Fourier series per joint around a centre
posture (Swevers et al., "Optimal robot excitation and identification", IEEE T-RA 13(5),
1997; as used for a real arm by Gaz et al., "Dynamic identification of the Franka Emika
Panda robot", IEEE RA-L 4(4), 2019).

    q_j(t) = c_j + w(t) s_j F_j(t),   F_j(t) = sum_k a_jk sin(k w_f t) + b_jk cos(k w_f t)

F_j is zero-mean and periodic (base frequency f_f, H harmonics, coefficients drawn from the
seed with amplitudes falling as 1/k); w(t) is a quintic smoothstep that rises from 0 to 1 over
the first `ramp_s` seconds and falls back over the last, so the motion starts and ends at rest
on the centre with zero acceleration. Each joint's scale s_j is the largest (of its own speed
and acceleration limits) for which every sample passes the check a recorded motion must pass
(planners/motion_check.py: joint limits, speeds, collisions, the tool tip inside the IK
class's box grown by the check's margin) and stays on the class's IK branch. Unlike the planned rest-to-rest moves of
fsds, whose cruise speed makes the viscous friction column nearly a multiple of the Coulomb
column, the sinusoids sweep every speed up to the limit, so viscous and Coulomb friction
separate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ftcollect.planners.collision import CollisionChecker
from ftcollect.planners.motion_check import check_trajectory
from ftcollect.planners.timing import JointLimits, JointTrajectory

# the search checks one period of the periodic part, every 50 ms (a 1 Hz sinusoid, the top
# harmonic by default, moves 1.2 % of its amplitude about its extreme in 25 ms); the chosen
# scales are then checked on every sample of the whole windowed trajectory
_SEARCH_STEP = 0.05
_BISECTIONS = 12
_SWEEPS = 5
_GROWTH = 1.1


@dataclass(frozen=True)
class FourierExcitation:
    """Coefficients of one exciting trajectory: a, b (n, H) per unit scale; f_f Hz."""

    centre: np.ndarray        # (n,) rad
    a: np.ndarray             # (n, H) rad
    b: np.ndarray             # (n, H) rad
    base_frequency: float     # Hz
    ramp_s: float             # s of the rise and of the fall

    @classmethod
    def random(cls, centre: np.ndarray, limits: JointLimits, rng: np.random.Generator, *, harmonics: int = 5,
               base_frequency: float = 0.2, ramp_s: float = 2.5) -> FourierExcitation:
        """Random coefficients, normalised so that at scale 1 each joint's largest speed or
        acceleration of the periodic part reaches its limit."""
        n = len(centre)
        k = np.arange(1, harmonics + 1)
        a = rng.standard_normal((n, harmonics)) / k
        b = rng.standard_normal((n, harmonics)) / k
        w = 2 * np.pi * base_frequency * k
        t = np.linspace(0.0, 1.0 / base_frequency, 2000, endpoint=False)
        phase = np.outer(t, w)                                          # (T, H)
        speed = np.abs(np.cos(phase) @ (a * w).T - np.sin(phase) @ (b * w).T).max(axis=0)
        accel = np.abs(np.sin(phase) @ (a * w * w).T + np.cos(phase) @ (b * w * w).T).max(axis=0)
        unit = 1.0 / np.maximum(speed / limits.velocity, accel / limits.acceleration)
        return cls(centre=np.asarray(centre, dtype=float), a=a * unit[:, None], b=b * unit[:, None],
                   base_frequency=base_frequency, ramp_s=ramp_s)

    def sample(self, scale: np.ndarray, period: float, count: int, *, window: bool = True) -> JointTrajectory:
        """`count` samples every `period` s from t = period, each joint's periodic part times
        scale (n,); the last sample is the centre, at rest (window=False: the periodic part
        alone, never at rest)."""
        t = np.arange(1, count + 1) * period
        duration = t[-1]
        k = np.arange(1, self.a.shape[1] + 1)
        w = 2 * np.pi * self.base_frequency * k
        phase = np.outer(t, w)
        s, c = np.sin(phase), np.cos(phase)
        a, b = self.a * scale[:, None], self.b * scale[:, None]
        f = s @ a.T + c @ b.T
        fd = c @ (a * w).T - s @ (b * w).T
        fdd = -(s @ (a * w * w).T + c @ (b * w * w).T)
        if window:
            g, gd, gdd = _window(t, duration, min(self.ramp_s, duration / 2))
        else:
            g, gd, gdd = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
        q = self.centre + g[:, None] * f
        qd = g[:, None] * fd + gd[:, None] * f
        qdd = g[:, None] * fdd + 2 * gd[:, None] * fd + gdd[:, None] * f
        return JointTrajectory(t=t, q=q, qd=qd, qdd=qdd)


def _window(t: np.ndarray, duration: float, ramp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quintic smoothstep rise over [0, ramp] and fall over [duration - ramp, duration],
    with its first two derivatives: 0 -> 1 -> 0, at rest and unaccelerated at both ends."""
    up = np.clip(t / ramp, 0.0, 1.0)
    down = np.clip((duration - t) / ramp, 0.0, 1.0)
    rising = t < duration - ramp
    x = np.where(rising, up, down)
    sign = np.where(rising, 1.0, -1.0)
    moving = (x > 0) & (x < 1)
    g = x ** 3 * (10 - 15 * x + 6 * x * x)
    gd = np.where(moving, 30 * x * x * (1 - x) ** 2 / ramp, 0.0) * sign
    gdd = np.where(moving, 60 * x * (1 - x) * (1 - 2 * x) / ramp ** 2, 0.0)
    return g, gd, gdd


@dataclass(frozen=True)
class ExcitationCheck:
    """What a sample of an exciting trajectory must pass (a recorded motion's check)."""

    position_limits: np.ndarray                         # (n, 2) rad
    limits: JointLimits
    checker: CollisionChecker
    tip: Callable[[np.ndarray], np.ndarray]
    box: tuple[np.ndarray, np.ndarray]
    margin: float
    on_branch: Callable[[np.ndarray], bool]             # q stays in the IK class

    def reason(self, traj: JointTrajectory) -> str | None:
        """None when every sample passes; else the first reason it does not."""
        reason = check_trajectory(traj, self.position_limits, self.limits, self.checker, tip=self.tip,
                                  box=self.box, margin=self.margin)
        if reason is not None:
            return reason
        fast = np.abs(traj.qdd) > self.limits.acceleration * 1.001
        if fast.any():
            k, j = np.argwhere(fast)[0]
            return (f"setpoint at t={traj.t[k]:.3f} s accelerates joint {j + 1} at {abs(traj.qdd[k, j]):.3f} "
                    f"rad/s^2, over its limit of {self.limits.acceleration[j]:.3f}")
        for k in range(len(traj.q)):
            if not self.on_branch(traj.q[k]):
                return f"setpoint at t={traj.t[k]:.3f} s leaves the IK class's branch"
        return None


def fit_scales(excitation: FourierExcitation, check: ExcitationCheck, period: float, count: int) -> np.ndarray:
    """The largest scale of each joint (n,) in [0, 1] for which the sampled trajectory passes
    `check`: each joint's speed and acceleration cap first, then one common scale by
    bisection, then each joint's own grown in turn (Swevers' optimisation of the
    coefficients replaced by this search, which keeps the random coefficients and only sizes
    them). Zeros when even a small motion fails."""
    n = len(excitation.centre)
    coarse = int(round(1.0 / (excitation.base_frequency * _SEARCH_STEP)))
    # speed and acceleration are linear in each joint's scale: the whole windowed trajectory
    # at scale 1 gives each joint's cap exactly (the window's rise and fall add w' F)
    unit = excitation.sample(np.ones(n), period, count)
    over = np.maximum(np.abs(unit.qd).max(axis=0) / check.limits.velocity,
                      np.abs(unit.qdd).max(axis=0) / check.limits.acceleration)
    cap = np.minimum(1.0, 0.999 / np.maximum(over, 1e-12))

    def passes(scale: np.ndarray) -> bool:
        return check.reason(excitation.sample(scale, _SEARCH_STEP, coarse, window=False)) is None

    scale = cap * _largest(lambda s: passes(cap * s), 0.0)
    # coordinate ascent, sweeps until no joint grows: the joints share the box, and one
    # joint's motion can make room for another's (their tip motions cancel at the moment
    # that bounded it)
    for _ in range(_SWEEPS):
        before = scale.copy()
        for j in range(n):
            trial = scale.copy()

            def with_joint(s: float, j: int = j) -> bool:
                trial[j] = s
                return passes(trial)
            scale[j] = _largest(with_joint, scale[j], cap[j])
        if (scale <= before * 1.005).all():
            break

    # back off until every sample of the whole trajectory passes (the coarse check may miss
    # one between its points): the largest common factor that does, by bisection
    def whole(factor: float) -> bool:
        return check.reason(excitation.sample(scale * factor, period, count)) is None
    if whole(1.0):
        return scale
    low = 0.5
    while not whole(low):
        low /= 2
        if low < 1e-3:
            return np.zeros(n)
    high = 1.0
    for _ in range(8):                       # within 1/256 of the bracket [low, 1] found above
        mid = (low + high) / 2
        low, high = (mid, high) if whole(mid) else (low, mid)
    return scale * low


def _largest(passes: Callable[[float], bool], low: float, high: float = 1.0) -> float:
    """The largest s in [low, high] with passes(s) (assumed to hold at low) before the first
    failure above low: grown by 10 % steps while it passes (a joint's feasible scales need
    not be one interval: another joint's motion can cancel its tip's excursion), then that
    step bisected."""
    if passes(high):
        return high
    top = high
    step = max(low, 0.01 * top)
    while step * _GROWTH < top:
        trial = step * _GROWTH
        if not passes(trial):
            high = trial
            break
        step = low = trial
    for _ in range(_BISECTIONS):
        mid = (low + high) / 2
        if passes(mid):
            low = mid
        else:
            high = mid
    return low
