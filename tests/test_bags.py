"""Other robots' bags: ROS 2 and ROS 1, foreign names and rates, jitter and a gap."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from ftcollect.cli import main
from ftcollect.datasets.bags import MappingError, TopicMapping, read_bag
from ftcollect.schemas.frames import SCHEMA, WRENCH as WRENCH_COLUMNS

NAMES = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
ORDER = [2, 0, 1, 5, 3, 4]                 # the bag's joint order differs from the mapping's


def q_of(t):
    return np.column_stack([0.3 * np.sin(0.5 * t + k) for k in range(6)])


def _messages(seed: int, gap: tuple[float, float]):
    """Joint states at 500 Hz and F/T at 250 Hz with jitter, 0..6 s, nothing during `gap`."""
    rng = np.random.default_rng(seed)
    js = np.arange(0, 6, 1 / 500) + rng.normal(0, 2e-4, 3000)
    ft = np.arange(0, 6, 1 / 250) + rng.normal(0, 4e-4, 1500)
    keep = lambda t: (t > 0) & ~((t > gap[0]) & (t < gap[1]))  # noqa: E731
    return np.sort(js[keep(js)]), np.sort(ft[keep(ft)])


def _write(path: Path, ros1: bool, seed: int) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    js_t, ft_t = _messages(seed, gap=(2.9, 3.3))
    prefix = "msg/"                      # rosbags names types pkg/msg/Name for ROS 1 too
    Time = T["builtin_interfaces/msg/Time"] if not ros1 else T["builtin_interfaces/msg/Time"]
    with (Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)) as w:
        cj = w.add_connection("/robot/joints", f"sensor_msgs/{prefix}JointState", typestore=ts)
        cf = w.add_connection("/ati/wrench", f"geometry_msgs/{prefix}WrenchStamped", typestore=ts)
        events = [(t, "js") for t in js_t] + [(t, "ft") for t in ft_t]
        for t, kind in sorted(events):
            stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
            if kind == "js":
                q = q_of(np.array([t]))[0]
                hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="", **({"seq": 0} if ros1 else {}))
                msg = T["sensor_msgs/msg/JointState"](header=hdr, name=[NAMES[k] for k in ORDER],
                                                      position=q[ORDER], velocity=np.zeros(0),
                                                      effort=1000.0 * (q[ORDER] + 1))    # mA
                conn, name = cj, "sensor_msgs/msg/JointState"
            else:
                hdr = T["std_msgs/msg/Header"](stamp=stamp, frame_id="ati", **({"seq": 0} if ros1 else {}))
                v3 = T["geometry_msgs/msg/Vector3"]
                msg = T["geometry_msgs/msg/WrenchStamped"](header=hdr, wrench=T["geometry_msgs/msg/Wrench"](
                    force=v3(x=t, y=2 * t, z=-t), torque=v3(x=0.1, y=0.2, z=0.3)))
                conn, name = cf, "geometry_msgs/msg/WrenchStamped"
            data = ts.serialize_ros1(msg, name) if ros1 else ts.serialize_cdr(msg, name)
            w.write(conn, int(t * 1e9) + 1_000_000, data)       # log time 1 ms after the stamp


MAPPING = f"""
joint_states = "/robot/joints"
joint_names = {json.dumps(NAMES)}
current_scale = 0.001
wrench = "/ati/wrench"
stamps = "header"
rate = 100.0
max_gap = 0.1
recipe = "fsds"
ik_class = 4
"""


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("bags")
    _write(root / "ros2_bag", ros1=False, seed=1)
    _write(root / "robot.bag", ros1=True, seed=2)
    mapping = root / "mapping.toml"
    mapping.write_text(MAPPING)
    return root / "ros2_bag", root / "robot.bag", mapping


def test_both_bags_resample_onto_the_output_clock_and_the_gap_splits_them(bags):
    ros2, ros1, mapping_file = bags
    mapping = TopicMapping.load(mapping_file)
    for bag in (ros2, ros1):
        data = read_bag(bag, mapping)
        assert len(data.segments) == 2                                # split at the 0.4 s gap
        first, second = data.segments
        assert first.time[-1] < 2.91 and second.time[0] > 3.29
        for seg in data.segments:
            np.testing.assert_allclose(np.diff(seg.time), 0.01, atol=1e-9)
            np.testing.assert_allclose(seg.position, q_of(seg.time), atol=2e-4)   # joint order restored
            np.testing.assert_allclose(seg.current, q_of(seg.time) + 1, atol=2e-4)  # mA -> A
            np.testing.assert_allclose(seg.wrench[:, 0], seg.time, atol=2e-3)


def test_bags_convert_into_the_release_schema(bags, tmp_path):
    ros2, ros1, mapping_file = bags
    result = CliRunner().invoke(main, ["convert", str(ros2), str(ros1), "--mapping", str(mapping_file),
                                       "--name", "foreign", "--version", "0.1.0", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    release = tmp_path / "foreign" / "0.1.0"
    manifest = json.loads((release / "manifest.json").read_text())
    episodes = sorted(e for s in manifest["splits"]["fsds_ik4"].values() for e in s)
    assert episodes == ["robot_seg000", "robot_seg001", "ros2_bag_seg000", "ros2_bag_seg001"]
    frames = pd.concat(pd.read_parquet(p) for p in release.glob("data/fsds_ik4/*.parquet"))
    assert len(frames) == sum(manifest["frames"]["fsds_ik4"].values())
    table_schema = pd.read_parquet(next(release.glob("data/fsds_ik4/*.parquet"))).columns.tolist()
    assert table_schema == SCHEMA.names
    assert frames.true_fx.isna().all()                               # no ground truth for real bags
    assert manifest["converter"]["resampling"]["rate"] == 100.0
    # a mapping that does not say what effort holds means motor current, as every bag did
    assert manifest["effort"] == {"fsds_ik4": {"quantity": "current", "unit": "A"}}
    assert manifest["converter"]["mapping"]["effort_quantity"] == "current"


def test_a_mapping_of_joint_torques_makes_a_release_of_joint_torques(bags, tmp_path):
    ros2, _, mapping_file = bags
    torque_mapping = tmp_path / "torque.toml"
    torque_mapping.write_text(mapping_file.read_text() + 'effort_quantity = "torque"\n')
    mapping = TopicMapping.load(torque_mapping)
    assert mapping.effort_quantity == "torque"
    result = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(torque_mapping),
                                       "--name", "torques", "--version", "0.1.0", "--out", str(tmp_path / "reg")])
    assert result.exit_code == 0, result.output
    assert "fsds_ik4: " in result.output and "i1..i6 hold joint torque (Nm)" in result.output
    release = tmp_path / "reg" / "torques" / "0.1.0"
    manifest = json.loads((release / "manifest.json").read_text())
    assert manifest["effort"] == {"fsds_ik4": {"quantity": "torque", "unit": "Nm"}}
    assert manifest["converter"]["mapping"]["effort_quantity"] == "torque"
    assert "| fsds_ik4 | joint torque (Nm) |" in (release / "README.md").read_text()
    import pyarrow.parquet as pq
    for f in release.glob("data/fsds_ik4/*.parquet"):         # each file says it on its own too
        meta = pq.read_schema(f).metadata
        assert meta[b"ftcollect_effort"] == b"torque" and meta[b"ftcollect_effort_unit"] == b"Nm"
    frames = pd.concat(pd.read_parquet(p) for p in release.glob("data/fsds_ik4/*.parquet"))
    q = frames[[f"q{j}" for j in range(1, 7)]].to_numpy()
    np.testing.assert_allclose(frames[[f"i{j}" for j in range(1, 7)]].to_numpy(), q + 1, atol=2e-4)   # as scaled


def test_an_effort_quantity_that_is_neither_is_refused_with_the_choices(bags, tmp_path):
    _, _, mapping_file = bags
    bad = tmp_path / "volts.toml"
    bad.write_text(mapping_file.read_text() + 'effort_quantity = "volts"\n')
    with pytest.raises(MappingError, match=rf"mapping {re.escape(str(bad))}: effort_quantity = 'volts': write "
                                           r'"current" .* or "torque"'):
        TopicMapping.load(bad)
    with pytest.raises(MappingError, match="effort_quantity = 'Torque'"):
        TopicMapping(effort_quantity="Torque")        # type: ignore[arg-type]
    result = CliRunner().invoke(main, ["convert", str(bags[0]), "--mapping", str(bad), "--name", "x",
                                       "--version", "0.1.0", "--out", str(tmp_path / "reg")])
    assert result.exit_code == 1 and "effort_quantity = 'volts'" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "reg").exists()


def test_bag_errors_name_what_to_pass(bags, tmp_path):
    ros2, _, mapping_file = bags
    with pytest.raises(MappingError, match=r"topic /joint_states not in ros2_bag; topics: /ati/wrench, /robot/joints"):
        read_bag(ros2, TopicMapping())
    with pytest.raises(MappingError, match="joint names .* do not match"):
        read_bag(ros2, TopicMapping(joint_states="/robot/joints", wrench="/ati/wrench",
                                    joint_names=("a", "b", "c", "d", "e", "f")))
    with pytest.raises(MappingError, match=r"wrench = '/robot/joints' in ros2_bag carries sensor_msgs/msg/JointState"):
        read_bag(ros2, TopicMapping(joint_states="/robot/joints", wrench="/robot/joints"))
    with pytest.raises(MappingError, match="current_field = 'torque'.*its fields: .*effort"):
        read_bag(ros2, TopicMapping(joint_states="/robot/joints", wrench="/ati/wrench", current_field="torque"))
    with pytest.raises(MappingError, match="mapping: unknown keys"):
        TopicMapping.from_dict({"joint_state": "/x"})
    result = CliRunner().invoke(main, ["convert", str(ros2), "--name", "x", "--version", "0.1.0",
                                       "--out", str(tmp_path)])
    assert result.exit_code != 0 and "pass --mapping" in result.output


def test_an_empty_bag_says_so(tmp_path, bags):
    _, _, mapping_file = bags
    ts = get_typestore(Stores.ROS2_HUMBLE)
    empty = tmp_path / "empty_bag"
    with Writer2(empty, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        w.add_connection("/robot/joints", "sensor_msgs/msg/JointState", typestore=ts)
        w.add_connection("/ati/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
    with pytest.raises(MappingError, match="an empty bag"):
        read_bag(empty, TopicMapping.load(mapping_file))


def _write_vibrating(path: Path, ros1: bool, js_rate: float, ft_rate: float, seconds: float = 8.0,
                     duplicates: int = 0, topics: tuple[str, str] = ("/robot/joints", "/ati/wrench")) -> None:
    """Joint states at js_rate; F/T at ft_rate with fx = 3 sin(2π 2 t) + 5 sin(2π 120 t) N,
    fy a ramp, the rest constant; stamps with 50 µs of jitter; the first `duplicates` joint
    states written twice."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(7)
    js_t = np.sort(np.arange(0.001, seconds, 1 / js_rate) + rng.normal(0, 5e-5, int(np.ceil((seconds - 0.001) * js_rate))))
    ft_t = np.sort(np.arange(0.001, seconds, 1 / ft_rate) + rng.normal(0, 5e-5, int(np.ceil((seconds - 0.001) * ft_rate))))
    extra = {"seq": 0} if ros1 else {}
    with (Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3)) as w:
        cj = w.add_connection(topics[0], "sensor_msgs/msg/JointState", typestore=ts)
        cf = w.add_connection(topics[1], "geometry_msgs/msg/WrenchStamped", typestore=ts)
        for t, kind in sorted([(t, 0) for t in js_t] + [(t, 1) for t in ft_t]):
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="", **extra)
            if kind == 0:
                q = q_of(np.array([t]))[0]
                msg = T["sensor_msgs/msg/JointState"](header=hdr, name=NAMES, position=q, velocity=np.zeros(0),
                                                      effort=1000.0 * (q + 1))
                conn, name = cj, "sensor_msgs/msg/JointState"
            else:
                v3 = T["geometry_msgs/msg/Vector3"]
                fx = 3 * np.sin(2 * np.pi * 2 * t) + 5 * np.sin(2 * np.pi * 120 * t)
                msg = T["geometry_msgs/msg/WrenchStamped"](header=hdr, wrench=T["geometry_msgs/msg/Wrench"](
                    force=v3(x=fx, y=t, z=-1.0), torque=v3(x=0.1, y=0.2, z=0.3)))
                conn, name = cf, "geometry_msgs/msg/WrenchStamped"
            data = ts.serialize_ros1(msg, name) if ros1 else ts.serialize_cdr(msg, name)
            w.write(conn, int(t * 1e9) + 1_000_000, data)
            if kind == 0 and duplicates > 0:
                duplicates -= 1
                w.write(conn, int(t * 1e9) + 1_000_000, data)


