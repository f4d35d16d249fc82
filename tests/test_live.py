"""--live: a client speaking the Foxglove WebSocket protocol on loopback subscribes to every
channel while a recipe records, and decodes what it receives; the log is the same bytes
with the live view as without; the TF tree puts the sensor where the kinematics do."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import websockets
from click.testing import CliRunner

from ftcollect.cli import main
from ftcollect.collect.csds import CsdsConfig, collect_csds
from ftcollect.collect.fsds import FsdsConfig, collect_fsds
from ftcollect.errors import LiveError
from ftcollect.live.server import LiveServer, parse_address
from ftcollect.logfile import read_log, tap
from ftcollect.robots import RobotModel, SceneConfig
from ftcollect.schemas import typestore
from ftcollect.sim.backend import sim_backend
from scipy.spatial.transform import Rotation

SUBPROTOCOL = "foxglove.sdk.v1"


class Client:
    """A Foxglove WebSocket client in a thread: subscribes to every channel advertised and
    keeps each message (topic -> [(schema name, payload)]); fetches assets."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.requests: dict[int, str] = {}
        self.channels: dict[int, dict] = {}
        self.messages: dict[str, list[tuple[str, bytes]]] = {}
        self.fetched: dict[str, tuple[int, bytes]] = {}
        self.info: dict = {}
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()
        assert self.ready.wait(10), "the client did not connect"

    async def _run(self) -> None:
        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                                      max_size=None) as ws:
            self.ws, self.loop = ws, asyncio.get_running_loop()
            subscribed: dict[int, int] = {}        # subscription id -> channel id
            next_id = 1
            while not self.stop.is_set():
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(raw, str):
                    msg = json.loads(raw)
                    if msg["op"] == "serverInfo":
                        self.info = msg
                    elif msg["op"] == "advertise":
                        subs = []
                        for c in msg["channels"]:
                            self.channels[c["id"]] = c
                            subscribed[next_id] = c["id"]
                            subs.append({"id": next_id, "channelId": c["id"]})
                            next_id += 1
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        await asyncio.sleep(0.2)
                        self.ready.set()
                    continue
                if raw[0] == 1:                       # message data: u32 subscription, u64 time, payload
                    sub, _ = struct.unpack_from("<IQ", raw, 1)
                    c = self.channels[subscribed[sub]]
                    self.messages.setdefault(c["topic"], []).append((c["schemaName"], raw[13:]))
                elif raw[0] == 4:                     # fetch asset response
                    request, status, n = struct.unpack_from("<IBI", raw, 1)
                    self.fetched[self.requests[request]] = (status, raw[10 + n:])

    def fetch(self, uri: str) -> tuple[int, bytes]:
        """fetchAsset: (status, data)."""
        k = len(self.requests) + 1
        self.requests[k] = uri
        asyncio.run_coroutine_threadsafe(
            self.ws.send(json.dumps({"op": "fetchAsset", "uri": uri, "requestId": k})), self.loop).result(5)
        for _ in range(100):
            if uri in self.fetched:
                return self.fetched[uri]
            threading.Event().wait(0.05)
        raise AssertionError(f"no answer to fetchAsset {uri}")

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)


def _decode(schema: str, payload: bytes):
    return typestore().deserialize_cdr(payload, schema)


def _live_run(tmp: Path, run, assets: tuple[str, ...] = ()) -> tuple[Client, LiveServer, Path]:
    with LiveServer("127.0.0.1", 0) as server:
        client = Client(server.port)
        viewer = server.tap()
        tap.install(viewer)
        try:
            run(tmp)
        finally:
            tap.install(None)
        import time
        time.sleep(0.5)                  # what is on its way arrives
        for uri in assets:
            client.fetch(uri)
        client.close()
    return client, server, tmp


