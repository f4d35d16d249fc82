"""The arm as a 3D viewer draws it: its visual geometry as URDF, and the TF tree at a q.

Both come from the scene's compiled MuJoCo model (robots/model.py), so what the viewer shows
is what the simulator and the planner use: every body is a URDF link of the same name and a
TF frame; its visual geoms (MuJoCo groups 0-2; group 3 is collision) are the link's visuals,
boxes, spheres and cylinders as themselves, a capsule as a cylinder and two spheres, a
plane as a thin box, an ellipsoid as the box around it, a mesh as a binary STL served as an
asset (`package://ftcollect/meshes/NAME.stl`). The F/T frame (the `ft_frame` site) is a
frame of its own, where the wrenches are drawn. A link's pose comes from /tf (the URDF's
joints only say how the links hang together); `transforms(q)` gives each body's pose in its
parent's frame at q, from MuJoCo's forward kinematics.
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

PACKAGE = "package://ftcollect"
VISUAL_GROUPS = (0, 1, 2)


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    translation: np.ndarray          # (3,) m
    rotation: np.ndarray             # (4,) quaternion x, y, z, w


def _body_name(m: mujoco.MjModel, b: int) -> str:
    return m.body(b).name or f"body{b}"


def _origin(pos: np.ndarray, quat_wxyz: np.ndarray) -> dict[str, str]:
    rpy = Rotation.from_quat(np.roll(quat_wxyz, -1)).as_euler("xyz")     # URDF's fixed-axis roll, pitch, yaw
    return {"xyz": " ".join(f"{v:.6g}" for v in pos), "rpy": " ".join(f"{v:.6g}" for v in rpy)}


def stl(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary STL of a triangle mesh."""
    tri = vertices[faces]                                   # (k, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    out = bytearray(b"ftcollect".ljust(80, b" ") + struct.pack("<I", len(faces)))
    for n, t in zip(normals, tri):
        out += struct.pack("<12fH", *n, *t.reshape(-1), 0)
    return bytes(out)


