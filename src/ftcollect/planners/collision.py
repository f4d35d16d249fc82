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
    """`in_collision(q)` on a private copy of the model (thread-unsafe, cheap: ~4 us)."""

    def __init__(self, model: RobotModel, clearance: float = 0.005) -> None:
        self.model = model
        self.clearance = clearance
        self._m = copy.copy(model.mj)
        # a pair is reported when closer than the sum of its geoms' margins (pairs: its own)
        self._m.geom_margin[:] = clearance / 2
        self._m.pair_margin[:] = clearance
        self._d = mujoco.MjData(self._m)
        self._qpos = self._d.qpos[: model.nq]
        self.checks = 0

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
