"""IK classes, sampling, OMPL planning, Ruckig timing and Cartesian primitives."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ftcollect.planners import (ArmIK, CollisionChecker, IKClassError, IKError, JointLimits,
                                JointPlanner, PlanningError, PoseSampler, SingularityClearance,
                                TimingError, classify, get_class, line, load_ik_classes,
                                parse_ik_classes, spiral, time_parametrize)
from ftcollect.planners.ik_classes import posture_distance
from ftcollect.robots import Plate, RobotModel, SceneConfig

CLASSES = load_ik_classes()
DOWN = np.diag([1.0, -1.0, -1.0])
PERIOD = 0.01


@pytest.fixture(scope="module")
def class_models() -> dict[tuple[int, str], RobotModel]:
    return {(cid, tool): RobotModel.load(c.scene(tool)) for cid, c in CLASSES.items()
            for tool in ("sphere50", "pin20")}


def test_default_classes_are_three_dissimilar_regions():
    assert sorted(CLASSES) == [1, 2, 3]
    for a, b in itertools.combinations(CLASSES.values(), 2):
        assert posture_distance(a.nominal, b.nominal) > 1.0
        overlap = np.all(a.box_min < b.box_max) and np.all(b.box_min < a.box_max)
        assert not overlap


@pytest.mark.parametrize("cid", [1, 2, 3])
@pytest.mark.parametrize("tool", ["sphere50", "pin20"])
def test_each_class_is_reachable_on_its_branch_across_its_box(class_models, cid, tool):
    c = CLASSES[cid]
    model = class_models[(cid, tool)]
    ik = ArmIK(model)
    lim = SingularityClearance()
    corners = list(itertools.product(*zip(c.box_min, c.box_max)))
    angles = list(itertools.product(*zip(c.rpy_min, c.rpy_max)))
    rng = np.random.default_rng(cid)
    poses = [(np.array(p), np.array(a)) for p in corners for a in angles]
    poses += [(rng.uniform(c.box_min, c.box_max), rng.uniform(c.rpy_min, c.rpy_max)) for _ in range(100)]
    for position, rpy in poses:
        sol = ik.solve(Rotation.from_euler("xyz", rpy).as_matrix(), position, branch=c.branch, seed=c.nominal)
        assert ik.singularity_margins(sol.q).clear_of(lim.wrist, lim.shoulder, lim.elbow), (position, rpy)


@pytest.mark.parametrize("cid", [1, 2, 3])
def test_sampled_poses_are_reachable_collision_free_and_classify_as_their_class(class_models, cid):
    c = CLASSES[cid]
    model = class_models[(cid, "sphere50")]
    sampler = PoseSampler(c, CLASSES, model, seed=cid)
    ik = ArmIK(model)
    checker = CollisionChecker(model)
    for _ in range(60):
        s = sampler.sample()
        assert c.contains(s.position)
        assert ik.branch_of(s.q) == c.branch
        assert classify(s.q, CLASSES, ik) == cid
        assert not checker.in_collision(s.q)
        rot, pos = model.frame_pose(s.q, "tool_tip")
        np.testing.assert_allclose(pos, s.position, atol=1e-9)
        np.testing.assert_allclose(rot, s.rotation, atol=1e-9)


def test_sampler_is_seeded():
    c = CLASSES[1]
    model = RobotModel.load(c.scene())
    a = [PoseSampler(c, CLASSES, model, seed=4).sample().q for _ in range(1)]
    b = [PoseSampler(c, CLASSES, model, seed=4).sample().q for _ in range(1)]
    d = [PoseSampler(c, CLASSES, model, seed=5).sample().q for _ in range(1)]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, d)


def test_a_region_with_no_reachable_pose_is_a_clear_error():
    far = parse_ik_classes({"class": [{
        "id": 9, "name": "far", "branch": "front-up-noflip", "nominal": [0, 0.5, 1.5, 0, 1, 0],
        "box_min": [1.2, 0, 0.2], "box_max": [1.3, 0.1, 0.3], "roll_deg": [180, 180],
        "pitch_deg": [0, 0], "yaw_deg": [0, 0]}]})
    model = RobotModel.load(far[9].scene())
    with pytest.raises(IKError, match=r"no reachable.*unreachable': 50"):
        PoseSampler(far[9], far, model, seed=0, max_tries=50).sample()


def test_bad_class_files_say_what_is_wrong(tmp_path):
    with pytest.raises(IKClassError, match="missing keys"):
        parse_ik_classes({"class": [{"id": 1, "name": "x"}]})
    bad = {k: v for k, v in {"id": 1, "name": "x", "branch": "front-sideways-noflip",
                             "nominal": [0] * 6, "box_min": [0] * 3, "box_max": [1] * 3,
                             "roll_deg": [0, 1], "pitch_deg": [0, 1], "yaw_deg": [0, 1]}.items()}
    with pytest.raises(IKClassError, match="elbow up\\|down"):
        parse_ik_classes({"class": [bad]})
    with pytest.raises(IKClassError, match="unknown IK class 7; classes: 1 \\(front-low\\)"):
        get_class(CLASSES, 7)
    path = tmp_path / "classes.toml"
    path.write_text("[[class]\n")
    with pytest.raises(IKClassError, match="not valid TOML"):
        load_ik_classes(path)


def _recheck(checker: CollisionChecker, q: np.ndarray, step: float) -> None:
    """Every straight piece between consecutive samples, at `step` rad of joint travel."""
    for a, b in zip(q[:-1], q[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        for s in np.linspace(0, 1, n + 1):
            assert not checker.in_collision(a + (b - a) * s)


def _within_limits(traj, limits: JointLimits) -> None:
    tol = 1 + 1e-6
    assert np.all(np.abs(traj.qd) <= limits.velocity * tol)
    assert np.all(np.abs(traj.qdd) <= limits.acceleration * tol)
    jerk = np.diff(traj.qdd, axis=0) / PERIOD
    assert np.all(np.abs(jerk) <= limits.jerk * tol)
    np.testing.assert_allclose(np.diff(traj.t), PERIOD)


@pytest.fixture(scope="module")
def wall_scene():
    """A 30 cm wall between two tool-down poses: the straight joint path hits it."""
    model = RobotModel.load(SceneConfig(tool="sphere50",
                                        plate=Plate(pos=(0.35, 0.12, 0.15), rpy_deg=(-90, 0, 0), size_xy=(0.5, 0.3))))
    ik = ArmIK(model)
    a = ik.solve(DOWN, np.array([0.40, 0.0, 0.08]), seed=model.home()).q
    b = ik.solve(DOWN, np.array([0.40, 0.25, 0.08]), seed=model.home()).q
    return model, a, b


def test_planned_and_timed_trajectory_is_collision_free_and_within_limits(wall_scene):
    model, a, b = wall_scene
    checker = CollisionChecker(model)
    planner = JointPlanner(checker)
    assert not planner._segment_valid(a, b)                 # the wall is in the way
    path = planner.plan(a, b, seed=3)
    assert len(path.waypoints) >= 3
    limits = JointLimits.low_speed(model.params)
    traj = time_parametrize(path.waypoints, limits, PERIOD)
    np.testing.assert_array_equal(traj.q[-1], b)
    _within_limits(traj, limits)
    step = planner.resolution * np.linalg.norm(np.diff(model.position_limits, axis=1)) / 10
    _recheck(checker, np.vstack([a, traj.q]), step)        # 10x finer than the planner checked
    assert planner.max_geom_step < 0.02                     # finer than a 2 cm plate


def test_same_seed_same_trajectory_bit_for_bit(wall_scene):
    model, a, b = wall_scene
    limits = JointLimits.low_speed(model.params)

    def plan(seed: int):
        path = JointPlanner(CollisionChecker(model)).plan(a, b, seed=seed)
        return time_parametrize(path.waypoints, limits, PERIOD)

    one, two = plan(11), plan(11)
    for field in ("t", "q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))


def test_free_space_segments_of_a_class_are_timed_within_limits(class_models):
    c = CLASSES[1]
    model = class_models[(1, "sphere50")]
    checker = CollisionChecker(model)
    sampler = PoseSampler(c, CLASSES, model, seed=2, checker=checker)
    planner = JointPlanner(checker)
    limits = JointLimits.low_speed(model.params)
    q = sampler.sample().q
    for k in range(5):
        goal = sampler.sample().q
        traj = time_parametrize(planner.plan(q, goal, seed=k).waypoints, limits, PERIOD)
        _within_limits(traj, limits)
        _recheck(checker, np.vstack([q, traj.q]), 0.001)
        q = goal


def test_planning_errors_name_the_cause(wall_scene):
    model, a, b = wall_scene
    checker = CollisionChecker(model)
    planner = JointPlanner(checker)
    ik = ArmIK(model)
    with pytest.raises(IKError, match="out of the arm's reach"):
        ik.solve(DOWN, np.array([1.4, 0.0, 0.1]))
    into_wall = ik.solve(DOWN, np.array([0.35, 0.12, 0.10]), seed=a).q
    with pytest.raises(PlanningError, match=r"goal configuration is in collision \(.*plate"):
        planner.plan(a, into_wall, seed=0)
    beyond = a.copy()
    beyond[1] = 3.0
    with pytest.raises(PlanningError, match="outside the joint limits"):
        planner.plan(beyond, b, seed=0)
    with pytest.raises(TimingError, match="velocity limits must be 6 positive"):
        limits = JointLimits.low_speed(model.params)
        time_parametrize(np.array([a, b]), JointLimits(limits.velocity * 0, limits.acceleration, limits.jerk), PERIOD)
    with pytest.raises(TimingError, match="fraction"):
        JointLimits.low_speed(model.params, fraction=1.5)
    with pytest.raises(PlanningError, match="no collision-free path"):
        JointPlanner(checker, time_limit=1e-6).plan(a, b, seed=0)


def test_ompl_prints_nothing_in_a_normal_run():
    code = """
