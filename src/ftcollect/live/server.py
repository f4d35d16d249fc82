"""`--live [HOST:PORT]`: what is being recorded, streamed to the Foxglove app as it happens.

A Foxglove WebSocket server (the `foxglove-sdk` package, `pip install 'ftcollect[live]'`)
in the recording process, fed by the logs' tap (logfile/tap.py): at most ~30 frames a second
of wall-clock time (of a simulated arm that runs faster than real time, the latest), never
blocking the recording and never changing its log. One episode is shown at a time, the
newest that opened (workers record several at once); its channels:

    /joint_states          sensor_msgs/msg/JointState     as the log (effort: the metadata's)
    /ft_sensor/wrench      geometry_msgs/msg/WrenchStamped the raw reading, as the log
    /ft_sensor/external    geometry_msgs/msg/WrenchStamped the reading less the tool's weight
                                                           (the sensor's bias still in)
    /sim/external_wrench   geometry_msgs/msg/WrenchStamped the simulator's truth
    /reference/wrench      geometry_msgs/msg/WrenchStamped the recipe's reference (task frame)
    /joint_command         ftcollect_msgs/msg/JointCommand the setpoint sent
    /events                std_msgs/msg/String             the log's events (JSON)
    /estimate/wrench       geometry_msgs/msg/WrenchStamped an experiment's loop estimate (the
                                                           estimator /episode's controller names)
    /episode               std_msgs/msg/String             the episode's log metadata (JSON;
                                                           resent to each new subscriber)
    /tf                    tf2_msgs/msg/TFMessage          every body in its parent's frame
    /robot_description     std_msgs/msg/String             the scene as URDF (resent to
                                                           each new subscriber)
    /markers               visualization_msgs/msg/MarkerArray arrows at the F/T frame: the
                           reading less the tool's weight (blue), the truth (green), the
                           estimate (orange), 1 cm per N

Every message is ROS 2 CDR with the log's own schemas (the Foxglove app decodes them as it
decodes the log), stamped in its header with the robot's clock; the WebSocket message time
is the wall clock it was sent at, which the app plots against. The URDF, and any mesh of
the scene as STL, are also assets (`package://ftcollect/NAME.urdf`), for a URDF layer that
loads by URL. `layouts/ftcollect.json` in the repository is a layout of these panels.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ftcollect.errors import LiveError
from ftcollect.live.cdr import Scattered
from ftcollect.logfile.format import layouts
from ftcollect.logfile.tap import Tap
from ftcollect.robots.tool import ToolInfo
from ftcollect.schemas import typestore

DEFAULT_PORT = 8765
RATE_HZ = 30.0
ARROW_M_PER_N = 0.01
ARROW_SCALE = (0.006, 0.012, 0.015)     # m: shaft diameter, head diameter, head length
WRENCH = "geometry_msgs/msg/WrenchStamped"
STRING = "std_msgs/msg/String"
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/ft_sensor/wrench": WRENCH,
    "/ft_sensor/external": WRENCH,
    "/sim/external_wrench": WRENCH,
    "/reference/wrench": WRENCH,
    "/estimate/wrench": WRENCH,
    "/joint_command": "ftcollect_msgs/msg/JointCommand",
    "/events": STRING,
    "/episode": STRING,
    "/tf": "tf2_msgs/msg/TFMessage",
    "/robot_description": STRING,
    "/markers": "visualization_msgs/msg/MarkerArray",
}
COLOURS = {"external": (0.2, 0.4, 1.0), "truth": (0.1, 0.8, 0.2), "estimate": (1.0, 0.55, 0.0)}


def parse_address(text: str) -> tuple[str, int]:
    """HOST:PORT, :PORT, HOST or PORT (defaults 127.0.0.1 and 8765); LiveError otherwise."""
    host, _, port = text.rpartition(":") if ":" in text else ("", "", text)
    if not port and not host:
        return "127.0.0.1", DEFAULT_PORT
    if port and not port.isdigit():
        if host:
            raise LiveError(f"--live {text}: the port {port!r} is not a number; give HOST:PORT, e.g. 0.0.0.0:8765")
        host, port = port, ""
    number = int(port) if port else DEFAULT_PORT
    if not 0 <= number <= 65535:
        raise LiveError(f"--live {text}: port {number} is out of range 0..65535")
    return host or "127.0.0.1", number


def _thread_ids() -> set[int]:
    """This process's threads (Linux: /proc/self/task; elsewhere none are known)."""
    import os

    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