def _amplitude(t: np.ndarray, y: np.ndarray, hz: float) -> float:
    a = np.column_stack([np.sin(2 * np.pi * hz * t), np.cos(2 * np.pi * hz * t), np.ones_like(t)])
    c = np.linalg.lstsq(a, y, rcond=None)[0]
    return float(np.hypot(c[0], c[1]))


def test_a_fast_ft_stream_is_low_passed_before_it_is_downsampled(tmp_path):
    """1 kHz F/T to 100 Hz: a 5 N vibration at 120 Hz (which point-wise sampling folds to
    20 Hz) is gone by ≥ 40 dB, a 2 Hz signal keeps its amplitude within 0.5 %, a ramp its
    timing (the filter's delay is compensated); the filter is recorded."""
    bag = tmp_path / "vibrating.bag"
    _write_vibrating(bag, ros1=True, js_rate=125.0, ft_rate=1000.0)
    mapping = TopicMapping(joint_states="/robot/joints", joint_names=tuple(NAMES), current_scale=0.001,
                           wrench="/ati/wrench", rate=100.0)
    data = read_bag(bag, mapping)
    (seg,) = data.segments
    inner = (seg.time > 0.5) & (seg.time < seg.time[-1] - 0.5)
    t, fx = seg.time[inner], seg.wrench[inner, 0]
    assert abs(_amplitude(t, fx, 2.0) - 3.0) < 0.005 * 3.0
    alias = _amplitude(t, fx, 20.0)                      # where 120 Hz lands at 100 Hz
    assert 20 * np.log10(5.0 / max(alias, 1e-12)) >= 40.0, alias
    np.testing.assert_allclose(seg.wrench[:, 1], seg.time, atol=2e-3)   # the ramp: no delay, edges too
    np.testing.assert_allclose(seg.position, q_of(seg.time), atol=2e-4)
    ft = data.streams["wrench"]
    assert abs(ft["native_hz"] - 1000.0) < 1.0 and ft["antialias"]["stopband_hz"] == 50.0
    assert ft["antialias"]["stopband_db"] >= 40.0 and "zero phase" in ft["antialias"]["filter"]
    assert data.streams["joint_states"]["method"].startswith("anti-aliasing")    # 125 Hz -> 100 Hz too
    # sampled point-wise, the vibration would fold in at its full 5 N
    pointwise = 3 * np.sin(2 * np.pi * 2 * t) + 5 * np.sin(2 * np.pi * 120 * t)
    assert _amplitude(t, pointwise, 20.0) > 4.9
    # the release records it per source, and says when the output is faster than a stream
    r = CliRunner().invoke(main, ["convert", str(bag), "--mapping", str(_mapping_file(tmp_path, rate=250.0)),
                                  "--name", "v", "--version", "0.1.0", "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    assert "joint_states comes at 125 Hz, below the output's 250 Hz" in r.output
    manifest = json.loads((tmp_path / "reg" / "v" / "0.1.0" / "manifest.json").read_text())
    streams = manifest["sources"][0]["streams"]
    assert streams["wrench"]["antialias"]["stopband_hz"] == 125.0 and "antialias" not in streams["joint_states"]


def _mapping_file(root: Path, **keys) -> Path:
    path = root / "vib.toml"
    path.write_text(MAPPING.replace("rate = 100.0", f"rate = {keys.get('rate', 100.0)}"))
    return path


def test_a_duplicated_message_is_counted_once_and_a_bag_directory_is_hashed_file_by_file(tmp_path):
    bag = tmp_path / "dups_bag"
    _write_vibrating(bag, ros1=False, js_rate=100.0, ft_rate=100.0, seconds=3.0, duplicates=30)
    r = CliRunner().invoke(main, ["convert", str(bag), "--mapping", str(_mapping_file(tmp_path)),
                                  "--name", "d", "--version", "0.1.0", "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "reg" / "d" / "0.1.0" / "manifest.json").read_text())
    assert manifest["dropped"] == {"joint_states: duplicated stamp": 30}
    (source,) = manifest["sources"]
    files = {str(f.relative_to(bag)) for f in bag.rglob("*") if f.is_file()}
    assert set(source["files_sha256"]) == files and "metadata.yaml" in files and len(files) >= 2
    from ftcollect.datasets.release import sha256_of
    assert all(source["files_sha256"][f] == sha256_of(bag / f) for f in files)


@pytest.mark.parametrize("line, said", [
    ('rate = "100"', "rate = '100': give the output clock's rate in Hz as a number (100.0), or \"native\""),
    ("rate = 0", "rate = 0.0: the output clock's rate in Hz, above 0"),
    ('joint_names = "shoulder_pan"', "joint_names = 'shoulder_pan' (a string) must be an array of strings"),
    ("tool_com = [0.0, 0.1]", "tool_com = [0.0, 0.1] (an array) must be an array of 3 numbers"),
    ("current_scale = 0", "current_scale = 0.0: the factor to SI units"),
    ('current_field = "efort"', "current_field = 'efort': /robot/joints (sensor_msgs/msg/JointState) has no such "
                                "field; its fields: effort, header, name, position, velocity"),
    ('wrench = "/robot/joints"', "wrench = '/robot/joints' in ros2_bag carries sensor_msgs/msg/JointState, not "
                                 "geometry_msgs/msg/WrenchStamped"),
    ('current_topic = "/ati/wrench"', "current_field = 'effort': /ati/wrench (geometry_msgs/msg/WrenchStamped) has "
                                      "no such field; its fields: header, wrench"),
])
def test_a_bad_mapping_value_is_one_line_naming_the_key_and_what_it_needs(bags, tmp_path, line, said):
    ros2, _, mapping_file = bags
    key = line.split(" = ")[0]
    kept = [x for x in mapping_file.read_text().splitlines() if not x.startswith(key + " ")]
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join(kept + [line]) + "\n")
    r = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(bad), "--name", "x", "--version", "0.1.0",
                                  "--out", str(tmp_path / "reg")])
    assert r.exit_code == 1, r.output
    assert said in r.output and "Traceback" not in r.output, r.output


def test_without_joint_names_the_order_is_taken_only_where_it_is_known(bags, tmp_path):
    """The bag publishes elbow, shoulder_pan, ... (not a robot ftcollect knows): without
    joint_names its order cannot be trusted (q1 would be the elbow) and is refused; with
    joint_order = "as-published" it is taken as it comes, and recorded."""
    ros2, _, mapping_file = bags
    text = "\n".join(x for x in mapping_file.read_text().splitlines() if not x.startswith("joint_names"))
    blind = tmp_path / "blind.toml"
    blind.write_text(text + "\n")
    r = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(blind), "--name", "x", "--version", "0.1.0",
                                  "--out", str(tmp_path / "reg")])
    assert r.exit_code == 1 and "names its joints elbow, shoulder_pan" in r.output and "joint_names" in r.output
    assert "Traceback" not in r.output
    published = tmp_path / "published.toml"
    published.write_text(text + '\njoint_order = "as-published"\n')
    r = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(published), "--name", "x", "--version",
                                  "0.1.0", "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "reg" / "x" / "0.1.0" / "manifest.json").read_text())
    assert {tuple(s["joint_names"]) for s in manifest["sources"]} == {tuple(NAMES[k] for k in ORDER)}
    data = read_bag(ros2, TopicMapping.load(published))
    np.testing.assert_allclose(data.segments[0].position, q_of(data.segments[0].time)[:, ORDER], atol=2e-4)
    with pytest.raises(MappingError, match="joint_order = 'sorted'"):
        TopicMapping.from_dict({"joint_order": "sorted"})


