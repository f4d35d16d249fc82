"""Pin insertion (pids): lower onto the hole, then descend -> align -> insert under force
control in the pin-tip frame, then retract.

The trial's phases switch inside one loop (`insert`), on what the pin meets: descend until
it touches (the measured push along the pin), align with compliant lateral gains while the
lead-in guides it, insert with the bore's gains once its end is in the bore. In the bore the
push follows the pin's present axis (the nominal pose is rebased on the command every
REBASE periods) and a pin stuck for UNSTICK_S backs off for BACKOFF_S; the trial ends
inserted at the success depth, jammed after stall_s without progress, at the trial's force
or torque ceiling, or at its timeout.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ftcollect.collect.episode import Episode
from ftcollect.control.admittance import AdmittanceGains, ForceController

CONTROLLED = (True, True, True, True, True, False)   # the twist about the pin: position
LATERAL = (True, True, False, False, False, False)   # the retract's lift: sideways compliant only
RELEASE = (True, True, True, False, False, False)
RELEASE_S = 0.3          # s of letting go before the pin is pulled out
RAMP_S = 0.5             # s to reach the retract speed
PULL_LIMIT = 20.0        # N along the pin: above it the lift waits
UNSTICK_S = 1.0          # s without 0.5 mm of progress in the bore: back off
BACKOFF_S = 0.3          # s of pulling back
BACKOFF_PULL = 2.0       # N
REBASE = 10              # periods: in the bore the push follows the pin's axis this often
PROGRESS = 0.0005        # m deeper than the best so far: progress
CONTACT = 1.0            # N along the pin: it touches


class InsertionSettings(Protocol):
    """What the insertion phases read of the recipe's config (PidsConfig)."""

    @property
    def push(self) -> float: ...                  # N along the pin: the reference
    @property
    def success_depth(self) -> float: ...         # m below the rim
    @property
    def trial_timeout_s(self) -> float: ...
    @property
    def stall_s(self) -> float: ...               # no progress for this long: jammed
    @property
    def force_ceiling(self) -> float: ...         # N: a trial pressing harder ends as a failure
    @property
    def torque_ceiling(self) -> float: ...        # Nm at the sensor, likewise
    @property
    def retract_speed(self) -> float: ...         # m/s
    @property
    def start_height(self) -> float: ...          # m above the rim where a trial starts
    @property
    def descend(self) -> AdmittanceGains: ...
    @property
    def align(self) -> AdmittanceGains: ...
    @property
    def insert(self) -> AdmittanceGains: ...


@dataclass
class Trial:
    """One insertion trial: the hole, the nominal pose the push is made from, and where the
    pin is."""

    rim: float                     # m, height of the hole's rim
    into_bore: float               # m: the pin's end below this height is in the bore
    rotation: np.ndarray           # (3, 3) the nominal pin orientation (rebased in the bore)
    p: np.ndarray                  # (3,) m, the nominal tip position
    depth: float = -1.0            # m of the pin's end below the rim
    best: float = -1.0
    best_k: int = 0
    k: int = 0
    phase: str = "descend"
    outcome: str | None = None     # inserted, jammed, force_ceiling, timeout; None: cut short
    backoff_until: int = -1        # period the current back-off ends
    unstuck_k: int = 0             # period of the last back-off's end


def lower(ep: Episode, fc: ForceController, rotation: np.ndarray, p: np.ndarray, height: float,
          speed: float) -> None:
    """Straight down from `height` m above p to p at `speed` m/s, position controlled."""
    fc.selection[:] = False
    fc.reset(ep.robot.read_state().position)
    steps = int(np.ceil(height / speed / ep.period))
    ep.loop.run((fc.command(ep.robot.read_state(), (rotation, p + [0.0, 0.0, height * (1 - k / steps)]),
                            ep.reference) for k in range(1, steps + 1)))


def insert(ep: Episode, fc: ForceController, trial: Trial, settings: InsertionSettings) -> None:
    """Push the pin in under the reference [0, 0, push, 0, 0, 0] (pin-tip frame), through
    descend, align and insert, until the trial has an outcome (or the episode ends)."""
    dt = ep.period
    fc.selection[:] = CONTROLLED
    fc.admittance.set_gains(settings.descend)
    fc.reset(ep.robot.read_state().position)
    ep.reference[:] = [0.0, 0.0, settings.push, 0.0, 0.0, 0.0]
    ep.loop.run(_inserting(ep, fc, trial, settings, int(round(settings.trial_timeout_s / dt)),
                           int(round(settings.stall_s / dt))))


