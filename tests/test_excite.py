"""The identification recipe (collect/excite.py) and its exciting trajectory
(planners/excitation.py): the trajectory's derivatives, its start and end at rest, every
sample within what the recipe checks, and the recipe end to end through the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.excite import ExciteConfig, collect_excite
from ftcollect.control.safety import SafetyLimits
from ftcollect.errors import RecipeError
from ftcollect.logfile.reader import read_log
from ftcollect.planners import ArmIK, CollisionChecker, JointLimits, classify, get_class, load_ik_classes
from ftcollect.planners.excitation import ExcitationCheck, FourierExcitation, fit_scales
from ftcollect.robots import RobotModel
from ftcollect.sim.backend import sim_backend

PERIOD = 0.01


@pytest.fixture(scope="module")
def class1():
    classes = load_ik_classes()
    c = get_class(classes, 1)
    model = RobotModel.load(c.scene("sphere50", holes=False))
    ik = ArmIK(model)
    limits = JointLimits.low_speed(model.params, 0.5)
    check = ExcitationCheck(model.position_limits, limits, CollisionChecker(model), lambda q: ik.forward(q)[1],
                            (c.box_min, c.box_max), 0.0, lambda q: classify(q, classes, ik) == c.id)
    return c, model, limits, check


def test_the_excitation_is_at_rest_at_both_ends_and_its_derivatives_are_those_of_its_positions(class1, seed_offset):
    c, model, limits, _ = class1
    ex = FourierExcitation.random(np.asarray(c.nominal), limits, np.random.default_rng(11 + seed_offset))
    traj = ex.sample(np.full(6, 0.5), PERIOD, 2000)
    np.testing.assert_allclose(traj.q[-1], c.nominal, atol=1e-12)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0.0, atol=1e-3)     # the first sample is one period in
    np.testing.assert_allclose(traj.qdd[-1], 0.0, atol=1e-9)
    # central differences of the sampled positions against the analytic derivatives
    fd_qd = (traj.q[2:] - traj.q[:-2]) / (2 * PERIOD)
    fd_qdd = (traj.q[2:] - 2 * traj.q[1:-1] + traj.q[:-2]) / PERIOD ** 2
    np.testing.assert_allclose(fd_qd, traj.qd[1:-1], atol=2e-3 * np.abs(traj.qd).max())
    np.testing.assert_allclose(fd_qdd, traj.qdd[1:-1], atol=5e-3 * np.abs(traj.qdd).max())
    # the periodic part is zero-mean: the motion is centred on the centre
    periodic = ex.sample(np.ones(6), PERIOD, int(round(1 / (ex.base_frequency * PERIOD))), window=False)
    np.testing.assert_allclose(periodic.q.mean(axis=0), c.nominal, atol=1e-9)


def test_the_sized_excitation_passes_every_check_and_uses_the_room_the_checks_leave(class1, seed_offset):
    c, model, limits, check = class1
    ex = FourierExcitation.random(np.asarray(c.nominal), limits, np.random.default_rng(5 + seed_offset))
    count = 3000
    scale = fit_scales(ex, check, PERIOD, count)
    assert (scale > 0.05).all(), scale
    traj = ex.sample(scale, PERIOD, count)
    assert check.reason(traj) is None
    reach = np.maximum(np.abs(traj.qd).max(axis=0) / limits.velocity,
                       np.abs(traj.qdd).max(axis=0) / limits.acceleration)
    assert (reach <= 1.001).all(), reach
    # the joints below their limits stopped at a check, not short of one: 2 % more of each
    # fails (they share the box, so one joint alone may still grow where another bounds it)
    below = reach < 0.99
    if below.any():
        bigger = scale * np.where(below, 1.02, 1.0)
        assert check.reason(ex.sample(bigger, PERIOD, count)) is not None, reach


def test_an_excitation_the_box_cannot_hold_is_refused_before_the_arm_moves(tmp_path):
    config = ExciteConfig(ik_class=1, frames=600, episode_frames=600, min_scale=1.5, centres=2)
    summary = collect_excite(config, tmp_path, sim_backend)
    (episode,) = summary.episodes
    assert "no posture of 2 drawn lets every joint move" in episode.stop_reason
    assert episode.frames == 0
    with pytest.raises(RecipeError, match="at least one harmonic"):
        collect_excite(ExciteConfig(harmonics=0), tmp_path / "b", sim_backend)


def test_the_cli_records_a_hands_off_excitation_inside_the_class(tmp_path, seed_offset):
    seed = 4 + seed_offset
    result = CliRunner().invoke(main, ["excite", "--ik-class", "1", "--frames", "1500", "--episode", "15s",
                                       "--seed", str(seed), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    (path,) = sorted(tmp_path.glob("*.mcap"))
    assert path.name == f"excite_ik1_s{seed}_e0000.mcap"
    log = read_log(path)
    assert log.metadata["recipe"] == "excite"
    names = [e.get("event") for _, e in log.events]
    assert names[:3] == ["excite_start", "excitation", "still_start"] and names[-1] == "excite_end"
    end = log.events[-1][1]
    assert end["stop"] is None and end["frames"] == 1500
    excitation = log.events[1][1]
    q = log.topics["/joint_states"].values[:, :6]
    assert len(q) == 1500
    # ends at rest where it began (the encoder's resolution and the servo's settling apart)
    np.testing.assert_allclose(q[-1], excitation["centre"], atol=2e-3)
    np.testing.assert_allclose(q[-1], q[-5], atol=5e-4)
    qd = np.gradient(q, PERIOD, axis=0)
    # every speed up to the top, not one cruise speed: the speeds of the moving frames spread
    for j in range(6):
        moving = np.abs(qd[:, j])[np.abs(qd[:, j]) > 0.05 * np.abs(qd[:, j]).max()]
        between = (moving > 0.2 * moving.max()) & (moving < 0.8 * moving.max())
        assert between.mean() > 0.3, (j, between.mean())
    classes = load_ik_classes()
    c = get_class(classes, 1)
    ik = ArmIK(RobotModel.load(c.scene("sphere50", holes=False)))
    tips = np.array([ik.forward(x)[1] for x in q[::5]])
    # inside the class's box grown by the safety monitor's margin less the recipe's clearance,
    # as the check required, with the servo's tracking error (under 2 mm) beside it
    margin = SafetyLimits().workspace_margin - ExciteConfig().clearance + 0.002
    assert (tips >= c.box_min - margin).all() and (tips <= c.box_max + margin).all()
    assert "excite" in CliRunner().invoke(main, ["info", str(path)]).output