def test_a_bag_of_a_known_robot_needs_no_joint_names(tmp_path):
    """Names that are the mapped robot's own are put in its order, whatever order they come in."""
    from ftcollect.datasets.bags import robot_joint_names
    own = robot_joint_names("vs060")
    assert len(own) == 6 and robot_joint_names("no-such-robot") == ()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    path = tmp_path / "vs060_bag"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        cf = w.add_connection("/ft", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        for k in range(300):
            t = 0.01 * k + 0.001
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=int(t * 1e9)),
                                           frame_id="")
            q = q_of(np.array([t]))[0]
            w.write(cj, int(t * 1e9), ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
                header=hdr, name=[own[j] for j in ORDER], position=q[ORDER], velocity=np.zeros(0),
                effort=q[ORDER]), "sensor_msgs/msg/JointState"))
            v3 = T["geometry_msgs/msg/Vector3"]
            w.write(cf, int(t * 1e9), ts.serialize_cdr(T["geometry_msgs/msg/WrenchStamped"](
                header=hdr, wrench=T["geometry_msgs/msg/Wrench"](force=v3(x=1.0, y=0.0, z=0.0),
                                                                 torque=v3(x=0.0, y=0.0, z=0.0))),
                "geometry_msgs/msg/WrenchStamped"))
    data = read_bag(path, TopicMapping(wrench="/ft", robot="vs060", ik_class=1))
    assert data.joint_names == own
    np.testing.assert_allclose(data.segments[0].position, q_of(data.segments[0].time), atol=2e-4)