class _Episode:
    """What the server knows of the episode it shows."""

    def __init__(self, key: str, metadata: dict, joint_names: tuple[str, ...], ft_frame: str,
                 reference_frame: str) -> None:
        self.key = key
        self.metadata = metadata
        self.layouts = layouts(joint_names, ft_frame, reference_frame)
        self.ft_frame = ft_frame
        tool = metadata.get("tool") or {}
        self.tool = ToolInfo(name=tool.get("name"), mass=float(tool.get("mass", 0.0)),
                             com=np.asarray(tool.get("com", [0.0, 0.0, 0.0]), dtype=float),
                             tip=np.asarray(tool.get("tip", [0.0, 0.0, 0.0]), dtype=float))
        self.scene: Any = None
        self.tf: Scattered | None = None        # the scene's /tf bytes (live/cdr.py)
        self.markers: Scattered | None = None


class LiveServer:
    """The viewer's server on host:port (port 0: any free one, `port` says which). Use as a
    context manager; `tap()` is the tap to install for the logs (logfile/tap.py)."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, rate_hz: float = RATE_HZ,
                 name: str = "ftcollect") -> None:
        try:
            import foxglove
        except ImportError as exc:
            raise LiveError("--live needs the Foxglove SDK: pip install 'ftcollect[live]' (foxglove-sdk)") from exc
        self._fox = foxglove
        self.rate_hz = rate_hz
        self.context = foxglove.Context()
        methods = mp.get_all_start_methods()
        self.queue: Any = mp.get_context("fork" if "fork" in methods else "spawn").Queue(maxsize=512)
        self._store = typestore()
        self._channels: dict[str, Any] = {}
        for topic, msgtype in TOPICS.items():
            self._channel(topic, msgtype)
        self._episode: _Episode | None = None
        self._urdf: bytes | None = None
        self._episode_json: bytes | None = None
        self._assets: dict[str, bytes] = {}
        self._estimate: np.ndarray | None = None     # the episode's latest estimate, for its arrow
        self.sent = 0                      # frames sent to the viewer
        self.skipped = 0                   # frames of episodes not shown (another was newer)
        server_self = self

        class Listener(foxglove.websocket.ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if channel.topic in ("/robot_description", "/episode"):
                    server_self._latched(channel.topic)
        before = _thread_ids()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                asset_handler=self._asset, server_listener=Listener())
        except RuntimeError as exc:
            raise LiveError(f"--live {host}:{port}: cannot serve there ({exc}); choose another port "
                            "(--live :8766) or stop what holds it") from exc
        self.host = host
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ftcollect-live", daemon=True)
        self._thread.start()
        # the server's own threads (the SDK's and ours): a real arm's --rt-priority leaves them
        # under the normal scheduler, so that the viewer never delays a control cycle
        self.thread_ids = sorted(_thread_ids() - before | {self._thread.native_id or 0} - {0})

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def tap(self) -> Tap:
        return Tap(self.queue, 1.0 / self.rate_hz)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Send what is queued, then stop the server."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.server.stop()
        self.queue.close()
        self.queue.cancel_join_thread()

    def watch(self, source: Any, metadata: dict[str, Any]) -> None:
        """Show a simulated arm served in real time (serve-sim: sim/live_arm.py's LiveArm or
        live_sensor.py's LiveSensor, their `live_state()`), read `rate_hz` times a second in
        a thread of its own, until close()."""
        model = source.model
        key = "serve-sim"
        self.handle(("open", key, metadata, tuple(model.joint_names), "ft_frame", "task"))
        self.handle(("scene", key, model.xml))

        def run() -> None:
            while not self._stop.wait(1.0 / self.rate_hz):
                stamp, q, current, wrench, truth, command = source.live_state()
                self.handle(("frame", key, int(round(stamp * 1e9)), q, current, wrench, command, np.zeros(len(q)),
                             truth, None))
        threading.Thread(target=run, name="ftcollect-live-watch", daemon=True).start()

    # -- the channels ----------------------------------------------------------------------
    def _channel(self, topic: str, msgtype: str) -> Any:
        if topic not in self._channels:
            text, _ = self._store.generate_msgdef(msgtype, ros_version=2)
            schema = self._fox.Schema(name=msgtype, encoding="ros2msg", data=text.encode())
            self._channels[topic] = self._fox.Channel(topic, schema=schema, message_encoding="cdr",
                                                      context=self.context)
        return self._channels[topic]

    def _log(self, topic: str, data: bytes | Callable[[], bytes], msgtype: str = WRENCH) -> None:
        channel = self._channel(topic, msgtype)
        if channel.has_sinks():               # nothing is built for a topic no one watches
            channel.log(data if isinstance(data, bytes) else data(), log_time=time.time_ns())

    def _serialize(self, msg: Any, msgtype: str) -> bytes:
        return bytes(self._store.serialize_cdr(msg, msgtype))

    def _string(self, text: str) -> bytes:
        return self._serialize(self._store.types[STRING](data=text), STRING)

    def _asset(self, uri: str) -> bytes | None:
        return self._assets.get(uri)

    def _latched(self, topic: str) -> None:
        """/robot_description and /episode: sent again to each new subscriber, as ROS's latched topics."""
        data = self._urdf if topic == "/robot_description" else self._episode_json
        if data is not None:
            self._log(topic, data, STRING)

    # -- the queue -------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            try:
                item = self.queue.get(timeout=0.1)
            except queue.Empty:
                if self._stop.is_set():
                    return
                continue
            except (EOFError, OSError):
                return
            try:
                self.handle(item)
            except Exception as exc:                # the viewer is never the reason a recording stops
                self._log("/events", self._string(json.dumps({"event": "live_error", "error": repr(exc)})), STRING)

    def handle(self, item: tuple) -> None:
        """One message of a tap (logfile/tap.py)."""
        kind, key = item[0], item[1]
        if kind == "open":
            _, key, metadata, joint_names, ft_frame, reference_frame = item
            self._episode = _Episode(key, metadata, joint_names, ft_frame, reference_frame)
            self._estimate = None
            self._episode_json = self._string(json.dumps(metadata, sort_keys=True, default=str))
            self._latched("/episode")
            return
        e = self._episode
        if e is None or key != e.key:
            self.skipped += kind == "frame"
            return
        if kind == "scene":
            from ftcollect.live.scene3d import Scene3D

            name = str(e.metadata.get("description") or e.metadata.get("robot") or "robot")
            name = name.rstrip("/").rsplit("/", 1)[-1]
            e.scene = Scene3D.from_xml(item[2], name)
            e.tf = self.tf_template(e.scene.frames)
            self._assets = dict(e.scene.assets)
            self._urdf = self._string(e.scene.urdf)
            self._latched("/robot_description")
        elif kind == "frame":
            self._frame(e, *item[2:])
        elif kind == "values":
            _, _, topic, t, values = item
            self._log(topic, lambda: e.layouts["wrench"].pack_flat(t, values))
            self._estimate = values
        elif kind == "event":
            _, _, t, name, fields = item
            self._log("/events", lambda: self._string(json.dumps({"event": name, **fields}, sort_keys=True,
                                                                  default=str)), STRING)
        elif kind == "close":
            self._episode = None

    def _frame(self, e: _Episode, t: int, position: np.ndarray, current: np.ndarray, wrench: np.ndarray | None,
               command: np.ndarray, command_velocity: np.ndarray, true_wrench: np.ndarray | None,
               reference: np.ndarray | None) -> None:
        L = e.layouts
        self.sent += 1
        self._log("/joint_states", lambda: L["joint_states"].pack(t, position, current), TOPICS["/joint_states"])
        self._log("/joint_command", lambda: L["command"].pack(t, command, command_velocity), TOPICS["/joint_command"])
        external = None
        stamp = (t // 1_000_000_000, t % 1_000_000_000)
        if e.scene is not None and e.tf is not None:
            tf = e.tf
            poses = e.scene.poses(position)
            self._log("/tf", lambda: tf.pack(poses.reshape(-1).tolist(), [stamp] * len(poses)), TOPICS["/tf"])
            g = e.scene.gravity_in_ft(position)
            if wrench is not None and g is not None:           # robots/tool.py's weight_wrench, without np.cross
                f, c = e.tool.mass * g, e.tool.com
                external = wrench - np.array([f[0], f[1], f[2], c[1] * f[2] - c[2] * f[1], c[2] * f[0] - c[0] * f[2],
                                              c[0] * f[1] - c[1] * f[0]])
        if wrench is not None:
            self._log("/ft_sensor/wrench", lambda: L["wrench"].pack_flat(t, wrench))
        if external is not None:
            self._log("/ft_sensor/external", lambda: L["wrench"].pack_flat(t, external))
        if true_wrench is not None:
            self._log("/sim/external_wrench", lambda: L["wrench"].pack_flat(t, true_wrench))
        if reference is not None:
            self._log("/reference/wrench", lambda: L["reference"].pack_flat(t, reference))
        arrows = {"external": external, "truth": true_wrench, "estimate": self._estimate}
        self._log("/markers", lambda: self._markers(e, stamp, arrows), TOPICS["/markers"])

    # -- messages built here: each type's bytes once, then only its numbers (live/cdr.py) --------
    def _stamp(self, stamp: tuple[int, int]) -> Any:
        return self._store.types["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1])

    def tf_template(self, frames: list[tuple[str, str]]) -> Scattered:
        """/tf of these (parent, child) frames: doubles 7 per frame (translation, quaternion
        x y z w), a stamp per frame."""
        T = self._store.types

        def make(d: Any, stamps: Any) -> bytes:
            msgs = [T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](stamp=self._stamp(stamps[k]), frame_id=parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=d[7 * k], y=d[7 * k + 1], z=d[7 * k + 2]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=d[7 * k + 3], y=d[7 * k + 4], z=d[7 * k + 5],
                                                               w=d[7 * k + 6])))
                for k, (parent, child) in enumerate(frames)]
            return self._serialize(T["tf2_msgs/msg/TFMessage"](transforms=msgs), TOPICS["/tf"])
        return Scattered(make, 7 * len(frames), len(frames))

    def marker_template(self, frame: str) -> Scattered:
        """/markers: an arrow per COLOURS at `frame`; doubles 6 per arrow (its end point,
        m, then its scale: shaft and head diameters, head length; zero hides it), a stamp
        per arrow."""
        T = self._store.types
        P, V3 = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Vector3"]

        def make(d: Any, stamps: Any) -> bytes:
            markers = []
            for k, name in enumerate(COLOURS):
                r, g, b = COLOURS[name]
                header = T["std_msgs/msg/Header"](stamp=self._stamp(stamps[k]), frame_id=frame)
                markers.append(T["visualization_msgs/msg/Marker"](
                    header=header, ns=name, id=k, type=0, action=0,               # ARROW, ADD
                    pose=T["geometry_msgs/msg/Pose"](position=P(x=0.0, y=0.0, z=0.0),
                                                     orientation=T["geometry_msgs/msg/Quaternion"](
                                                         x=0.0, y=0.0, z=0.0, w=1.0)),
                    scale=V3(x=d[6 * k + 3], y=d[6 * k + 4], z=d[6 * k + 5]),
                    color=T["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=1.0),
                    lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=True,
                    points=[P(x=0.0, y=0.0, z=0.0), P(x=d[6 * k], y=d[6 * k + 1], z=d[6 * k + 2])],
                    colors=[], texture_resource="",
                    texture=T["sensor_msgs/msg/CompressedImage"](
                        header=T["std_msgs/msg/Header"](stamp=self._stamp((0, 0)), frame_id=""), format="",
                        data=np.zeros(0, np.uint8)),
                    uv_coordinates=[], text="", mesh_resource="",
                    mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
                    mesh_use_embedded_materials=False))
            return self._serialize(T["visualization_msgs/msg/MarkerArray"](markers=markers), TOPICS["/markers"])
        return Scattered(make, 6 * len(COLOURS), len(COLOURS))

    def _markers(self, e: _Episode, stamp: tuple[int, int], arrows: dict[str, np.ndarray | None]) -> bytes:
        values: list[float] = []
        for name in COLOURS:
            w = arrows.get(name)
            if w is None:
                values += [0.0] * 6
            else:
                values += [float(v) for v in np.asarray(w[:3]) * ARROW_M_PER_N] + list(ARROW_SCALE)
        if e.markers is None:
            e.markers = self.marker_template(e.ft_frame)
        return e.markers.pack(values, [stamp] * len(COLOURS))