class Scene3D:
    """The URDF, the mesh assets and the TF tree of a scene's compiled MuJoCo model (the
    scene's MJCF, robots/scene.py)."""

    def __init__(self, m: mujoco.MjModel, name: str = "robot") -> None:
        self.m = m
        self.data = mujoco.MjData(m)
        self.name = name
        self.assets: dict[str, bytes] = {}
        self.urdf = self._urdf()
        self.assets[f"{PACKAGE}/{name}.urdf"] = self.urdf.encode()
        sites = [m.site(k).name for k in range(m.nsite)]
        self._ft = sites.index("ft_frame") if "ft_frame" in sites else None
        # the TF tree: every body in its parent's frame, then the F/T frame in its body's
        self._bodies = np.arange(1, m.nbody)
        self._parents = m.body_parentid[1:].astype(int)
        self.frames = [(_body_name(m, int(p)), _body_name(m, int(b))) for b, p in zip(self._bodies, self._parents)]
        if self._ft is not None:
            self.frames.append((_body_name(m, int(m.site_bodyid[self._ft])), "ft_frame"))
            self._ft_pose = np.concatenate([m.site_pos[self._ft], np.roll(m.site_quat[self._ft], -1)])

    @classmethod
    def from_xml(cls, xml: str, name: str = "robot") -> Scene3D:
        return cls(mujoco.MjModel.from_xml_string(xml), name)

    def gravity_in_ft(self, q: np.ndarray) -> np.ndarray | None:
        """Gravity (3,) m/s^2 in the F/T frame at q (None without a sensor), after transforms(q)."""
        if self._ft is None:
            return None
        return self.data.site_xmat[self._ft].reshape(3, 3).T @ self.m.opt.gravity

    # -- URDF ------------------------------------------------------------------------------
    def _visual(self, link: ET.Element, g: int) -> None:
        m = self.m
        kind = mujoco.mjtGeom(m.geom_type[g])
        size = m.geom_size[g]
        rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
        pos, quat = m.geom_pos[g], m.geom_quat[g]
        shapes: list[tuple[str, dict[str, str], np.ndarray]] = []
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            shapes.append(("box", {"size": " ".join(f"{2 * v:.6g}" for v in size)}, np.zeros(3)))
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            shapes.append(("sphere", {"radius": f"{size[0]:.6g}"}, np.zeros(3)))
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            shapes.append(("cylinder", {"radius": f"{size[0]:.6g}", "length": f"{2 * size[1]:.6g}"}, np.zeros(3)))
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            shapes.append(("cylinder", {"radius": f"{size[0]:.6g}", "length": f"{2 * size[1]:.6g}"}, np.zeros(3)))
            for end in (-1.0, 1.0):
                shapes.append(("sphere", {"radius": f"{size[0]:.6g}"}, np.array([0.0, 0.0, end * size[1]])))
        elif kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            shapes.append(("box", {"size": " ".join(f"{2 * v:.6g}" for v in size)}, np.zeros(3)))
        elif kind == mujoco.mjtGeom.mjGEOM_PLANE:
            half = [v if v > 0 else 1.0 for v in size[:2]]
            shapes.append(("box", {"size": f"{2 * half[0]:.6g} {2 * half[1]:.6g} 0.002"}, np.array([0, 0, -0.001])))
        elif kind == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = m.geom_dataid[g]
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            uri = f"{PACKAGE}/meshes/{m.mesh(mesh).name or f'mesh{mesh}'}.stl"
            self.assets[uri] = stl(m.mesh_vert[v0: v0 + nv].astype(float), m.mesh_face[f0: f0 + nf])
            shapes.append(("mesh", {"filename": uri}, np.zeros(3)))
        R = Rotation.from_quat(np.roll(quat, -1))
        for k, (shape, attrs, offset) in enumerate(shapes):
            visual = ET.SubElement(link, "visual", name=f"{m.geom(g).name or f'geom{g}'}" + (f"_{k}" if k else ""))
            ET.SubElement(visual, "origin", _origin(pos + R.apply(offset), quat))
            ET.SubElement(ET.SubElement(visual, "geometry"), shape, attrs)
            material = ET.SubElement(visual, "material", name=f"rgba_{g}_{k}")
            ET.SubElement(material, "color", rgba=" ".join(f"{v:.3g}" for v in rgba))

    def _urdf(self) -> str:
        m = self.m
        robot = ET.Element("robot", name=self.name)
        for b in range(m.nbody):
            link = ET.SubElement(robot, "link", name=_body_name(m, b))
            for g in np.flatnonzero(m.geom_bodyid == b):
                if m.geom_group[g] in VISUAL_GROUPS and m.geom_rgba[g][3] > 0:
                    self._visual(link, int(g))
        for b in range(1, m.nbody):
            parent = _body_name(m, int(m.body_parentid[b]))
            hinge = m.body_jntnum[b] == 1 and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_HINGE
            j = int(m.body_jntadr[b])
            joint = ET.SubElement(robot, "joint", name=m.joint(j).name if hinge else f"{parent}_to_{_body_name(m, b)}",
                                  type="revolute" if hinge else "fixed")
            ET.SubElement(joint, "parent", link=parent)
            ET.SubElement(joint, "child", link=_body_name(m, b))
            ET.SubElement(joint, "origin", _origin(m.body_pos[b], m.body_quat[b]))
            if hinge:
                ET.SubElement(joint, "axis", xyz=" ".join(f"{v:.6g}" for v in m.jnt_axis[j]))
                lo, hi = m.jnt_range[j]
                ET.SubElement(joint, "limit", lower=f"{lo:.6g}", upper=f"{hi:.6g}", effort="0", velocity="0")
        for s in range(m.nsite):
            if m.site(s).name == "ft_frame":
                ET.SubElement(robot, "link", name="ft_frame")
                joint = ET.SubElement(robot, "joint", name="ft_frame_mount", type="fixed")
                ET.SubElement(joint, "parent", link=_body_name(m, int(m.site_bodyid[s])))
                ET.SubElement(joint, "child", link="ft_frame")
                ET.SubElement(joint, "origin", _origin(m.site_pos[s], m.site_quat[s]))
        ET.indent(robot)
        return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"

    # -- TF ----------------------------------------------------------------------------------
    def poses(self, q: np.ndarray) -> np.ndarray:
        """(len(frames), 7): each frame's pose in its parent's at joint positions q, as
        translation (m) and quaternion x, y, z, w."""
        m, d = self.m, self.data
        d.qpos[: len(q)] = q
        mujoco.mj_kinematics(m, d)
        b, p = self._bodies, self._parents
        Rp = d.xmat[p].reshape(-1, 3, 3)
        out = np.empty((len(self.frames), 7))
        out[: len(b), :3] = np.einsum("kji,kj->ki", Rp, d.xpos[b] - d.xpos[p])
        qp, qb = d.xquat[p], d.xquat[b]                       # w, x, y, z
        w1, v1 = qp[:, :1], -qp[:, 1:]                          # the parent's conjugate
        w2, v2 = qb[:, :1], qb[:, 1:]
        cross = v1[:, [1, 2, 0]] * v2[:, [2, 0, 1]] - v1[:, [2, 0, 1]] * v2[:, [1, 2, 0]]   # np.cross, 10x faster
        out[: len(b), 3:6] = w1 * v2 + w2 * v1 + cross
        out[: len(b), 6] = (w1 * w2)[:, 0] - np.einsum("ki,ki->k", v1, v2)
        if self._ft is not None:
            out[-1] = self._ft_pose
        return out

    def transforms(self, q: np.ndarray) -> list[Transform]:
        """poses(q) as (parent, child, translation, rotation) each."""
        return [Transform(parent, child, pose[:3], pose[3:])
                for (parent, child), pose in zip(self.frames, self.poses(q))]
