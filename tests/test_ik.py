"""Analytic IK: all 8 branches, exact, labelled as the configuration they came from."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_configurations
from ftcollect.planners import ArmIK, IKError
from ftcollect.planners.opw import ALL_BRANCHES, Branch


def _pose_error(model, frame, q, rotation, position) -> tuple[float, float]:
    r, p = model.frame_pose(q, frame)
    rot_err = np.linalg.norm(np.array([r[:, i] - rotation[:, i] for i in range(3)]), axis=1).max()
    return float(np.abs(p - position).max()), float(rot_err)


@pytest.mark.parametrize("frame", ["flange", "tool_tip"])
def test_ik_round_trip_on_every_branch(sphere, frame):
    ik = ArmIK(sphere, frame)
    configs = random_configurations(sphere, 1000, seed=7)
    worst_p = worst_r = 0.0
    solved_branches = 0
    for q in configs:
        rotation, position = sphere.frame_pose(q, frame)
        sols = ik.solutions(rotation, position, seed=q)
        branches = [s.branch for s in sols]
        assert len(set(branches)) == len(branches)              # one solution per branch
        for s in sols:
            ep, er = _pose_error(sphere, frame, s.q, rotation, position)
            worst_p, worst_r = max(worst_p, ep), max(worst_r, er)
            assert ik.branch_of(s.q) == s.branch                # label = the geometry's branch
            assert np.all(s.q >= sphere.position_limits[:, 0]) and np.all(s.q <= sphere.position_limits[:, 1])
        solved_branches += len(sols)
        # the configuration itself is among them, with its own label
        match = [s for s in sols if np.abs(s.q - q).max() < 1e-7]
        assert len(match) == 1 and match[0].branch == ik.branch_of(q)
    assert worst_p <= 1e-9 and worst_r <= 1e-9, (worst_p, worst_r)
    assert solved_branches > 3 * len(configs)                  # most poses have several branches


def test_all_eight_branches_exist_for_a_central_pose(sphere):
    ik = ArmIK(sphere, "flange")
    rotation, position = np.diag([1.0, -1.0, -1.0]), np.array([0.35, 0.1, 0.45])
    sols = ik.all_solutions(rotation, position)
    assert sorted(str(s.branch) for s in sols) == sorted(str(b) for b in ALL_BRANCHES)


def test_nearest_to_seed_and_branch_choice(sphere):
    ik = ArmIK(sphere)
    q = sphere.home() + np.array([0.3, 0.2, -0.1, 0.4, 0.2, 2.0])
    rotation, position = sphere.frame_pose(q, "tool_tip")
    near = ik.solve(rotation, position, seed=q + 0.01)
    np.testing.assert_allclose(near.q, q, atol=1e-9)
    flip = Branch(near.branch.shoulder, near.branch.elbow, "flip" if near.branch.wrist == "noflip" else "noflip")
    other = ik.solve(rotation, position, branch=flip, seed=q)
    assert other.branch == flip
    assert _pose_error(sphere, "tool_tip", other.q, rotation, position)[0] < 1e-9
    # joint 6 turns +-2 pi: the seed picks the revolution
    wrapped = ik.solve(rotation, position, seed=q + np.array([0, 0, 0, 0, 0, -2 * np.pi]))
    assert wrapped.q[5] == pytest.approx(q[5] - 2 * np.pi, abs=1e-9)


def test_unreachable_and_branch_errors_say_why(sphere):
    ik = ArmIK(sphere)
    down = np.diag([1.0, -1.0, -1.0])
    with pytest.raises(IKError, match="out of the arm's reach"):
        ik.solve(down, np.array([1.5, 0.0, 0.3]))
    with pytest.raises(IKError, match="branch"):
        # straight above the base, reaching behind is impossible within joint 2's limits here
        rotation, position = sphere.frame_pose(sphere.home(), "tool_tip")
        within = {str(s.branch) for s in ik.solutions(rotation, position)}
        missing = next(b for b in ALL_BRANCHES if str(b) not in within)
        ik.solve(rotation, position, branch=missing)


def test_singularity_margins(sphere):
    ik = ArmIK(sphere)
    q = sphere.home()
    m = ik.singularity_margins(q)
    assert m.wrist == pytest.approx(np.pi / 2)
    assert m.shoulder == pytest.approx(0.300)                  # wrist centre 0.3 m out
    assert m.elbow == pytest.approx(np.pi / 2 - np.arctan(0.010 / 0.300))
    stretched = q.copy()
    stretched[2] = np.arctan(0.010 / 0.300)
    stretched[4] = 0.0
    s = ik.singularity_margins(stretched)
    assert s.elbow == pytest.approx(0.0, abs=1e-12) and s.wrist == 0.0
    assert ik.manipulability(stretched) < 1e-6 < ik.manipulability(q)