def _inserting(ep: Episode, fc: ForceController, trial: Trial, settings: InsertionSettings, periods: int,
               stall: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    unstick_after, backoff = int(round(UNSTICK_S / ep.period)), int(round(BACKOFF_S / ep.period))
    for _ in range(periods):
        s = ep.robot.read_state()
        tip = fc.ik.pose(s.position)[1]
        trial.depth = trial.rim - float(tip[2])
        if trial.depth > trial.best + PROGRESS:
            trial.best, trial.best_k = trial.depth, trial.k
        if trial.phase == "descend" and fc.wrench[2] > CONTACT:
            trial.phase = "align"
            fc.admittance.set_gains(settings.align)
            ep.event("contact")
        if trial.phase == "align" and tip[2] < trial.into_bore:
            trial.phase = "insert"
            fc.admittance.set_gains(settings.insert)
            ep.event("insert", depth_mm=trial.depth * 1e3)
        if trial.phase == "insert" and trial.k % REBASE == 0:
            # pushed along the pin as it is now, which the bore has turned toward its
            # axis: along the start's tilted axis the push would press the pin into the
            # wall (5 deg: 9 % of it sideways)
            trial.rotation, trial.p = fc.rebase()
        if trial.depth >= settings.success_depth:
            trial.outcome = "inserted"
            return
        raw = s.wrench if s.wrench is not None else np.zeros(6)
        if float(np.linalg.norm(fc.wrench[:3])) > settings.force_ceiling or \
                float(np.linalg.norm(raw[3:])) > settings.torque_ceiling:
            trial.outcome = "force_ceiling"
            return
        if trial.phase != "descend" and trial.k - trial.best_k > stall:
            trial.outcome = "jammed"
            return
        if trial.phase == "insert":
            _unstick(ep, trial, settings, unstick_after, backoff)
        trial.k += 1
        yield fc.command(s, (trial.rotation, trial.p), ep.reference)
    trial.outcome = "timeout"


def _unstick(ep: Episode, trial: Trial, settings: InsertionSettings, unstick_after: int, backoff: int) -> None:
    """Stuck in the bore (no progress for `unstick_after` periods, UNSTICK_S): pull back
    gently for `backoff` periods (BACKOFF_S), which reverses the walls' friction and the
    moment it puts on the pin (pushed on, that moment turns the pin into a wedge), then push on."""
    if trial.k == trial.backoff_until:
        ep.reference[2] = settings.push
        trial.unstuck_k = trial.k
    elif trial.k > trial.backoff_until and min(trial.k - trial.best_k, trial.k - trial.unstuck_k) > unstick_after:
        ep.reference[2] = -BACKOFF_PULL
        trial.backoff_until = trial.k + backoff
        ep.event("back_off", depth_mm=trial.depth * 1e3)


def retract(ep: Episode, fc: ForceController, trial: Trial, settings: InsertionSettings, height: float) -> None:
    """Out of the hole along its axis to `height` m above the trial's start: first let go (the push
    and any wedge relaxed under a zero reference along and across the pin), then lift with
    the speed ramped up, sideways compliant with the bore's gains and the orientation held
    (a pin free to turn is turned into a wedge by the walls' friction), the lift held while
    the pin resists being pulled (event retract)."""
    dt = ep.period
    ep.event("retract")
    fc.selection[:] = RELEASE
    ep.reference[:] = 0.0
    fc.admittance.set_gains(settings.insert)
    rotation, p = trial.rotation, trial.p
    ep.loop.run((fc.command(ep.robot.read_state(), (rotation, p), ep.reference)
                 for _ in range(int(round(RELEASE_S / dt)))))
    fc.selection[:] = LATERAL
    q_now = fc.q_cmd if fc.q_cmd is not None else ep.robot.read_state().position
    r_now, p_now = fc.ik.pose(q_now)
    fc.reset(q_now)
    lift = max(trial.depth, 0.0) + settings.start_height + height
    ramp = int(round(RAMP_S / dt))

    def lifting() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        up, k = 0.0, 0
        while up < lift:
            s = ep.robot.read_state()
            if abs(float(fc.wrench[2])) < PULL_LIMIT:        # held in the bore: wait
                k += 1
                up = min(lift, up + settings.retract_speed * dt * min(1.0, k / ramp))
            yield fc.command(s, (r_now, p_now + [0.0, 0.0, up]), ep.reference)
    ep.loop.run(lifting())