def test_the_manifest_and_card_say_what_was_done_to_a_bags_wrench(bags, tmp_path):
    """A bag's F/T is kept as recorded unless the mapping says what to take off: with
    still = [t0, t1] the mean there is the bias (taken off every frame, recorded), and
    --no-tare keeps it; the card says which, per config."""
    ros2, _, mapping_file = bags

    def convert(mapping: str, name: str, *extra: str) -> tuple[dict, str, pd.DataFrame]:
        path = tmp_path / f"{name}.toml"
        path.write_text(mapping_file.read_text() + mapping)
        r = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(path), "--name", name,
                                      "--version", "0.1.0", "--out", str(tmp_path / "reg"), *extra])
        assert r.exit_code == 0, r.output
        root = tmp_path / "reg" / name / "0.1.0"
        frames = pd.concat(pd.read_parquet(p) for p in sorted(root.glob("data/fsds_ik4/*.parquet")))
        return json.loads((root / "manifest.json").read_text()), (root / "README.md").read_text(), frames

    manifest, card, raw = convert("", "asis")
    assert all(s["wrench"] == {"tool_weight": None, "bias": None} for s in manifest["sources"])
    assert "| fsds_ik4 | motor current (A) | not removed | not removed |" in card
    assert "weight removed" not in card
    # fx = t (the header stamp, s): over [1, 2] s from the first message its mean is ~1.5 N
    manifest, card, tared = convert("still = [1.0, 2.0]\n", "tared")
    bias = manifest["sources"][0]["wrench"]["bias"]
    assert bias["still_s"] == [1.0, 2.0] and abs(bias["value"][0] - 1.5) < 0.02 and abs(bias["value"][3] - 0.1) < 1e-6
    assert {tuple(s["wrench"]["bias"]["value"]) for s in manifest["sources"]} == {tuple(bias["value"])}  # one per bag
    np.testing.assert_allclose(tared.fx.to_numpy(), raw.fx.to_numpy() - bias["value"][0], atol=1e-9)
    assert "| removed: mean over the still interval [1.0, 2.0] s | not removed |" in card
    manifest, card, _ = convert("still = [1.0, 2.0]\n", "kept", "--no-tare")
    assert manifest["sources"][0]["wrench"]["bias"] is None and "| not removed | not removed |" in card
    # a still interval outside the bag, and a tool weight without kinematics, are refused
    for extra, said in (("still = [30.0, 31.0]\n", "still = [30, 31] s holds 0 output frames"),
                        ("tool_mass = 0.5\n", "tool_mass = 0.5 kg, but the mapping names no robot")):
        path = tmp_path / "bad.toml"
        path.write_text(mapping_file.read_text() + extra)
        r = CliRunner().invoke(main, ["convert", str(ros2), "--mapping", str(path), "--name", "bad",
                                      "--version", "0.1.0", "--out", str(tmp_path / "reg")])
        assert r.exit_code == 1 and said in r.output and "Traceback" not in r.output, r.output