def test_a_foxglove_client_receives_every_channel_decoded_while_fsds_records(tmp_path):
    config = FsdsConfig(ik_class=1, frames=600, episode_frames=300, seed=4)
    client, server, out = _live_run(tmp_path / "live", lambda d: collect_fsds(config, d, sim_backend, workers=1),
                                    assets=("package://ftcollect/vs060.urdf", "package://ftcollect/nothing.stl"))
    assert client.info["capabilities"] == ["assets"] or "assets" in client.info["capabilities"]
    got = client.messages
    for topic in ("/joint_states", "/ft_sensor/wrench", "/ft_sensor/external", "/sim/external_wrench",
                  "/joint_command", "/events", "/episode", "/tf", "/robot_description", "/markers"):
        assert got.get(topic), f"nothing on {topic}"
        for schema, payload in got[topic]:
            _decode(schema, payload)                 # every message decodes with its advertised schema
    assert {c["encoding"] for c in client.channels.values()} == {"cdr"}
    assert {c["schemaEncoding"] for c in client.channels.values()} == {"ros2msg"}
    # at most ~30 frames a second of wall clock: far fewer than the log's 600
    assert 2 <= len(got["/joint_states"]) < 600 and server.sent == len(got["/joint_states"])
    events = [json.loads(_decode(s, p).data)["event"] for s, p in got["/events"]]
    assert "fsds_start" in events and "fsds_end" in events
    episode = json.loads(_decode(*got["/episode"][0]).data)
    assert episode["recipe"] == "fsds" and episode["ik_class"] == 1
    # the robot as URDF, on its topic and as an asset; an unknown asset is refused
    urdf = ET.fromstring(_decode(*got["/robot_description"][-1]).data)
    links = {link.get("name") for link in urdf.iter("link")}
    assert {"base", "link1", "link6", "ft_sensor", "tool", "ft_frame"} <= links
    assert urdf.find("link[@name='link2']/visual/geometry/box") is not None
    status, data = client.fetched["package://ftcollect/vs060.urdf"]
    assert status == 0 and ET.fromstring(data).get("name") == "vs060"
    assert client.fetched["package://ftcollect/nothing.stl"][0] == 1

    # the TF tree composed from the base puts the F/T frame where Pinocchio's kinematics do,
    # at the q of the joint states of the same stamp
    model = RobotModel.load(SceneConfig(tool="sphere50"))
    # (each frame sends its joint states and its TF; stamps restart with each episode, so pair
    # them in order, each pair of one stamp)
    states = [_decode(s, p) for s, p in got["/joint_states"]]
    tfs = [_decode(s, p) for s, p in got["/tf"]]
    assert len(states) == len(tfs)
    checked = 0
    for js, msg in zip(states, tfs):
        assert js.header.stamp == msg.transforms[0].header.stamp
        parent = {t.child_frame_id: t for t in msg.transforms}
        frame, R, p = "ft_frame", np.eye(3), np.zeros(3)
        while frame in parent:
            t = parent[frame].transform
            Rt = Rotation.from_quat([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]).as_matrix()
            p = Rt @ p + np.array([t.translation.x, t.translation.y, t.translation.z])
            R = Rt @ R
            frame = parent[frame].header.frame_id
        assert frame == "world"
        R_ref, p_ref = model.frame_pose(js.position, "ft_frame")
        np.testing.assert_allclose(p, p_ref, atol=1e-9)
        np.testing.assert_allclose(R, R_ref, atol=1e-9)
        checked += 1
    assert checked >= 2
    # the wrench with the tool's weight off is the raw reading less the weight at that q
    raw = [_decode(s, p) for s, p in got["/ft_sensor/wrench"]]
    external = [_decode(s, p) for s, p in got["/ft_sensor/external"]]
    assert len(raw) == len(external) == len(states)
    for js, r, m in list(zip(states, raw, external))[:5]:
        assert r.header.stamp == m.header.stamp == js.header.stamp
        w = r.wrench
        q = js.position
        expected = np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]) \
            - model.tool.gravity_wrench(model.sensor_rotation(q))
        f = m.wrench
        np.testing.assert_allclose([f.force.x, f.force.y, f.force.z, f.torque.x, f.torque.y, f.torque.z], expected,
                                   atol=1e-6)


