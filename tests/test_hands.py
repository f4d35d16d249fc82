"""Simulated hands: random manual pushes and a guiding hand, as the simulator applies them."""

from __future__ import annotations

import numpy as np

from ftcollect.sim import GuidingHand, ManualContactGenerator, SimRobot


def _sample(gen: ManualContactGenerator, seconds: float, dt: float = 0.01) -> np.ndarray:
    out = []
    for t in np.arange(0, seconds, dt):
        w = gen.wrench(float(t))
        out.append(np.zeros(3) if w is None else w.force)
    return np.array(out)


def test_manual_pushes_have_the_documented_statistics(seed_offset):
    gen = ManualContactGenerator(seed=3 + seed_offset, max_force=30.0, min_force=2.0, hold=(0.1, 1.0),
                                 transition=(0.1, 0.5), release=0.25)
    forces = _sample(gen, 300.0)
    strokes = [p for p in gen.pushes if p.end < 300.0]
    assert len(strokes) > 300
    pushes = [p for p in strokes if p.force.any()]
    assert all(2.0 - 1e-9 <= p.peak <= 30.0 + 1e-9 for p in pushes)
    assert all(0.1 <= p.transition <= 0.5 and 0.2 <= p.duration <= 1.5 for p in strokes)
    assert all(a.end == b.start for a, b in zip(strokes, strokes[1:]))     # one chain, no gaps
    assert 0.15 < 1 - len(pushes) / len(strokes) < 0.35                     # the release share
    directions = np.array([p.force / p.peak for p in pushes])
    assert np.abs(directions.mean(axis=0)).max() < 0.15                     # no preferred direction
    magnitude = np.linalg.norm(forces, axis=1)
    assert magnitude.max() <= 30.0 + 1e-9
    # continuous: a raised-cosine blend moves at most pi/2 |df| dt / transition per period
    step = np.linalg.norm(np.diff(forces, axis=0), axis=1)
    bound = max(np.pi / 2 * np.linalg.norm(b.force - a.force) * 0.01 / b.transition
                for a, b in zip(strokes, strokes[1:]))
    assert step.max() <= bound + 1e-9
    assert 0.6 < np.mean(magnitude > 0) < 0.95          # pushed most of the time, as the paper's FSDS
    # halfway through a blend the force is halfway between the two strokes
    again = ManualContactGenerator(seed=3 + seed_offset)
    for a, b in zip(strokes[:50], strokes[1:51]):
        w = again.wrench(b.start + 0.5 * b.transition)
        np.testing.assert_allclose(np.zeros(3) if w is None else w.force, 0.5 * (a.force + b.force),
                                   atol=1e-9)


def test_manual_pushes_are_seeded():
    a, b, c = (_sample(ManualContactGenerator(seed=s), 30.0) for s in (1, 1, 2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_a_push_is_applied_where_the_generator_says(sphere, seed_offset):
    gen = ManualContactGenerator(seed=8 + seed_offset, hold=(1.5, 1.5), transition=(0.3, 0.3), release=0.0)
    with SimRobot(sphere, hand=gen) as robot:
        for _ in range(100):                                       # into the flat top
            robot.step()
        wrench = gen.wrench(robot.time - robot.control_period)
        truth = robot.truth()
    assert wrench is not None
    rot = sphere.sensor_rotation(truth.position)
    force = rot.T @ wrench.force
    point = sphere.tool.tip + rot.T @ wrench.offset
    np.testing.assert_allclose(truth.external_wrench[:3], force, atol=1e-9)
    np.testing.assert_allclose(truth.external_wrench[3:], np.cross(point, force), atol=1e-9)


def test_guiding_hand_force_is_what_the_script_sets(sphere):
    hand = GuidingHand()
    with SimRobot(sphere, hand=hand) as robot:
        hand.set([0.0, 5.0, 0.0], torque=[0.0, 0.0, 0.5])
        robot.step()
        on = robot.truth().external_wrench
        hand.release()
        robot.step()
        off = robot.truth().external_wrench
    rot = sphere.sensor_rotation(robot.truth().position)
    # the robot yields ~0.1 mrad to the push within the period: frames agree to 1e-3
    np.testing.assert_allclose(on[:3], rot.T @ [0, 5, 0], atol=1e-3)
    np.testing.assert_allclose(off, np.zeros(6))
