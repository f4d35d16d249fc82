"""Collision checking of joint configurations on the scene MuJoCo simulates.

The planner's collision model is the simulator's scene (robots/scene.py): robot links,
sensor and tool against the table, the fixtures and each other, with MuJoCo's own contact
filtering (adjacent links, excluded pairs). A configuration is in collision when any pair
is closer than `clearance`.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from ftcollect.robots.model import RobotModel


class CollisionChecker:
    """`in_collision(q)` on a private copy of the model (thread-unsafe; one kinematics and
    collision pass).

    `distance(q)` gives the smallest distance between any two geoms that can touch, up to
    `horizon` (m), from a second copy whose margins are the horizon: what conservative
    advancement along a motion needs.
    """

    def __init__(self, model: RobotModel, clearance: float = 0.005, horizon: float = 0.05) -> None:
        self.model = model
        self.clearance = clearance
        self.horizon = horizon
        self._m = self._widened(model, clearance)
        self._d = mujoco.MjData(self._m)
        self._qpos = self._d.qpos[: model.nq]
        self._mh = self._widened(model, horizon)
        self._dh = mujoco.MjData(self._mh)
        self._qpos_h = self._dh.qpos[: model.nq]
        self.checks = 0

    @staticmethod
    def _widened(model: RobotModel, margin: float) -> mujoco.MjModel:
        m = copy.copy(model.mj)
        # a pair is reported when closer than the sum of its geoms' margins (pairs: its own)
        m.geom_margin[:] = margin / 2
        m.pair_margin[:] = margin
        return m

    def distance(self, q: np.ndarray) -> float:
        """Smallest distance (m) between geoms that can touch at q, capped at the horizon;
        negative when they interpenetrate."""
        self.checks += 1
        self._qpos_h[:] = q
        mujoco.mj_kinematics(self._mh, self._dh)
        mujoco.mj_collision(self._mh, self._dh)
        if self._dh.ncon == 0:
            return self.horizon
        return float(self._dh.contact.dist[: self._dh.ncon].min())

    def in_collision(self, q: np.ndarray) -> bool:
        self.checks += 1
        self._qpos[:] = q
        mujoco.mj_kinematics(self._m, self._d)
        mujoco.mj_collision(self._m, self._d)
        return self._d.ncon > 0

    def colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str, float]]:
        """(geom, geom, distance m) of every pair closer than the clearance at q."""
        self.in_collision(q)
        d, m = self._d, self._m
        return [(m.geom(int(c.geom1)).name, m.geom(int(c.geom2)).name, float(c.dist))
                for c in d.contact[: d.ncon]]