def test_the_log_is_the_same_bytes_with_the_live_view_and_without(tmp_path):
    config = FsdsConfig(ik_class=1, frames=400, episode_frames=400, seed=5)
    collect_fsds(config, tmp_path / "plain", sim_backend, workers=1)
    _live_run(tmp_path / "live", lambda d: collect_fsds(config, d, sim_backend, workers=1))
    plain, live = sorted((tmp_path / "plain").glob("*.mcap")), sorted((tmp_path / "live").glob("*.mcap"))
    assert [p.name for p in plain] == [p.name for p in live] and plain
    for a, b in zip(plain, live):
        assert a.read_bytes() == b.read_bytes()


def test_workers_stream_through_the_tap_and_the_reference_is_sent(tmp_path):
    config = CsdsConfig(ik_class=1, frames=800, episode_frames=400, seed=6, hold_s=1.0)
    client, server, out = _live_run(tmp_path / "csds", lambda d: collect_csds(config, d, sim_backend, workers=2))
    assert client.messages.get("/reference/wrench"), "no reference"
    ref = [_decode(s, p) for s, p in client.messages["/reference/wrench"]]
    assert any(abs(m.wrench.force.z) > 1.0 for m in ref)          # the pressing force
    assert len(list(out.glob("*.mcap"))) == 2
    for log in out.glob("*.mcap"):
        assert read_log(log).topics["/joint_states"].values.shape[0] == 400


def test_the_cli_serves_and_refuses_a_busy_port(tmp_path):
    with LiveServer("127.0.0.1", 0) as busy:
        with pytest.raises(LiveError, match="cannot serve there"):
            LiveServer("127.0.0.1", busy.port)
        result = CliRunner().invoke(main, ["fsds", "--ik-class", "1", "--frames", "200", "--episode", "2s",
                                           "--out", str(tmp_path / "logs"), "--live", f"127.0.0.1:{busy.port}"])
        assert result.exit_code != 0 and "cannot serve there" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(main, ["fsds", "--ik-class", "1", "--frames", "200", "--episode", "2s",
                                       "--out", str(tmp_path / "logs2"), "--live", "127.0.0.1:0"])
    assert result.exit_code == 0, result.output
    assert "live on ws://127.0.0.1:" in result.output and "live view sent" in result.output
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000) and parse_address(":8766") == ("127.0.0.1", 8766)
    with pytest.raises(LiveError, match="not a number"):
        parse_address("host:port")


def test_serve_sim_shows_the_simulated_sensor_live(tmp_path):
    import socket
    import subprocess
    import sys
    import time

    with socket.socket() as s:                  # a free port for the command's server
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "ftcollect", "serve-sim", "--protocol", "netft", "--port", "0",
                             "--netft-http-port", "0", "--seconds", "6", "--live", f"127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        while "live, to the Foxglove app" not in line:
            line = proc.stdout.readline()
            assert line, "serve-sim ended before it served"
        client = Client(port)
        time.sleep(1.5)
        client.close()
    finally:
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, out
    got = client.messages
    for topic in ("/joint_states", "/ft_sensor/wrench", "/sim/external_wrench", "/tf", "/robot_description",
                  "/episode"):
        assert got.get(topic), f"nothing on {topic}"
    assert 10 <= len(got["/joint_states"]) <= 80              # ~30 a second for 1.5 s
    stamps = [_decode(s, p).header.stamp for s, p in got["/ft_sensor/wrench"]]
    assert stamps[-1].sec + stamps[-1].nanosec * 1e-9 > stamps[0].sec + stamps[0].nanosec * 1e-9   # it runs


