"""The paper's validation experiments (ftcollect experiment): each runs on a small scale with
real estimators (an MLP, the linear model and the identified momentum observer, exported and
run online), its outputs parse and agree with its logs, and an estimator that says zero makes
every force-controlled experiment fail visibly."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.tick_loop import TickLoop
from ftcollect.estimators import Estimator
from ftcollect.estimators.wrench_source import EstimatorWrenchSource, ZeroEstimator
from ftcollect.experiments.report import load_runs
from ftcollect.experiments.spiral import spiral
from ftcollect.experiments.trace import read_trace
from ftcollect.logfile import read_log
from ftcollect.robots import RobotModel, SceneConfig
from ftcollect.sim import SimRobot

pytest.importorskip("torch")
pytest.importorskip("onnxruntime")


def _ok(args: list[str]):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output + repr(r.exception)
    return r


@pytest.fixture(scope="module")
def runs(tmp_path_factory, seed_offset) -> Path:
    """Three minutes of fsds, and an MLP, the linear model and the GMO made on it, exported."""
    root = tmp_path_factory.mktemp("exp")
    _ok(["fsds", "--ik-class", "1", "--frames", "18000", "--episode", "30s", "--seed", str(5 + seed_offset),
         "--workers", "2", "--out", str(root / "logs")])
    _ok(["convert", str(root / "logs"), "--name", "t", "--version", "1.0.0", "--out", str(root / "reg")])
    data = str(root / "reg" / "t" / "1.0.0")
    _ok(["train", "--data", data, "--configs", "fsds_ik1", "--model", "mlp", "--hidden", "256", "--epochs", "15",
         "--batch-size", "256", "--seed", "0", "--out", str(root / "mlp256")])
    _ok(["train", "--data", data, "--configs", "fsds_ik1", "--model", "linear", "--out", str(root / "linear")])
    _ok(["identify", "--data", data, "--configs", "fsds_ik1", "--out", str(root / "gmo")])
    for run in ("mlp256", "linear", "gmo"):
        _ok(["export", "--model", str(root / run)])
    return root


def _experiment(runs: Path, name: str, out: Path, *extra: str, estimators=("mlp256", "linear", "gmo", "zero")):
    args = ["experiment", name, "--ik-class", "1", "--out", str(out), *extra]
    for e in estimators:
        args += ["--estimator", e if e in ("zero", "ft") else str(runs / e)]
    return CliRunner().invoke(main, args)


def _table(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["model", "rmse_fx", "rmse_fy", "rmse_fz", "rmse_tx", "rmse_ty", "rmse_tz", "frames"]
    return {r[0]: np.array([float(v) for v in r[1:7]]) for r in rows[1:]}


def test_free_motion_runs_every_estimator_online_on_the_same_log(runs, tmp_path, seed_offset):
    out = tmp_path / "fm"
    r = _experiment(runs, "free-motion", out, "--duration", "60s", "--episode", "30s", "--workers", "2",
                    "--seed", str(1000 + seed_offset))
    assert r.exit_code == 0, r.output
    assert "Table II" in r.output
    table = _table(out / "table.csv")
    assert set(table) == {"mlp256", "linear", "gmo", "zero", "F/T sensor vs truth"}
    # each estimator beats knowing nothing on every force axis (measured: 0.15-0.45x zero's)
    for label in ("mlp256", "linear", "gmo"):
        assert (table[label][:3] < 0.7 * table["zero"][:3]).all(), (label, table[label], table["zero"])
    assert (table["F/T sensor vs truth"][:3] < 0.3).all()
    assert (out / "figures" / "none.png").stat().st_size > 10_000
    logs = sorted((out / "logs").glob("*.mcap"))
    assert len(logs) == 2
    scored = []
    for log in logs:
        data = read_log(log)
        trace = read_trace(log.with_name(log.name.replace(".mcap", ".trace.csv")))
        q, i = data.topics["/joint_states"].values[:, :6], data.topics["/joint_states"].values[:, 6:]
        assert len(trace.t) == len(q)                   # one trace row per logged frame
        # the trace's estimates are each estimator's online output on the logged frames
        for label, artefact in (("mlp256", "mlp256/estimator.onnx"), ("gmo", "gmo/observer.json")):
            est = Estimator(runs / artefact)
            replay = np.array([est.step(q[k], i[k]) for k in range(len(q))])
            np.testing.assert_allclose(trace.estimates[label], replay, rtol=1e-4, atol=1e-4)
        np.testing.assert_array_equal(trace.estimates["zero"], 0.0)
        keep = trace.phase != "still"
        scored.append((trace.estimates["gmo"][keep] - trace.measured[keep]))
    # and the table is their RMSE against the measurement after the tare
    rmse = np.sqrt(np.mean(np.concatenate(scored) ** 2, axis=0))
    np.testing.assert_allclose(table["gmo"], rmse, rtol=1e-4)


def test_spiral_holds_20_n_on_the_sensor_and_fails_visibly_with_a_useless_estimator(runs, tmp_path):
    out = tmp_path / "spiral"
    r = _experiment(runs, "spiral", out, estimators=("gmo", "zero"))
    assert r.exit_code == 0, r.output
    assert "FAILED: the spiral task with zero in the loop" in r.output
    outcome = json.loads((out / "outcome.json").read_text())["runs"]
    assert set(outcome) == {"ft", "gmo", "zero"}
    sensor = outcome["ft"]["episodes"][0]
    # the sensor in the loop: contact, the whole spiral, 20 N held (measured 0.5 N RMS, 20.1 N mean)
    assert outcome["ft"]["passed"] and sensor["touched"] and sensor["completed"]
    assert abs(sensor["normal_mean_n"] - 20.0) < 1.5 and sensor["normal_rms_error_n"] < 3.0
    assert abs(sensor["true_normal_rms_error_n"] - sensor["normal_rms_error_n"]) < 0.5
    # zero never senses the plate: the press pushes its command 5 mm into it (the monitor's
    # force ceiling may stop it before), and no spiral is made
    zero = outcome["zero"]["episodes"][0]
    assert not outcome["zero"]["passed"] and not zero["touched"] and not zero["completed"]
    events = [e["event"] for _, e in read_log(next((out / "runs" / "zero").glob("*.mcap"))).events]
    assert "press_limit" in events or "safety_stop" in events
    assert "| zero | no | no |" in (out / "outcome.md").read_text()
    # the estimator closing the loop was stepped once per frame, as the others
    runs_ = {run.controller: run for run in load_runs(out)}
    trace = runs_["gmo"].traces[0]
    assert set(trace.estimates) == {"gmo", "zero"} and len(trace.t) == outcome["gmo"]["episodes"][0]["frames"]
    assert {"still", "press", "hold", "spiral", "lift"} <= set(runs_["ft"].traces[0].phase)
    table = (out / "table.md").read_text()
    assert "gmo (in the loop)" in table and "zero (in the loop)" in table and "Table III" in table


def test_guide_follows_the_hand_on_the_sensor_and_not_on_zero(runs, tmp_path):
    out = tmp_path / "guide"
    r = _experiment(runs, "guide", out, "--duration", "15s", "--episode", "15s", estimators=("mlp256", "zero"))
    assert r.exit_code == 0, r.output
    outcome = json.loads((out / "outcome.json").read_text())["runs"]
    # the sensor's loop follows the hand within 0.3 of its speed (measured 0.14-0.15); zero stands still
    assert outcome["ft"]["passed"] and outcome["ft"]["episodes"][0]["relative_guiding_error"] < 0.3
    zero = outcome["zero"]["episodes"][0]
    assert not outcome["zero"]["passed"] and zero["relative_guiding_error"] > 0.95
    assert zero["tool_speed_rms_mm_s"] < 1.0 < zero["ideal_speed_rms_mm_s"]
    assert "FAILED: the guide task with zero in the loop" in r.output
    assert "mlp256 (in the loop)" in (out / "table.md").read_text()


def test_insert_reports_depth_per_trial_and_zero_inserts_nothing(runs, tmp_path):
    out = tmp_path / "insert"
    r = _experiment(runs, "insert", out, "--trials", "2", "--misalignment", "max", "--workers", "2",
                    estimators=("linear", "zero"))
    assert r.exit_code == 0, r.output
    outcome = json.loads((out / "outcome.json").read_text())["runs"]
    for run in ("ft", "linear", "zero"):
        episodes = outcome[run]["episodes"]
        assert len(episodes) == 2
        for e in episodes:
            assert abs(e["offset_mm"] - 2.0) < 1e-6 and abs(e["tilt_deg"] - 5.0) < 1e-6   # the paper's trials
            assert e["depth_mm"] is None or np.isfinite(e["depth_mm"])
    # the same trials for every controller: drawn from the episode's seed
    assert [e["hole"] for e in outcome["ft"]["episodes"]] == [e["hole"] for e in outcome["zero"]["episodes"]]
    zero = outcome["zero"]["episodes"]
    assert not outcome["zero"]["passed"] and not any(e["passed"] for e in zero)
    assert all(e["depth_mm"] is None or e["depth_mm"] < 18.0 for e in zero)
    text = (out / "outcome.md").read_text()
    assert "| zero | 2 | 0 |" in text and "depth per trial (mm)" in text
    assert "FAILED: the insert task with zero in the loop" in r.output


def test_an_experiment_says_what_to_do_with_a_run_not_exported_or_an_out_in_use(runs, tmp_path):
    r = CliRunner().invoke(main, ["experiment", "spiral", "--ik-class", "1", "--out", str(tmp_path / "a"),
                                  "--estimator", str(tmp_path / "nowhere")])
    assert r.exit_code == 1 and "no such run directory" in r.output and "Traceback" not in r.output
    (tmp_path / "run").mkdir()
    r = CliRunner().invoke(main, ["experiment", "spiral", "--ik-class", "1", "--out", str(tmp_path / "b"),
                                  "--estimator", str(tmp_path / "run")])
    assert r.exit_code == 1 and "ftcollect export --model" in r.output
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "x").write_text("")
    r = CliRunner().invoke(main, ["experiment", "guide", "--ik-class", "1", "--out", str(tmp_path / "c"),
                                  "--estimator", "zero"])
    assert r.exit_code == 2 and "not empty" in r.output
    r = CliRunner().invoke(main, ["experiment", "report", str(tmp_path / "c"), "--experiment", "guide"])
    assert r.exit_code == 1 and "holds no experiment" in r.output
    # an estimator made at 100 Hz on a robot at 125 Hz: refused before anything runs
    r = _experiment(runs, "guide", tmp_path / "d", "--control-rate", "125", estimators=("gmo",))
    assert r.exit_code == 1 and "10 ms apart (100 Hz)" in r.output and "8 ms period" in r.output, r.output
    assert not list((tmp_path / "d").rglob("*.mcap"))
    # a loop on a network's unfiltered estimate is a comparison on the simulator, never a real arm's
    r = _experiment(runs, "insert", tmp_path / "e", "--unfiltered-estimate", "--robot", "bcap://127.0.0.1",
                    "--ft", "netft://127.0.0.1", estimators=("mlp256",))
    assert r.exit_code == 2 and "--unfiltered-estimate is a comparison on the simulator" in r.output, r.output


def test_the_spiral_is_archimedean_at_constant_speed():
    path = spiral(0.01, 2.0, 0.01, 0.01)
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert np.allclose(step[:-1], 1e-4, rtol=0.02)          # 10 mm/s at 100 Hz along the curve
    r, theta = np.linalg.norm(path, axis=1), np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    far = r > 0.002
    np.testing.assert_allclose(r[far], 0.01 * (theta[far] - theta[0]) / (2 * np.pi), atol=2e-4)
    assert abs(r[-1] - 0.02) < 1e-6                          # two turns of 10 mm


def test_the_loop_steps_an_estimator_once_per_recorded_frame(sphere):
    class Counting(ZeroEstimator):
        steps = 0

        def step(self, q, current):
            Counting.steps += 1
            return np.full(6, float(Counting.steps))

    model = RobotModel.load(SceneConfig(tool="sphere50"))
    with SimRobot(model, seed=0, realism="ideal") as robot:
        source = EstimatorWrenchSource(Counting(), robot)
        from ftcollect.logfile import LogWriter
        import tempfile
        with tempfile.TemporaryDirectory() as d, LogWriter(Path(d) / "x.mcap", {}, model.joint_names,
                                                           with_truth=True) as log:
            loop = TickLoop(robot, None, log)
            loop.observers.append(source.observe)
            q = robot.read_state().position
            for k in range(5):
                loop.run([(q, None)])
                # the controller asks about the state the loop just recorded: no second step
                assert source.wrench(robot.read_state(), np.eye(3))[0] == k + 1
    assert Counting.steps == 5
    # a state no newer than the last stepped on (a real driver's held cycle handed back after
    # the controller read the latest) is not stepped on: the estimator runs in order
    from ftcollect.robot import RobotState
    old = RobotState(stamp=0.0, position=q, current=np.zeros(6), wrench=None)
    assert source.observe(old)[0] == 5 and Counting.steps == 5
    source.observed = True                  # stepped by a loop: the controller only reads
    new = RobotState(stamp=99.0, position=q, current=np.zeros(6), wrench=None)
    assert source.wrench(new, np.eye(3))[0] == 5 and Counting.steps == 5


def test_the_controller_gets_a_networks_estimate_low_passed_in_its_band_and_the_observers_as_it_comes(runs):
    from ftcollect.datasets.signals import DerivativeFilter
    from ftcollect.estimators import Estimator
    from ftcollect.robot import RobotState

    assert Estimator(runs / "mlp256" / "estimator.onnx").band == DerivativeFilter()     # the release's 10 Hz
    assert Estimator(runs / "gmo" / "observer.json").band is None                       # no q̈: its own gain

    class Swinging(ZeroEstimator):
        """3 N on every axis, plus a 20 N swing at 45 Hz (the unfiltered loop's limit cycle)."""
        band, period, k = DerivativeFilter(), 0.01, 0

        def step(self, q, current):
            self.k += 1
            return np.full(6, 3.0 + 20.0 * np.sin(2 * np.pi * 45.0 * self.k * self.period))

    q = np.zeros(6)
    for smooth, swing in ((True, 0.5), (False, 19.0)):
        source = EstimatorWrenchSource(Swinging(), smooth=smooth)
        got = np.array([source.wrench(RobotState(k * 0.01, q, np.zeros(6), None), np.eye(3))[2] for k in range(300)])
        assert abs(got[100:].mean() - 3.0) < 0.3
        assert (np.abs(got[100:] - 3.0).max() < swing) == smooth, np.abs(got[100:] - 3.0).max()
        raw = 3.0 + 20.0 * np.sin(2 * np.pi * 45.0 * 300 * 0.01)
        assert source.latest[2] == pytest.approx(raw)                  # what the experiments score: as it came


def test_tare_estimate_takes_the_hold_mean_off_the_loop_estimate(runs, tmp_path):
    out = tmp_path / "tared"
    r = _experiment(runs, "spiral", out, "--tare-estimate", "--no-sensor-run", estimators=("mlp256",))
    assert r.exit_code == 0, r.output
    (run,) = load_runs(out)
    offset = np.array(run.outcomes[0]["estimate_offset"])
    trace = run.traces[0]
    still = trace.phase == "still"
    assert still.sum() == 100                                   # the 1 s tare hold
    np.testing.assert_allclose(offset, trace.estimates["mlp256"][still].mean(axis=0), rtol=1e-4, atol=1e-4)


def test_the_wrench_gain_is_the_identity_for_the_observer_and_says_what_a_network_senses(runs, tmp_path):
    """A wrench superposed on the currents through the kinematics (Δi = -Jᵀ w / k_t): the
    momentum observer, physics itself, gives it back on every axis; the network on what its
    data taught it through the currents; zero input to the currents, zero gain."""
    data = str(runs / "reg" / "t" / "1.0.0")
    r = _ok(["evaluate", "--model", str(runs / "gmo"), "--model", str(runs / "mlp256"), "--data", data,
             "--configs", "fsds_ik1", "--split", "test", "--gain", "--out", str(tmp_path / "ev")])
    assert "wrote" in r.output and "gain.md" in r.output
    text = (tmp_path / "ev" / "gain.md").read_text()
    rows = [[float(v) for v in line.split("|")[2:9]] for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("| Model")]
    gmo, mlp = rows                                 # in the order given
    # the observer: its identified effort gains are k_t within a few per cent (measured 0.97-1.01, cross 0.06)
    assert all(0.85 < g < 1.15 for g in gmo[:6]), gmo
    assert gmo[6] < 0.3, gmo
    # the network learned the forces through the currents, in part (measured 0.6-0.8 on the paper's data)
    assert all(0.2 < g < 1.3 for g in mlp[:3]), mlp


def test_sensor_noise_closes_the_loop_on_the_sensor_plus_white_noise(runs, tmp_path):
    out = tmp_path / "noisy"
    r = _experiment(runs, "spiral", out, "--sensor-noise", "4,0", estimators=("ft",))
    assert r.exit_code == 0, r.output
    (run,) = load_runs(out)
    o = run.outcomes[0]
    assert run.controller == "ft+noise-4N-0Nm" and o["sensor_noise"] == [4.0, 0.0]
    # the clean sensor holds 20 N within 1.3 N RMS (measured); 4 N of noise in the loop shakes it
    assert o["touched"] and o["normal_rms_error_n"] > 1.5, o
    for bad in ("4", "a,b", "-1,0"):
        r = _experiment(runs, "spiral", tmp_path / "x", "--sensor-noise", bad, estimators=("ft",))
        assert r.exit_code == 2 and "N,NM" in r.output or "0 or more" in r.output, r.output
    r = _experiment(runs, "free-motion", tmp_path / "y", "--sensor-noise", "1,0", estimators=("zero",))
    assert r.exit_code == 2 and "force-controlled" in r.output
