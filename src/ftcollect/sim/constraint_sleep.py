"""Constraint sleep: skip the physics stages that cannot find anything this control period.

MuJoCo runs collision detection (broad and narrow phase) and builds joint-limit
constraints at every physics step, even when no geoms are near each other and no joint is
near its limit: in free motion that is ~40 % of a step. Once per control period this
module decides, from a guard check, what can possibly engage during the period:

- ALL: some pair of geoms that collide dynamically (robot links, the tool against the
  arm) is within reach: everything on, as compiled.
- PAIRS: only tool/fixture <pair>s are within reach (the tool on the plate or in a hole):
  contacts on, but the dynamic geoms leave the broad phase.
- OFF: nothing is within reach: no collision detection; and while no joint can reach its
  limit either, no constraint stage at all.

"Within reach" is conservative: the guard check (`mj_collision` on a copy of the model
with every margin widened to GUARD_DISTANCE) gives the distance of every pair closer than
that; the bound on how much closer two geoms can get in one period is
1.25 T sum_i reach_i max(|qd_i|, |slope_i|), with reach_i a bound on how far any colliding
geom moved by joint i can be from its axis (RobotModel.joint_reach). The clearance found
is spent period by period and the guard runs again only when it is used up. What is skipped would have found
nothing, so trajectories are bit-identical with and without the sleep (tested).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from ftcollect.kernels import LimitClearance

_CONTACT = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
_CONSTRAINT = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
OFF, PAIRS, ALL = 0, 1, 2
_COLLISION_BITS = ("geom_contype", "geom_conaffinity", "body_contype", "body_conaffinity")


class ConstraintSleep:
    """Decides, once per control period, which constraint stages of `m` run (see module)."""

    GUARD_DISTANCE = 0.06   # m, how far the guard check looks
    ACCELERATION_SLACK = 1.25

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, n: int, period: float,
                 tool_geoms: np.ndarray, fixture_geoms: np.ndarray,
                 position_limits: np.ndarray, reach: np.ndarray) -> None:
        self._m, self._d = m, d
        self._qpos, self._qvel = d.qpos[:n], d.qvel[:n]
        self._guard = copy.copy(m)
        # a dynamic pair's margin is the sum of its geoms' margins
        self._guard.geom_margin[:] = self.GUARD_DISTANCE / 2
        self._guard.pair_margin[:] = self.GUARD_DISTANCE
        self._collision_bits = {name: getattr(m, name).copy() for name in _COLLISION_BITS}
        self._travel_per_speed = self.ACCELERATION_SLACK * period * np.asarray(reach)
        self._angle_per_speed = self.ACCELERATION_SLACK * period
        ids = np.arange(m.ngeom)
        self._tool = np.isin(ids, tool_geoms)
        self._fixture = np.isin(ids, fixture_geoms)
        self._clearance = 0.0          # m the sleeping geom pairs may still close
        self._limit_clearance = LimitClearance(position_limits)
        self.mode = ALL
        self.awake_periods = 0         # periods with collision detection on
        self._constraint_off = False
        self._apply(ALL)

    def before_step(self, slope: np.ndarray) -> None:
        """Set the model's flags for the coming period, from the present state and the
        commanded slope (n,) rad/s of the servo's ramp."""
        speed = np.maximum(np.abs(self._qvel), np.abs(slope))
        travel = float(speed @ self._travel_per_speed)
        if self._clearance > travel:
            self._clearance -= travel           # nothing asleep can touch this period
        else:
            self._guard_check(self._d, travel)
        if self.mode != OFF:
            self.awake_periods += 1
            return
        # no joint can reach a limit in the coming period: the constraint stage can sleep
        turn = float(speed.max()) * self._angle_per_speed
        limits = self._limit_clearance
        clear = not limits.spend(turn)
        if not clear:
            limits.measure(self._qpos)
            clear = not limits.spend(turn)
        if clear:
            if not self._constraint_off:
                self._m.opt.disableflags |= _CONSTRAINT
                self._constraint_off = True
        elif self._constraint_off:
            self._m.opt.disableflags &= ~_CONSTRAINT
            self._constraint_off = False

    def _guard_check(self, d: mujoco.MjData, travel: float) -> None:
        # every pair within GUARD_DISTANCE, with its distance; geom poses are those of the
        # last physics step, which the acceleration slack on the travel covers
        mujoco.mj_collision(self._guard, d)
        dynamic_clear = pair_clear = self.GUARD_DISTANCE
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            dist = d.contact.dist[: d.ncon]
            paired = self._tool[geoms].any(axis=1) & self._fixture[geoms].any(axis=1)
            if paired.any():
                pair_clear = float(dist[paired].min())
            if not paired.all():
                dynamic_clear = float(dist[~paired].min())
        near = 2.0 * travel
        if dynamic_clear <= near:
            mode, self._clearance = ALL, 0.0
        elif pair_clear <= near:
            mode, self._clearance = PAIRS, dynamic_clear - travel
        else:
            mode, self._clearance = OFF, min(dynamic_clear, pair_clear) - travel
        if mode != self.mode:
            self._apply(mode)

    def _apply(self, mode: int) -> None:
        m = self._m
        if mode == OFF:
            m.opt.disableflags |= _CONTACT
        else:
            m.opt.disableflags &= ~_CONTACT
            if self._constraint_off:
                m.opt.disableflags &= ~_CONSTRAINT
                self._constraint_off = False
                self._limit_clearance.reset()
        dynamic = mode == ALL
        for name, saved in self._collision_bits.items():
            getattr(m, name)[:] = saved if dynamic else 0
        self.mode = mode