def test_the_layout_shows_only_channels_the_server_has_and_fields_their_messages_have():
    import dataclasses
    import re

    from ftcollect.live.server import TOPICS

    layout = json.loads((Path(__file__).parents[1] / "layouts" / "ftcollect.json").read_text())
    assert {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"} <= set(layout)

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])
    assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
    store = typestore()
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in layout["configById"].values() if "topicPath" in c]
    paths += [c["topic"] for c in layout["configById"]["3D!arm"]["layers"].values() if c.get("topic")]
    assert len(paths) > 20
    for path in paths:
        topic = max((t for t in TOPICS if path == t or path.startswith(t + ".")), key=len, default=None)
        assert topic is not None, f"{path}: no such channel"
        kind = store.types[TOPICS[topic]]
        for part in path[len(topic) + 1:].split(".") if path != topic else []:
            name = re.sub(r"\[\d+\]$", "", part)
            fields = {f.name: f for f in dataclasses.fields(kind)}
            assert name in fields, f"{path}: {kind.__name__} has no {name}"
            hint = str(fields[name].type)
            nested = re.search(r"([a-z0-9_]+__msg__[A-Za-z0-9]+)", hint)
            if nested:
                kind = store.types[nested.group(1).replace("__", "/")]
    for topic in layout["configById"]["3D!arm"]["topics"]:
        assert topic in TOPICS


def test_an_experiments_loop_estimate_goes_to_the_viewer_with_its_frame(tmp_path):
    import queue as queue_

    from ftcollect.collect.tick_loop import TickLoop
    from ftcollect.estimators.wrench_source import EstimatorWrenchSource, ZeroEstimator
    from ftcollect.experiments.trace import Trace
    from ftcollect.logfile import LogWriter
    from ftcollect.sim import SimRobot

    class Ramp(ZeroEstimator):
        steps = 0

        def step(self, q, current):
            Ramp.steps += 1
            return np.full(6, float(Ramp.steps))

    sink: queue_.Queue = queue_.Queue()
    tap.install(tap.Tap(sink, interval=0.0))           # every frame passed on
    try:
        model = RobotModel.load(SceneConfig(tool="sphere50"))
        with SimRobot(model, seed=0, realism="ideal") as robot:
            source = EstimatorWrenchSource(Ramp(), robot)
            trace = Trace(robot, {"ramp": source}, np.zeros(6), online=("ramp",))
            with LogWriter(tmp_path / "x.mcap", {"recipe": "test"}, model.joint_names, with_truth=True) as log:
                loop = TickLoop(robot, None, log)
                loop.observers.append(trace)
                q = robot.read_state().position
                loop.run([(q, None)] * 4)
    finally:
        tap.install(None)
    items = []
    while not sink.empty():
        items.append(sink.get())
    kinds = [i[0] for i in items]
    assert kinds == ["open"] + ["frame", "values"] * 4 + ["close"]
    for frame, values in zip(items[1:-1:2], items[2:-1:2]):
        assert values[2] == "/estimate/wrench" and values[3] == frame[2]      # the frame's stamp
    np.testing.assert_array_equal([v[4][0] for v in items[2:-1:2]], [1.0, 2.0, 3.0, 4.0])


def test_the_viewers_prebuilt_messages_are_the_bytes_rosbags_gives():
    store = typestore()
    T = store.types
    rng = np.random.default_rng(0)
    frames = [("world", "base"), ("base", "link1"), ("link6", "ft_frame")]
    with LiveServer("127.0.0.1", 0) as server:
        tf = server.tf_template(frames)
        for _ in range(3):
            values = rng.normal(size=7 * len(frames))
            stamp = (int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9)))
            msg = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
                                                frame_id=parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=values[7 * k], y=values[7 * k + 1], z=values[7 * k + 2]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=values[7 * k + 3], y=values[7 * k + 4],
                                                               z=values[7 * k + 5], w=values[7 * k + 6])))
                for k, (parent, child) in enumerate(frames)])
            assert tf.pack(values.tolist(), [stamp] * len(frames)) == bytes(store.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
        markers = server.marker_template("ft_frame")
        values = rng.normal(size=18)
        decoded = store.deserialize_cdr(markers.pack(values.tolist(), [(7, 8)] * 3), "visualization_msgs/msg/MarkerArray")
        for k, m in enumerate(decoded.markers):
            end = m.points[1]
            np.testing.assert_array_equal([end.x, end.y, end.z, m.scale.x, m.scale.y, m.scale.z], values[6 * k: 6 * k + 6])
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (7, 8) and m.header.frame_id == "ft_frame"