def test_rate_native_keeps_the_joint_states_own_clock_and_says_so(tmp_path):
    """A ROS 1 bag of 125 Hz joint states and 1 kHz F/T: rate = "native" makes its frames
    the joint-state stamps (q exactly as published), the F/T low-passed to 125 Hz and
    interpolated onto them; the manifest and a model trained on it record the clock."""
    bag = tmp_path / "ur_like.bag"
    _write_vibrating(bag, ros1=True, js_rate=125.0, ft_rate=1000.0, seconds=12.0)
    mapping = TopicMapping(joint_states="/robot/joints", joint_names=tuple(NAMES), current_scale=0.001,
                           wrench="/ati/wrench", rate="native", ik_class=4)
    data = read_bag(bag, mapping)
    (seg,) = data.segments
    assert abs(data.period - 1 / 125) < 1e-5
    assert abs(np.median(np.diff(seg.time)) - 0.008) < 1e-5 and np.std(np.diff(seg.time)) > 1e-5   # the jitter kept
    np.testing.assert_allclose(seg.position, q_of(seg.time), atol=1e-9)                  # as published
    assert data.streams["joint_states"]["method"].startswith("as recorded")
    assert data.streams["wrench"]["antialias"]["stopband_hz"] == pytest.approx(62.5, rel=1e-3)
    inner = (seg.time > 0.5) & (seg.time < seg.time[-1] - 0.5)
    # 120 Hz at 125 Hz lands at 5 Hz: filtered out; the 2 Hz signal kept
    assert _amplitude(seg.time[inner], seg.wrench[inner, 0], 5.0) < 0.05
    assert abs(_amplitude(seg.time[inner], seg.wrench[inner, 0], 2.0) - 3.0) < 0.015
    with pytest.raises(MappingError, match="rate = 'fast': give the output clock's rate in Hz as a number"):
        TopicMapping(rate="fast")
    path = tmp_path / "native.toml"
    path.write_text(MAPPING.replace("rate = 100.0", 'rate = "native"'))
    bags = []
    for k in range(3):                           # three bags: train, validation and test splits
        bags.append(tmp_path / f"ur_like{k}.bag")
        _write_vibrating(bags[-1], ros1=True, js_rate=125.0, ft_rate=1000.0, seconds=12.0)
    r = CliRunner().invoke(main, ["convert", *map(str, bags), "--mapping", str(path), "--name", "n",
                                  "--version", "0.1.0", "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    release = tmp_path / "reg" / "n" / "0.1.0"
    assert json.loads((release / "manifest.json").read_text())["converter"]["resampling"]["rate"] == "native"
    r = CliRunner().invoke(main, ["train", "--data", str(release), "--configs", "fsds_ik4", "--model", "mlp",
                                  "--hidden", "16", "--epochs", "1", "--device", "cpu", "--out", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    signals = json.loads((tmp_path / "m" / "checkpoint.json").read_text())["signals"]
    assert signals["clock"] == "native: the joint states' own stamps" and abs(signals["period"] - 0.008) < 1e-5


def test_bags_of_two_labs_with_their_own_mappings_make_one_release_and_directories_are_searched(tmp_path):
    """Lab A: ROS 2 (sqlite3) bags, /robot/joint_states at 250 Hz, /ati/ft_data at 500 Hz,
    kept two directories deep; lab B: ROS 1 bags, /joint_states 125 Hz, /netft_data 1 kHz.
    One convert with a mapping per input; a stray .db3 and other files are listed as left out."""
    a, b = tmp_path / "lab_a", tmp_path / "lab_b"
    for k in range(3):
        _write_vibrating(a / "day1" / f"run{k}", ros1=False, js_rate=250.0, ft_rate=500.0, seconds=4.0,
                         topics=("/robot/joint_states", "/ati/ft_data"))
    b.mkdir()
    for k in range(3):
        _write_vibrating(b / f"take{k}.bag", ros1=True, js_rate=125.0, ft_rate=1000.0, seconds=4.0,
                         topics=("/joint_states", "/netft_data"))
    (a / "day1" / "notes.txt").write_text("calibrated")
    (a / "orphan.db3").write_bytes(b"")
    common = f'joint_names = {json.dumps(NAMES)}\ncurrent_scale = 0.001\nrate = 100.0\nik_class = 4\n'
    (tmp_path / "a.toml").write_text(common + 'joint_states = "/robot/joint_states"\nwrench = "/ati/ft_data"\n')
    (tmp_path / "b.toml").write_text(common + 'joint_states = "/joint_states"\nwrench = "/netft_data"\n')
    r = CliRunner().invoke(main, ["convert", str(a), str(b), "--mapping", str(tmp_path / "a.toml"),
                                  "--mapping", str(tmp_path / "b.toml"), "--name", "two", "--version", "0.1.0",
                                  "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    assert "orphan.db3: a rosbag2 storage file without the bag's metadata.yaml" in r.output
    assert "1 other file(s) under" in r.output and "1 .txt" in r.output
    manifest = json.loads((tmp_path / "reg" / "two" / "0.1.0" / "manifest.json").read_text())
    by_file = {s["file"]: s for s in manifest["sources"]}
    assert set(by_file) == {"run0", "run1", "run2", "take0.bag", "take1.bag", "take2.bag"}
    assert {by_file[f"run{k}"]["mapping"] for k in range(3)} == {0} and {by_file["take0.bag"]["mapping"]} == {1}
    assert [m["wrench"] for m in manifest["converter"]["mappings"]] == ["/ati/ft_data", "/netft_data"]
    assert by_file["run0"]["streams"]["wrench"]["native_hz"] == pytest.approx(500.0, rel=1e-2)
    assert by_file["take0.bag"]["streams"]["wrench"]["native_hz"] == pytest.approx(1000.0, rel=1e-2)
    assert any("left out:" in w for w in manifest["warnings"])
    frames = pd.concat(pd.read_parquet(p) for p in (tmp_path / "reg" / "two" / "0.1.0").glob("data/*/*.parquet"))
    start = {s["episode"]: s["segment"][0] for s in manifest["sources"]}
    for episode, ep in frames.groupby("episode"):          # each lab's signals, on its own clock
        t = ep.time.to_numpy() + start[episode]
        np.testing.assert_allclose(ep[[f"q{j}" for j in range(1, 7)]].to_numpy(), q_of(t), atol=2e-4)
        np.testing.assert_allclose(ep.fy.to_numpy(), t, atol=2e-3)
    # three mappings for two inputs: refused, saying how to pair them
    r = CliRunner().invoke(main, ["convert", str(a), str(b), *(x for m in ("a", "b", "a") for x in
                                  ("--mapping", str(tmp_path / f"{m}.toml"))), "--name", "x", "--version", "0.1.0",
                                  "--out", str(tmp_path / "reg")])
    assert r.exit_code == 2 and "3 --mapping for 2 inputs" in r.output


def _write_changing(path: Path) -> None:
    """A ROS 2 bag whose joint-state layout changes: some messages reorder the names, some
    carry velocities, some another frame id; the F/T's frame id changes halfway."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/robot/joints", "sensor_msgs/msg/JointState", typestore=ts)
        cf = w.add_connection("/ati/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        for k in range(600):
            t = 0.005 * k + 0.001
            stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
            q = q_of(np.array([t]))[0]
            order = ORDER if k % 7 != 3 else list(range(6))
            msg = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="base" if k % 11 != 5 else "other"),
                name=[NAMES[j] for j in order], position=q[order],
                velocity=np.full(6, 0.5) if k % 13 == 6 else np.zeros(0), effort=1000.0 * (q[order] + 1))
            w.write(cj, int(t * 1e9), ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            v3 = T["geometry_msgs/msg/Vector3"]
            ft = T["geometry_msgs/msg/WrenchStamped"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="ati" if k < 300 else "sensor"),
                wrench=T["geometry_msgs/msg/Wrench"](force=v3(x=t, y=2 * t, z=-t), torque=v3(x=0.1, y=0.2, z=0.3)))
            w.write(cf, int(t * 1e9), ts.serialize_cdr(ft, "geometry_msgs/msg/WrenchStamped"))


def test_the_fast_decoder_gives_rosbags_values_bit_for_bit_and_falls_back_where_the_layout_changes(bags, tmp_path):
    from rosbags.highlevel import AnyReader
    from ftcollect.datasets.fastdecode import decode
    from ftcollect.schemas import typestore

    ros2, ros1, mapping_file = bags
    sqlite = tmp_path / "sqlite_bag"
    _write_vibrating(sqlite, ros1=False, js_rate=250.0, ft_rate=500.0, seconds=3.0)
    changing = tmp_path / "changing_bag"
    _write_changing(changing)
    mapping = TopicMapping.load(mapping_file)
    for bag in (ros2, ros1, sqlite, changing):
        for stamps in ("header", "log"):
            m = TopicMapping(**{**mapping.__dict__, "stamps": stamps})
            fast, slow = read_bag(bag, m), read_bag(bag, m, fast=False)
            assert fast.dropped == slow.dropped and fast.repaired == slow.repaired and len(fast.segments)
            assert fast.joint_names == slow.joint_names
            for a, b in zip(fast.segments, slow.segments, strict=True):
                for field in ("time", "position", "current", "wrench"):
                    assert np.array_equal(getattr(a, field), getattr(b, field)), (bag.name, stamps, field)
    # the clean bags decode entirely on the fast path; the changing one falls back where it changes
    for bag, fallbacks in ((ros2, (0, 0)), (ros1, (0, 0)), (changing, None)):
        with AnyReader([bag], default_typestore=typestore()) as reader:
            for conn in reader.connections:
                raws = [raw for _, _, raw in reader.messages(connections=[conn])]
                fixed = decode(raws, conn.msgtype, not reader.is2, reader.deserialize(raws[0], conn.msgtype))
                assert fixed is not None
                if fallbacks is not None:
                    assert len(fixed.fallback) == 0 and len(fixed.rows) == len(raws)
                elif conn.msgtype.endswith("JointState"):
                    changed = [k for k in range(600) if k % 7 == 3 or k % 11 == 5 or k % 13 == 6]
                    assert fixed.fallback.tolist() == changed
                else:
                    assert len(fixed.fallback) == 300                      # the second frame id


def _ur5_urdf() -> Path:
    from importlib.metadata import PackageNotFoundError, files
    try:
        found = [f for f in files("example-robot-data") or [] if str(f).endswith("ur_description/urdf/ur5_robot.urdf")]
    except PackageNotFoundError:
        pytest.skip("example-robot-data (the dev extra) is not installed: it ships the UR5's URDF")
    return Path(str(found[0].locate()))


def test_another_arms_urdf_takes_the_tools_weight_off_and_places_the_sensor(tmp_path):
    """A UR5 from its URDF (example-robot-data): joints published as joint_a1..a6 out of
    order, F/T = bias + the weight of a 1.2 kg tool (computed here from the URDF's forward
    kinematics) + a known push. With urdf, ft_frame, the tool and a still interval, the
    release holds the push alone."""
    import pinocchio as pin

    urdf = _ur5_urdf()
    model = pin.buildModelFromUrdf(str(urdf))
    data, tool0 = model.createData(), model.getFrameId("tool0")
    mass, com = 1.2, np.array([0.01, -0.02, 0.05])
    bias = np.array([0.8, -1.1, 2.3, 0.05, -0.04, 0.02])
    q0 = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.2])
    bag_names = [f"joint_a{k}" for k in range(1, 7)]

    def q_at(t: float) -> np.ndarray:
        ramp = np.clip((t - 1.2) / 1.0, 0.0, 1.0)
        return q0 + ramp * 0.4 * np.sin(0.6 * t + np.arange(6))

    def push(t: float) -> np.ndarray:
        return np.array([2.0 * np.sin(0.7 * t), 0.0, 1.0, 0.0, 0.1 * np.cos(0.3 * t), 0.0]) * (t > 2.5)

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    path = tmp_path / "ur5_bag"
    order = [3, 0, 5, 1, 4, 2]
    with Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        cf = w.add_connection("/ft", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        events = [(k / 125, 0) for k in range(1, 125 * 8)] + [(k / 500, 1) for k in range(1, 500 * 8)]
        for t, kind in sorted(events):
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="")
            q = q_at(t)
            if kind == 0:
                msg = T["sensor_msgs/msg/JointState"](header=hdr, name=[bag_names[j] for j in order],
                                                      position=q[order], velocity=np.zeros(0), effort=q[order])
                w.write(cj, int(t * 1e9), ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            else:
                pin.framesForwardKinematics(model, data, q)
                g = data.oMf[tool0].rotation.T @ np.array([0.0, 0.0, -9.81])
                weight = np.concatenate([mass * g, np.cross(com, mass * g)])
                f = bias + weight + push(t)
                v3 = T["geometry_msgs/msg/Vector3"]
                msg = T["geometry_msgs/msg/WrenchStamped"](header=hdr, wrench=T["geometry_msgs/msg/Wrench"](
                    force=v3(x=f[0], y=f[1], z=f[2]), torque=v3(x=f[3], y=f[4], z=f[5])))
                w.write(cf, int(t * 1e9), ts.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))
    (tmp_path / "ur5.urdf").write_text(urdf.read_text())           # beside the mapping: a relative path
    mapping = tmp_path / "ur5.toml"
    mapping.write_text(f'joint_states = "/joint_states"\njoint_names = {json.dumps(bag_names)}\nwrench = "/ft"\n'
                       'urdf = "ur5.urdf"\nft_frame = "tool0"\ntool_mass = 1.2\ntool_com = [0.01, -0.02, 0.05]\n'
                       'still = [0.2, 1.0]\nrate = 100.0\nik_class = 1\nrecipe = "fsds"\n')
    r = CliRunner().invoke(main, ["convert", str(path), "--mapping", str(mapping), "--name", "ur5", "--version",
                                  "0.1.0", "--out", str(tmp_path / "reg")])
    assert r.exit_code == 0, r.output
    release = tmp_path / "reg" / "ur5" / "0.1.0"
    frames = pd.concat(pd.read_parquet(p) for p in sorted(release.glob("data/fsds_ik1/*.parquet")))
    manifest = json.loads((release / "manifest.json").read_text())
    (source,) = manifest["sources"]
    t = frames.time.to_numpy() + source["segment"][0]
    want = np.array([push(x) for x in t])
    wrench = frames[list(WRENCH_COLUMNS)].to_numpy()
    inner = (t > 0.5) & (t < t[-1] - 0.5) & (np.abs(t - 2.5) > 0.1)      # the push's step is low-passed
    # within 10 mN of the 11.8 N weight taken off (the joint states, at 125 Hz, are interpolated
    # onto the 100 Hz frames; the F/T, at 500 Hz, low-passed to them)
    np.testing.assert_allclose(wrench[inner], want[inner], atol=1e-2)
    assert np.abs(np.array(source["wrench"]["bias"]["value"])).max() > 0.5       # there was one to take off
    np.testing.assert_allclose(source["wrench"]["bias"]["value"], bias, atol=1e-6)
    assert source["wrench"]["tool_weight"]["mass_kg"] == 1.2 and "ur5.urdf" in source["wrench"]["tool_weight"]["through"]
    # joint a1 is the URDF's shoulder_pan and so on, by position (the ramp's kink, low-passed: 0.2 mrad)
    np.testing.assert_allclose(frames[[f"q{j}" for j in range(1, 7)]].to_numpy(), np.array([q_at(x) for x in t]),
                               atol=5e-4)
    assert (release / "plots" / "tool_positions.png").stat().st_size > 5_000
    card = (release / "README.md").read_text()
    assert "| removed: mean over the still interval [0.2, 1.0] s | removed (1.2 kg) |" in card
    # the kinematics the plots placed the sensor with are the UR5's: tool0 where the URDF puts it
    from ftcollect.datasets.bags import TopicMapping, arm
    ur5 = arm(TopicMapping.load(mapping))
    pin.framesForwardKinematics(model, data, q0)
    np.testing.assert_allclose(ur5.forward_batch(q0[None])[1][0], data.oMf[tool0].translation, atol=1e-12)
    # bad URDF settings are one line each
    for extra, said in (('urdf = "nowhere.urdf"\nft_frame = "tool0"\n', "no such file"),
                        ('urdf = "ur5.urdf"\nft_frame = "flange"\n', "ft_frame = 'flange' is not a frame of ur5.urdf"),
                        ('urdf = "ur5.urdf"\n', "needs ft_frame")):
        bad = tmp_path / "bad.toml"
        bad.write_text(f'joint_states = "/joint_states"\njoint_names = {json.dumps(bag_names)}\nwrench = "/ft"\n'
                       + extra + "tool_mass = 1.0\n")
        r = CliRunner().invoke(main, ["convert", str(path), "--mapping", str(bad), "--name", "b", "--version",
                                      "0.1.0", "--out", str(tmp_path / "reg")])
        assert r.exit_code == 1 and said in r.output and "Traceback" not in r.output, r.output
