"""Planned moves and the still hold, as every recipe uses them.

One implementation plans a move (`plan_move`: OMPL from a start to a goal, timed with
Ruckig, counted in the episode's segments or plan failures); `approach` runs one unrecorded
to where the recorded part starts, `move` one recorded (or not) from where the robot is, and
`planned_motions` chains them from goal to goal (fsds).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from ftcollect.collect.episode import Episode
from ftcollect.collect.tick_loop import TickLoop
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.errors import PlanningError
from ftcollect.planners import JointLimits, JointTrajectory, time_parametrize


def plan_move(ep: Episode, goal: np.ndarray, *, start: np.ndarray | None = None, limits: JointLimits | None = None,
              seed: int | None = None) -> JointTrajectory | None:
    """A collision-free move from `start` (default: where the robot is) to `goal`, timed
    within `limits` (default: the episode's), counted in ep.segments; None, counted in
    ep.plan_failures, when no path is found. The planner's seed is drawn from ep.rng
    unless given."""
    start = ep.robot.read_state().position if start is None else start
    seed = int(ep.rng.integers(2 ** 31)) if seed is None else seed
    try:
        plan = ep.planner.plan(start, goal, seed=seed)
    except PlanningError:
        ep.plan_failures += 1
        return None
    ep.segments += 1
    return time_parametrize(plan.waypoints, ep.limits if limits is None else limits, ep.period)


def setpoints(traj: JointTrajectory) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """A timed trajectory as the tick loop's (q, qd) setpoints."""
    return zip(traj.q, traj.qd)


def run_unrecorded(ep: Episode, traj: JointTrajectory) -> None:
    """Run a trajectory without recording it: the move to where the recorded part starts."""
    TickLoop(ep.robot).run(setpoints(traj))


def approach(ep: Episode, goal: np.ndarray, what: str, *, seed: int | None = None) -> None:
    """The unrecorded move to where the episode's recorded part starts, at the approach
    speed; PlanningError (the episode's stop) when no path reaches it."""
    traj = plan_move(ep, goal, limits=ep.approach_limits, seed=seed)
    if traj is None:
        raise PlanningError(f"cannot plan from the start to {what}")
    run_unrecorded(ep, traj)


def move(ep: Episode, goal: np.ndarray) -> bool:
    """A recorded planned move from where the robot is to `goal`, the reference zero
    meanwhile. False when no path was found (the robot stays)."""
    traj = plan_move(ep, goal)
    if traj is None:
        return False
    ep.reference[:] = 0.0
    ep.loop.run(setpoints(traj))
    return True


def planned_motions(ep: Episode, goals: Callable[[], np.ndarray]) -> Iterator[JointTrajectory]:
    """Moves from goal to goal, each drawn by `goals()`, for as long as asked: the first from
    where the robot is at the approach speed (unrecorded, to the region), the rest from the
    last goal; a goal no path reaches is passed over for the next."""
    q = ep.robot.read_state().position
    while True:
        goal = goals()
        traj = plan_move(ep, goal, start=q, limits=ep.approach_limits if ep.segments == 0 else ep.limits)
        if traj is not None:
            q = goal
            yield traj


def hold_still(ep: Episode, q: np.ndarray) -> FTWrenchSource:
    """The recorded, hands-off hold at q for config.still_s (events still_start/still_end):
    what the converter removes the F/T bias on, and the tared sensor a force controller
    uses. No hold when still_s is 0 (then the sensor is untared)."""
    periods = int(round(ep.config.still_s / ep.period))
    if periods <= 0:
        return FTWrenchSource(ep.model.tool)
    robot, model = ep.robot, ep.model
    readings, rotations = [], []

    def held() -> Iterator[tuple[np.ndarray, None]]:
        for _ in range(periods):
            s = robot.read_state()
            if s.wrench is not None:
                readings.append(s.wrench)
                rotations.append(model.sensor_rotation(s.position))
            yield q, None
    ep.event("still_start")
    ep.loop.run(held())
    ep.event("still_end")
    if not readings:
        return FTWrenchSource(model.tool)
    return FTWrenchSource.tared(model.tool, np.array(readings), np.array(rotations))
