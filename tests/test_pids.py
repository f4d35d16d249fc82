"""Pin insertion: misaligned pins go in, a pin that cannot go in is called a jam and the
recipe moves on, and the logs convert."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.logfile import read_log
from ftcollect.robots.scene import data_path


def _outcomes(path) -> list[dict]:
    return [e for _, e in read_log(path).events if e["event"] in ("success", "failure")]


def test_aligned_pins_insert_to_full_depth_within_the_force_ceiling(tmp_path):
    result = CliRunner().invoke(main, ["pids", "--ik-class", "1", "--duration", "40s", "--max-offset", "0",
                                       "--max-tilt", "0", "--seed", "1", "--out", str(tmp_path / "logs")])
    assert result.exit_code == 0, result.output
    path = next((tmp_path / "logs").glob("pids_ik1_*.mcap"))
    outcomes = _outcomes(path)
    assert len(outcomes) >= 3 and all(o["outcome"] == "inserted" for o in outcomes), outcomes
    assert all(o["depth_mm"] >= 18.0 for o in outcomes)
    log = read_log(path)
    holes = {tuple(e["hole"]) for _, e in log.events if e["event"] == "trial_start"}
    assert len(holes) >= 3                                         # several holes of the class
    ft = log.topics["/sim/external_wrench"].values[:, :3]
    assert np.linalg.norm(ft, axis=1).max() < 120.0                # the trial ceiling, never reached
    ref = log.topics["/reference/wrench"].values
    assert len(ref) == len(log.topics["/joint_states"].time) and ref[:, 2].max() == 5.0
    result = CliRunner().invoke(main, ["convert", str(tmp_path / "logs"), "--name", "pi", "--version", "1.0.0",
                                       "--out", str(tmp_path / "reg")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "reg" / "pi" / "1.0.0" / "data" / "pids_ik1").is_dir()


def test_a_pin_that_cannot_go_in_is_a_logged_jam_and_the_recipe_goes_on(tmp_path):
    # the class-1 holes made 0.2 mm narrower than the pin: no insertion can succeed
    text = (data_path("vs060", "ik_classes.toml").read_text()
            .replace("chamfer = 0.0025 }", "chamfer = 0.0025, diameter = 0.0198 }"))
    classes = tmp_path / "narrow.toml"
    classes.write_text(text)
    result = CliRunner().invoke(main, ["pids", "--ik-class", "1", "--duration", "50s", "--max-offset", "0",
                                       "--max-tilt", "0", "--classes", str(classes), "--out", str(tmp_path / "logs")])
    assert result.exit_code == 0, result.output
    outcomes = _outcomes(next((tmp_path / "logs").glob("*.mcap")))
    assert len(outcomes) >= 2, outcomes                            # it moved on to the next hole
    # each ends as a logged failure at the bore's mouth: a stall (jammed) or, where the pin
    # rocking on the rigid seat spikes the force, the trial's force ceiling; never a hang
    assert all(o["outcome"] in ("jammed", "force_ceiling") and o["depth_mm"] < 3.0 for o in outcomes), outcomes
    assert any(o["outcome"] == "jammed" for o in outcomes), outcomes
    assert all(o["seconds"] < 15.0 for o in outcomes)              # the 10 s stall rule, not the timeout


def test_misaligned_pins_insert_in_nine_of_ten_trials_within_the_force_ceiling(tmp_path):
    """Ten seeded trials from up to 2 mm / 5 deg off the hole's axis (the recipe's defaults):
    at least nine reach 18 mm, each under the trial's 120 N ceiling, and a failure is logged
    as one. (One sample of ten; the rate over hundreds of trials is in the README.)"""
    result = CliRunner().invoke(main, ["pids", "--ik-class", "1", "--duration", "200s", "--episode", "100s",
                                       "--workers", "2", "--seed", "0", "--out", str(tmp_path / "logs")])
    assert result.exit_code == 0, result.output
    trials, stops = [], []
    for path in sorted((tmp_path / "logs").glob("pids_ik1_*.mcap")):
        log = read_log(path)
        force = np.linalg.norm(log.topics["/sim/external_wrench"].values[:, :3], axis=1)
        t = log.topics["/joint_states"].time
        start = None
        for stamp, e in log.events:
            if e["event"] == "trial_start":
                start = (stamp, e)
            elif e["event"] in ("success", "failure"):
                assert start is not None
                during = (t >= start[0]) & (t <= stamp)
                trials.append((start[1], e, float(force[during].max())))
            elif e["event"] == "pids_end":
                stops.append(e["stop"])
    assert stops == [None, None], stops                              # no safety stop
    assert len(trials) >= 10, len(trials)
    first = trials[:10]
    drawn = np.array([(s["offset_mm"], s["tilt_deg"]) for s, _, _ in first])
    assert drawn[:, 0].max() > 1.5 and drawn[:, 1].max() > 4.0      # the misalignment is real
    inserted = [(e, f) for _, e, f in first if e["outcome"] == "inserted"]
    assert len(inserted) >= 9, [e["outcome"] for _, e, _ in first]
    assert all(e["depth_mm"] >= 18.0 and f < 120.0 for e, f in inserted), inserted
    assert all(e["event"] == "failure" and e["outcome"] for _, e, _ in first if e["outcome"] != "inserted")
