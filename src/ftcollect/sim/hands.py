"""Simulated hands: what a person at the robot does to the tool, for the simulator.

A hand returns, for the control period starting at time t, the force it applies (N, world
frame), an extra torque (Nm, world) and where it touches the tool (offset from the tool
tip, m, world). The simulator applies it for the whole period. On a real robot a person does
this; recipes only start and stop it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True, slots=True)
class HandWrench:
    force: np.ndarray      # (3,) N, world
    torque: np.ndarray     # (3,) Nm, world, in addition to offset x force
    offset: np.ndarray     # (3,) m, world, contact point minus tool tip


class Hand(Protocol):
    def wrench(self, t: float) -> HandWrench | None:
        """What the hand applies from time t (s) for one control period, or None (hands off)."""


@dataclass(frozen=True, slots=True)
class Push:
    start: float           # s
    duration: float        # s
    ramp: float            # s, raised-cosine onset and release
    peak: float            # N
    direction: np.ndarray  # (3,) unit, world
    offset: np.ndarray     # (3,) m from the tool tip, world

    def magnitude(self, t: float) -> float:
        s = t - self.start
        if s <= 0.0 or s >= self.duration:
            return 0.0
        edge = min(s, self.duration - s)
        if edge >= self.ramp:
            return self.peak
        return self.peak * 0.5 * (1.0 - math.cos(math.pi * edge / self.ramp))


class ManualContactGenerator:
    """Random manual pushes on the tool: random direction, magnitude up to `max_force`,
    smooth onsets, `duration` long and `gap` apart (uniform ranges, s). Seeded; the same
    seed and the same query times give the same pushes.

    The push enters the tool at a point on a sphere of `contact_radius` around the tip,
    within `max_tilt_deg` of the push's line through the centre, so pushes carry a lever.
    """

    def __init__(self, seed: int, *, max_force: float = 30.0, min_force: float = 2.0,
                 duration: tuple[float, float] = (0.2, 2.0), gap: tuple[float, float] = (0.2, 2.0),
                 contact_radius: float = 0.025, max_tilt_deg: float = 30.0,
                 start: float = 0.0) -> None:
        self._rng = np.random.default_rng(seed)
        self.max_force, self.min_force = max_force, min_force
        self.duration, self.gap = duration, gap
        self.contact_radius = contact_radius
        self._cos_tilt = math.cos(math.radians(max_tilt_deg))
        self._push = self._draw(start)
        self.pushes: list[Push] = [self._push]
        self._last: HandWrench | None = None    # reused while the magnitude is unchanged
        self._last_f = 0.0
        self._last_push: Push | None = None

    def _unit(self) -> np.ndarray:
        v = self._rng.standard_normal(3)
        return v / np.linalg.norm(v)

    def _draw(self, after: float) -> Push:
        r = self._rng
        start = after + r.uniform(*self.gap)
        duration = r.uniform(*self.duration)
        direction = self._unit()
        # contact normal within the tilt cone around -direction (the push enters there)
        while True:
            n = self._unit()
            if -n @ direction >= self._cos_tilt:
                break
        return Push(start=start, duration=duration, ramp=min(0.3 * duration, 0.15),
                    peak=r.uniform(self.min_force, self.max_force), direction=direction,
                    offset=self.contact_radius * n)

    def wrench(self, t: float) -> HandWrench | None:
        while t >= self._push.start + self._push.duration:
            self._push = self._draw(self._push.start + self._push.duration)
            self.pushes.append(self._push)
        f = self._push.magnitude(t)
        if f == 0.0:
            return None
        last = self._last
        if last is None or self._last_f != f or self._last_push is not self._push:
            last = self._last = HandWrench(force=f * self._push.direction, torque=np.zeros(3),
                                           offset=self._push.offset)
            self._last_f, self._last_push = f, self._push
        return last


class GuidingHand:
    """An external force that the recipe or a script sets each tick (hand guiding)."""

    def __init__(self) -> None:
        self._wrench: HandWrench | None = None

    def set(self, force: np.ndarray, torque: np.ndarray | None = None,
            offset: np.ndarray | None = None) -> None:
        """Apply force (3,) N and torque (3,) Nm (world frame) at the tool tip + offset (m)."""
        self._wrench = HandWrench(force=np.asarray(force, dtype=float),
                                  torque=np.zeros(3) if torque is None else np.asarray(torque, float),
                                  offset=np.zeros(3) if offset is None else np.asarray(offset, float))

    def release(self) -> None:
        self._wrench = None

    def wrench(self, t: float) -> HandWrench | None:
        return self._wrench
