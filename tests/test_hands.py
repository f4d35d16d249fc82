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


def test_manual_pushes_have_the_documented_statistics():
    gen = ManualContactGenerator(seed=3, max_force=30.0, duration=(0.2, 2.0), gap=(0.2, 2.0))
    forces = _sample(gen, 300.0)
    pushes = [p for p in gen.pushes if p.start + p.duration < 300.0]
    assert len(pushes) > 80
    assert max(p.peak for p in pushes) <= 30.0
    assert all(0.2 <= p.duration <= 2.0 for p in pushes)
    gaps = [b.start - (a.start + a.duration) for a, b in zip(pushes, pushes[1:])]
    assert min(gaps) >= 0.2 and max(gaps) <= 2.0
    directions = np.array([p.direction for p in pushes])
    assert np.abs(directions.mean(axis=0)).max() < 0.25          # no preferred direction
    magnitude = np.linalg.norm(forces, axis=1)
    assert magnitude.max() <= 30.0 + 1e-9
    # smooth onsets: no jump larger than a raised-cosine ramp allows in one 10 ms period
    worst_step = max(p.peak * (1 - np.cos(np.pi * 0.01 / p.ramp)) / 2 for p in pushes) + 1e-9
    assert np.abs(np.diff(magnitude)).max() <= max(worst_step, 30.0 * 0.01 / 0.05)
    assert 0.2 < np.mean(magnitude > 0) < 0.8                     # pushes and gaps both happen


def test_manual_pushes_are_seeded():
    a, b, c = (_sample(ManualContactGenerator(seed=s), 30.0) for s in (1, 1, 2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_a_push_is_applied_where_the_generator_says(sphere):
    gen = ManualContactGenerator(seed=8, gap=(0.3, 0.3), duration=(1.5, 1.5))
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
