"""Admittance force control and the csds recipe: the force tracks its reference, the pin
stays on the plate while it slides, and the logs convert like any other."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.csds import CsdsConfig, Plane
from ftcollect.errors import RecipeError
from ftcollect.control.admittance import Admittance, AdmittanceGains, ForceController
from ftcollect.control.wrench import FTWrenchSource
from ftcollect.logfile import read_log
from ftcollect.errors import ControlError
from ftcollect.planners import get_class, load_ik_classes
from ftcollect.robots.model import RobotModel
from ftcollect.sim import GuidingHand, SimRobot

REDRAW = 20           # frames: 0.2 s at 100 Hz


def _cli(*args: str) -> str:
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def logs(tmp_path_factory, seed_offset) -> dict[int, Path]:
    out = {}
    for c in (1, 3):                     # a horizontal plate and a vertical one
        d = tmp_path_factory.mktemp(f"csds{c}")
        text = _cli("csds", "--ik-class", str(c), "--duration", "40s", "--episode", "40s", "--hold", "5s",
                    "--seed", str(seed_offset), "--out", str(d))
        assert "contacts 3" in text and "no contact 0" in text, text
        out[c] = next(d.glob("*.mcap"))
    return out


def _phases(log, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the hold and slide phases (hold_start .. slide_end), and of holds alone."""
    ev = [(tt, e["event"]) for tt, e in log.events]
    pressed, hold = np.zeros(len(t), bool), np.zeros(len(t), bool)
    for tt, e in ev:
        if e == "hold_start":
            ends = [x for x, n in ev if x > tt and n == "slide_end"]
            slide = [x for x, n in ev if x > tt and n == "slide_start"]
            pressed |= (t > tt) & (t < (ends[0] if ends else t[-1] + 1))
            hold |= (t > tt) & (t < (slide[0] if slide else t[-1] + 1))
    return pressed, hold


def _normal_forces(path: Path) -> dict[str, np.ndarray]:
    """Per frame: reference, measured (tared F/T) and true applied normal force on the plate."""
    log = read_log(path)
    c = get_class(load_ik_classes(None), int(log.metadata["ik_class"]))
    model = RobotModel.load(c.scene("pin20"))
    plane = Plane.of(c, 0.03)
    js, ft = log.topics["/joint_states"], log.topics["/ft_sensor/wrench"]
    truth, ref = log.topics["/sim/external_wrench"], log.topics["/reference/wrench"]
    t = js.time
    rot = np.array([model.sensor_rotation(q) for q in js.values[:, :6]])
    into = plane.rotation[:, 2]
    still = (t >= log.event_times("still_start")[0]) & (t <= log.event_times("still_end")[0])
    w = model.tool.compensate(ft.values, rot)
    w -= w[still].mean(axis=0)
    by_stamp = dict(zip(ref.time.tolist(), ref.values[:, 2].tolist()))
    pressed, hold = _phases(log, t)
    return {"t": t, "ref": np.array([by_stamp[x] for x in t.tolist()]),
            "measured": -np.einsum("kij,kj->ki", rot, w[:, :3]) @ into,
            "true": -np.einsum("kij,kj->ki", rot, truth.values[:, :3]) @ into,
            "pressed": pressed, "hold": hold, "ref_frames": len(ref.time), "frames": len(t)}


@pytest.mark.parametrize("ik_class", [1, 3])
def test_the_normal_force_tracks_its_random_reference_without_losing_contact(logs, ik_class):
    f = _normal_forces(logs[ik_class])
    assert f["ref_frames"] == f["frames"]                      # a reference for every frame
    m = f["pressed"]
    assert m.sum() > 1500                                      # holds of 5 s and the slides
    ref, meas = f["ref"][m], f["measured"][m]
    # references: re-drawn every 0.2 s, within 4-30 N
    assert ref.min() >= 4.0 and ref.max() <= 30.0
    frames = np.flatnonzero(m)
    runs = np.split(np.arange(len(frames)), np.flatnonzero(np.diff(frames) > 1) + 1)   # one per contact
    changes = [r[1:][np.diff(ref[r]) != 0] for r in runs]
    gaps = np.concatenate([np.diff(c) for c in changes])
    assert len(gaps) > 80 and (gaps == REDRAW).all(), np.unique(gaps)
    assert np.std(ref) > 6.0                                   # uniform on 4-30 N: 7.5 N
    # tracking. The loop is first order with tau = D / k_contact ~ 4000 / 4e4 N/m = 0.1 s; a
    # reference drawn anew every T = 0.2 s (steps of RMS 26 / sqrt(6) = 10.6 N) then leaves
    # an RMS error of 10.6 sqrt(tau / 2T (1 - exp(-2T / tau))) = 4.9 N, and in the last
    # 50 ms of each interval 10.6 exp(-0.15 / tau) = 2.4 N
    rms = float(np.sqrt(np.mean((meas - ref) ** 2)))
    late = np.concatenate([np.arange(a - 5, a) for c in changes for a in c[1:]])
    settled = float(np.sqrt(np.mean((meas[late] - ref[late]) ** 2)))
    print(f"IK class {ik_class}: normal force RMS tracking error {rms:.2f} N, settled {settled:.2f} N")
    assert rms < 5.5 and settled < 3.5
    # in contact, no chatter: the true contact force stays on in >= 99 % of hold + slide frames
    assert np.mean(f["true"][m] > 0.1) >= 0.99
    # the F/T, tared and compensated, reads the true contact force (sensor noise 0.1 N)
    assert np.sqrt(np.mean((meas - f["true"][m]) ** 2)) < 0.3


