"""Phases under force control: the controller (control/admittance.py) moves the tool about a
nominal pose that the phase moves, against the episode's reference wrench.

A contact cycle (csds) is press -> hold -> slide -> lift_off on one `ContactCycle`; the
reference along the pressing axis is a `RandomForce`, redrawn every few periods. `comply`
holds a nominal pose and lets the tool follow a guiding hand (hgds).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ftcollect.collect.episode import Episode
from ftcollect.control.admittance import ForceController

Setpoints = Iterator[tuple[np.ndarray, np.ndarray]]


@dataclass
class ContactCycle:
    """The nominal tool pose of one contact cycle, where the cycle is, and what it found."""

    rotation: np.ndarray          # (3, 3) the tool's nominal orientation, base frame
    p: np.ndarray                 # (3,) m, the nominal tip position, base frame
    touched: bool = False         # pressing found the surface
    k: int = 0                    # periods since the cycle's first reference


@dataclass
class RandomForce:
    """The reference force along one task axis, drawn uniformly from [low, high] N (with the
    episode's rng) and counted in ep.counts["references"]."""

    ep: Episode
    axis: int
    low: float
    high: float
    every: int                    # periods between draws while pressed

    def draw(self) -> None:
        self.ep.reference[self.axis] = self.ep.rng.uniform(self.low, self.high)
        self.ep.counts["references"] += 1


def press(ep: Episode, fc: ForceController, cycle: ContactCycle, step: np.ndarray, axis: int, threshold: float,
          periods: int) -> None:
    """Move the nominal pose by `step` (3,) m each period, under force control, until the
    measured force along the task `axis` exceeds `threshold` N (cycle.touched) or `periods`
    have passed; the nominal pose stays where contact was made."""
    def pressing() -> Setpoints:
        for _ in range(periods):
            s = ep.robot.read_state()
            if not cycle.touched:
                cycle.p = cycle.p + step
            command = fc.command(s, (cycle.rotation, cycle.p), ep.reference)
            touched = fc.wrench[axis] > threshold
            yield command
            if touched:
                cycle.touched = True
                return
    ep.loop.run(pressing())


def _pressed(ep: Episode, fc: ForceController, cycle: ContactCycle, periods: int, force: RandomForce,
             slide_to: np.ndarray | None, speed: float) -> Setpoints:
    """Pressed for `periods`, the reference redrawn every force.every periods of the cycle,
    the nominal pose sliding in a straight line to `slide_to` at `speed` m/s, or held."""
    p0 = cycle.p.copy()
    delta = None if slide_to is None else slide_to - p0
    length = 0.0 if delta is None else float(np.linalg.norm(delta))
    for k in range(periods):
        s = ep.robot.read_state()
        if cycle.k % force.every == 0 and cycle.k > 0:
            force.draw()
        cycle.k += 1
        if delta is not None and length > 0:
            cycle.p = p0 + delta * min(1.0, (k + 1) * ep.period * speed / length)
        yield fc.command(s, (cycle.rotation, cycle.p), ep.reference)


def hold(ep: Episode, fc: ForceController, cycle: ContactCycle, periods: int, force: RandomForce) -> None:
    """Hold the nominal pose, pressing, under the redrawn reference (event hold_start)."""
    ep.event("hold_start")
    ep.loop.run(_pressed(ep, fc, cycle, periods, force, None, 0.0))


def slide(ep: Episode, fc: ForceController, cycle: ContactCycle, target: np.ndarray, speed: float,
          force: RandomForce, surface_point: np.ndarray) -> None:
    """Slide the nominal pose in a straight line to `target` at `speed` m/s, still pressing
    under the redrawn reference, and 10 periods more to settle (events slide_start, to
    `surface_point`, the point of the surface it slides to, and slide_end)."""
    periods = int(np.ceil(np.linalg.norm(target - cycle.p) / speed / ep.period)) + 10
    ep.event("slide_start", to=surface_point.tolist())
    ep.loop.run(_pressed(ep, fc, cycle, periods, force, target, speed))
    ep.event("slide_end")


def lift_off(ep: Episode, fc: ForceController, cycle: ContactCycle, step: np.ndarray, periods: int) -> None:
    """Every axis back to position control, the reference zero, and the nominal pose moved by
    `step` (3,) m each period for `periods` (event disengage)."""
    fc.selection[:] = False
    ep.reference[:] = 0.0
    ep.event("disengage")

    def lifting() -> Setpoints:
        for _ in range(periods):
            s = ep.robot.read_state()
            cycle.p = cycle.p + step
            yield fc.command(s, (cycle.rotation, cycle.p), ep.reference)
    ep.loop.run(lifting())


def comply(ep: Episode, fc: ForceController, nominal: tuple[np.ndarray, np.ndarray]) -> None:
    """Hold the nominal pose (R, p) under force control until the episode is done: the tool
    follows whatever pushes it (hand guiding, against a zero reference)."""
    def following() -> Setpoints:
        while True:
            yield fc.command(ep.robot.read_state(), nominal, ep.reference)
    ep.loop.run(following())