import numpy as np
from ftcollect.planners import ArmIK, CollisionChecker, JointPlanner
from ftcollect.robots import Plate, RobotModel, SceneConfig
m = RobotModel.load(SceneConfig(plate=Plate(pos=(0.35, 0.12, 0.15), rpy_deg=(-90, 0, 0), size_xy=(0.5, 0.3))))
ik = ArmIK(m); down = np.diag([1.0, -1.0, -1.0])
a = ik.solve(down, np.array([0.40, 0.0, 0.08]), seed=m.home()).q
b = ik.solve(down, np.array([0.40, 0.25, 0.08]), seed=m.home()).q
p = JointPlanner(CollisionChecker(m)).plan(a, b, seed=1)
p = JointPlanner(CollisionChecker(m)).plan(a, b, seed=2)
print(len(p.waypoints))
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) >= 3
    assert result.stderr == ""


def test_cartesian_line_and_spiral(class_models):
    c = CLASSES[1]
    model = class_models[(1, "pin20")]
    ik = ArmIK(model)
    centre = (c.box_min + c.box_max) / 2
    start, end = centre - [0.05, 0, 0], centre + [0.05, 0, 0]
    traj = line(ik, DOWN, start, end, speed=0.02, period=PERIOD, branch=c.branch, seed=c.nominal,
                velocity_limit=model.params.velocity_limit)
    tips = np.array([model.frame_pose(q, "tool_tip")[1] for q in traj.q])
    np.testing.assert_allclose(tips[:, 1:], np.tile(start[1:], (len(tips), 1)), atol=1e-9)
    np.testing.assert_allclose(tips[-1], end, atol=1e-9)
    speeds = np.linalg.norm(np.diff(tips, axis=0), axis=1) / PERIOD
    assert speeds.max() == pytest.approx(0.02, rel=1e-6)
    assert traj.duration == pytest.approx(0.1 / 0.02 + 0.02 / 0.1, abs=PERIOD)
    assert all(ik.branch_of(q) == c.branch for q in traj.q)
    sp = spiral(ik, DOWN, centre, radius=0.03, pitch=0.01, speed=0.02, period=PERIOD,
                branch=c.branch, seed=c.nominal)
    tips = np.array([model.frame_pose(q, "tool_tip")[1] for q in sp.q])
    radius = np.linalg.norm(tips[:, :2] - centre[:2], axis=1)
    assert radius[-1] == pytest.approx(0.03, abs=1e-6)
    np.testing.assert_allclose(tips[:, 2], centre[2], atol=1e-9)
    with pytest.raises(TimingError, match="velocity limits"):
        line(ik, DOWN, start, end, speed=2.0, accel=100.0, period=PERIOD, branch=c.branch,
             seed=c.nominal, velocity_limit=0.05 * model.params.velocity_limit)