def test_csds_logs_convert_into_csds_configs(logs, tmp_path):
    from ftcollect.train.data import load

    for path in logs.values():
        (tmp_path / "logs").mkdir(exist_ok=True)
        (tmp_path / "logs" / path.name).write_bytes(path.read_bytes())
    _cli("convert", str(tmp_path / "logs"), "--name", "contact", "--version", "1.0.0", "--split", "0/0/1",
         "--out", str(tmp_path / "reg"))
    release = tmp_path / "reg" / "contact" / "1.0.0"
    for c in (1, 3):
        frames = load(release, (f"csds_ik{c}",), "test")
        assert len(frames) == 4000
        assert np.abs(frames.y[:, 2]).max() > 20.0 or np.abs(frames.y[:, :3]).max() > 20.0


def test_same_seed_same_log(logs, tmp_path, seed_offset):
    _cli("csds", "--ik-class", "1", "--duration", "40s", "--episode", "40s", "--hold", "5s", "--seed", str(seed_offset),
         "--out", str(tmp_path))
    assert next(tmp_path.glob("*.mcap")).read_bytes() == logs[1].read_bytes()


def test_admittance_moves_at_error_over_damping_within_its_limits():
    g = AdmittanceGains(mass=(1.0,) * 3 + (0.01,) * 3, damping=(1000.0,) * 3 + (2.0,) * 3, max_speed=0.02,
                        max_offset=0.05)
    a = Admittance(g, 0.01)
    for _ in range(100):
        x = a.update(np.array([5.0, 0, 0, 0, 0, 0.01]))
    np.testing.assert_allclose(a.v[[0, 5]], [5.0 / 1000, 0.01 / 2.0], rtol=1e-6)   # e / D
    for _ in range(100):
        x = a.update(np.array([0.0, 0, 100.0, 0, 0, 0]))                         # 0.1 m/s asked
    assert np.linalg.norm(a.v[:3]) <= 0.02 + 1e-12
    for _ in range(400):
        x = a.update(np.array([0.0, 0, 100.0, 0, 0, 0]))
    assert np.linalg.norm(x[:3]) <= 0.05 + 1e-12
    with pytest.raises(ControlError, match="damping"):
        AdmittanceGains(damping=(0.0,) * 6)


def test_the_controller_yields_to_a_hand_along_the_force_in_the_task_frame():
    c = get_class(load_ik_classes(None), 1)
    model = RobotModel.load(c.scene("sphere50"))
    hand = GuidingHand()
    with SimRobot(model, start=np.asarray(c.nominal), hand=hand) as robot:
        robot.step()
        s = robot.read_state()
        source = FTWrenchSource.tared(model.tool, s.wrench[None], model.sensor_rotation(s.position)[None])
        fc = ForceController(model, source, AdmittanceGains(), robot.control_period, task_rotation=np.eye(3))
        nominal = fc.ik.pose(s.position)
        push = np.array([0.0, 8.0, 0.0])
        hand.set(push)                                  # at the tool tip, base frame
        for _ in range(100):
            s = robot.read_state()
            q, qd = fc.command(s, nominal, np.zeros(6))
            robot.send_setpoint(q, qd)
            robot.step()
        moved = fc.ik.pose(robot.read_state().position)[1] - nominal[1]
    # what the tool applies is minus the hand's push, in base axes, with no moment about the tip
    np.testing.assert_allclose(fc.wrench[:3], -push, atol=0.5)
    assert np.abs(fc.wrench[3:]).max() < 0.05
    # and the tool gave way along the push at ~F / D = 8 / 4000 m/s for ~1 s
    assert moved[1] > 0.001 and abs(moved[0]) < 0.3 * moved[1] and abs(moved[2]) < 0.3 * moved[1]


def test_bad_csds_settings_are_refused_before_anything_runs(tmp_path):
    with pytest.raises(RecipeError, match="force range"):
        CsdsConfig(force_range=(30.0, 4.0))
    with pytest.raises(RecipeError, match="contact ceiling"):
        CsdsConfig(force_range=(4.0, 90.0))
    result = CliRunner().invoke(main, ["csds", "--ik-class", "1", "--force-range", "4", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "LOW,HIGH" in result.output
