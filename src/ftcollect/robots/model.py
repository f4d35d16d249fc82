"""RobotModel: one robot description -> a MuJoCo model and a Pinocchio model of the same scene."""

from __future__ import annotations

import hashlib
import os
import tempfile
import mujoco
import numpy as np
import pinocchio as pin

from ftcollect.errors import RobotDescriptionError
from ftcollect.robots.params import FTSensorParams, RobotParams
from ftcollect.robots.scene import SceneConfig, compose_scene
from ftcollect.robots.tool import ToolInfo


class RobotModel:
    """A composed scene loaded into MuJoCo (physics, collisions) and Pinocchio (dynamics).

    Build it with `RobotModel.load(SceneConfig(...))`. Both models come from the same MJCF
    text, so FK, Jacobians, mass matrix and inverse dynamics agree (tests hold them equal).
    """

    def __init__(self, scene: SceneConfig, params: RobotParams, xml: str,
                 mj_model: mujoco.MjModel, pin_model: pin.Model,
                 fixtures: list[tuple[str, str]], ft_params: FTSensorParams | None) -> None:
        self.scene = scene
        self.params = params
        self.xml = xml
        self.mj = mj_model
        self.pin = pin_model
        self.fixtures = fixtures
        self.ft_params = ft_params
        self.joint_names = params.joint_names
        self.nq = len(self.joint_names)
        self.model_hash = hashlib.sha256((xml + params.source_text).encode()).hexdigest()

        m = mj_model
        self.qpos_index = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.joint_names])
        if not np.array_equal(self.qpos_index, np.arange(self.nq)):
            raise RobotDescriptionError("the robot's joints must be the first and only degrees of "
                                        "freedom of the scene; free bodies are not supported")
        self.position_limits = m.jnt_range[[m.joint(n).id for n in self.joint_names]].copy()
        self.flange_site = m.site(params.flange_site).id
        self.tool_body = m.body("tool").id
        self.tool_tip_site = m.site("tool_tip").id if scene.tool is not None else None
        self.ft_site = m.site("ft_frame").id if scene.ft_sensor else None
        self.tool_geoms = np.flatnonzero(m.geom_bodyid == self.tool_body)
        self.tool = self._tool_info()

    @classmethod
    def load(cls, scene: SceneConfig | None = None) -> RobotModel:
        """Compose the scene, compile it in MuJoCo and load it into Pinocchio."""
        scene = scene or SceneConfig()
        params = RobotParams.load(scene.robot)
        xml, fixtures = compose_scene(scene, params.mjcf)
        try:
            mj_model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise RobotDescriptionError(f"MuJoCo rejected the composed scene: {exc}") from exc
        # Pinocchio parses files only: hand it the very same text through a temporary file
        fd, path = tempfile.mkstemp(suffix=".xml", prefix="ftcollect_scene_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(xml)
            pin_model = pin.buildModelFromMJCF(path)
        finally:
            os.unlink(path)
        ft_params = FTSensorParams.load("ft300") if scene.ft_sensor else None
        return cls(scene, params, xml, mj_model, pin_model, fixtures, ft_params)

    def _tool_info(self) -> ToolInfo:
        m = self.mj
        b = self.tool_body
        mass = float(m.body_mass[b])
        # the tool body's frame is the measurement frame when a sensor is mounted
        com = m.body_ipos[b].copy()
        if self.ft_site is not None:
            com = com - m.site_pos[self.ft_site]
        tip = (m.site_pos[self.tool_tip_site] - (m.site_pos[self.ft_site] if self.ft_site is not None
               else 0.0)) if self.tool_tip_site is not None else np.zeros(3)
        radius = 0.0
        if self.tool_tip_site is not None and len(self.tool_geoms):
            # the working geom: the one whose centre is nearest the tip
            gap = np.linalg.norm(m.geom_pos[self.tool_geoms] - m.site_pos[self.tool_tip_site], axis=1)
            radius = float(m.geom_size[self.tool_geoms[int(np.argmin(gap))], 0])
        return ToolInfo(name=self.scene.tool, mass=mass, com=com, tip=np.asarray(tip, dtype=float),
                        radius=radius)

    @property
    def joint_reach(self) -> np.ndarray:
        """(n,) m: for each joint, a bound on how far any colliding geom moved by it can be
        from its axis in any configuration (the body offsets down the chain + geom extent).
        A joint step dq moves no geom more than sum_i |dq_i| reach_i."""
        m = self.mj
        reach = np.zeros(self.nq)
        for g in range(m.ngeom):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            b = m.geom_bodyid[g]
            length = float(np.linalg.norm(m.geom_pos[g])) + float(m.geom_rbound[g])
            while b > 0:
                for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                    if j < self.nq:
                        reach[j] = max(reach[j], length)
                length += float(np.linalg.norm(m.body_pos[b]))
                b = m.body_parentid[b]
        return reach

    def home(self) -> np.ndarray:
        """The `home` keyframe's joint positions (rad)."""
        return self.mj.key("home").qpos[: self.nq].copy()

    def frame_pose(self, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3), p (3,) m) of a frame or site in the base frame at q, from Pinocchio."""
        if not self.pin.existFrame(frame):
            names = sorted({f.name for f in self.pin.frames})
            raise RobotDescriptionError(f"no frame {frame!r} in the scene; frames: {', '.join(names)}")
        data = self.pin.createData()
        pin.framesForwardKinematics(self.pin, data, np.asarray(q, dtype=float))
        pose = data.oMf[self.pin.getFrameId(frame)]
        return pose.rotation.copy(), pose.translation.copy()

    def sensor_rotation(self, q: np.ndarray) -> np.ndarray:
        """Orientation (3, 3) of the F/T measurement frame in the base frame at q."""
        if self.ft_site is None:
            raise RobotDescriptionError("this scene has no F/T sensor (SceneConfig(ft_sensor=False))")
        return self.frame_pose(q, "ft_frame")[0]

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """Joint torques that hold the arm and tool still at q (Nm), from Pinocchio."""
        data = self.pin.createData()
        return pin.computeGeneralizedGravity(self.pin, data, np.asarray(q, dtype=float)).copy()
