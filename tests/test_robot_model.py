"""The robot description: MuJoCo and Pinocchio agree, the numbers are those of robots/vs060/sources.md."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from conftest import SCENES, random_configurations
from ftcollect.errors import RobotDescriptionError
from ftcollect.robots import Plate, RobotModel, SceneConfig
from ftcollect.sim import SimRobot


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_scene_compiles_and_steps_one_second_without_warnings(models, scene):
    model = models[scene]
    rng = np.random.default_rng(1)
    robot = SimRobot(model, seed=0)
    with robot:
        q = robot.read_state().position
        lo, hi = model.position_limits.T
        v = np.zeros(model.nq)
        for _ in range(100):                      # 1 s of random, limit-respecting setpoints
            v = np.clip(v + rng.normal(0, 0.1, model.nq), -0.5, 0.5)
            q = np.clip(q + v * robot.control_period, lo + 0.01, hi - 0.01)
            robot.send_setpoint(q)
            robot.step()
        data = robot._data
    assert math.isclose(robot.time, 1.0)
    assert [w.number for w in data.warning] == [0] * len(data.warning), \
        [mujoco.mjtWarning(i).name for i, w in enumerate(data.warning) if w.number]


def test_flange_at_q_zero_is_where_vs060_md_puts_it(sphere):
    data = mujoco.MjData(sphere.mj)
    mujoco.mj_forward(sphere.mj, data)
    np.testing.assert_allclose(data.site_xpos[sphere.flange_site], [-0.010, 0.0, 1.020], atol=1e-12)
    _, p = sphere.frame_pose(np.zeros(6), "flange")
    np.testing.assert_allclose(p, [-0.010, 0.0, 1.020], atol=1e-12)


@pytest.mark.parametrize("scene", ["sphere", "pin_hole", "no_sensor"])
def test_mujoco_and_pinocchio_agree(models, scene):
    model = models[scene]
    m, pm = model.mj, model.pin
    d, pd = mujoco.MjData(m), pm.createData()
    rng = np.random.default_rng(2)
    sites = [s for s in ("flange", "ft_frame", "tool_tip") if pm.existFrame(s)]
    for q in random_configurations(model, 50, seed=3):
        v, a = rng.normal(size=6), rng.normal(size=6)
        d.qpos[:6], d.qvel[:6], d.qacc[:6] = q, v, a
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        pin.framesForwardKinematics(pm, pd, q)
        pin.computeJointJacobians(pm, pd, q)
        for s in sites:
            sid, fid = m.site(s).id, pm.getFrameId(s)
            np.testing.assert_allclose(pd.oMf[fid].translation, d.site_xpos[sid], atol=1e-9)
            np.testing.assert_allclose(pd.oMf[fid].rotation, d.site_xmat[sid].reshape(3, 3), atol=1e-9)
            jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            jac = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(jac, np.vstack([jp, jr]), atol=1e-9)
        mass = np.zeros((6, 6))
        mujoco.mj_fullM(m, d, mass)
        mass_pin = pin.crba(pm, pd, q)
        mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
        np.testing.assert_allclose(mass_pin, mass, atol=1e-9)
        mujoco.mj_fwdVelocity(m, d)
        tau = np.zeros(6)
        mujoco.mj_rne(m, d, 1, tau)          # M(q) qacc + C(q, v) v + g(q), without armature
        np.testing.assert_allclose(pin.rnea(pm, pd, q, v, a), tau + m.dof_armature * a, atol=1e-9)


def test_inertias_and_limits_are_the_published_ones(sphere):
    m = sphere.mj
    masses = [m.body(f"link{i}").mass[0] for i in range(1, 7)]
    np.testing.assert_allclose(masses, [4.327, 9.475, 4.097, 1.779, 1.211, 0.15])
    np.testing.assert_allclose(m.body("link2").inertia, [0.108024, 0.112871, 0.025579])
    np.testing.assert_allclose(sphere.position_limits[2], [-2.181662, 2.70526])
    np.testing.assert_allclose(sphere.params.velocity_limit[5], 6.28319)
    np.testing.assert_allclose(sphere.params.acceleration_limit[0], 19.7336)
    assert sphere.joint_names == tuple(f"joint{i}" for i in range(1, 7))


def test_tool_mass_properties_are_known_to_the_code(models):
    sphere, pin_tool, bare = models["sphere"].tool, models["pin_hole"].tool, models["sensor_only"].tool
    assert sphere.mass == pytest.approx(0.080)
    assert sphere.tip.tolist() == pytest.approx([0, 0, 0.065])
    assert pin_tool.mass == pytest.approx(0.1529)
    assert pin_tool.tip.tolist() == pytest.approx([0, 0, 0.090])
    # pin tool: coupling com at 15 mm, pin at 60 mm
    assert pin_tool.com[2] == pytest.approx((0.102 * 0.015 + 0.0509 * 0.06) / 0.1529)
    assert (sphere.radius, pin_tool.radius) == (0.025, 0.010)
    assert bare.mass == 0.0
    # the sensor housing weighs 0.3 kg on the robot side
    assert models["sphere"].mj.body("ft_sensor").mass[0] == pytest.approx(0.300)


def test_hole_is_a_20_1_mm_bore(models):
    model = models["pin_hole"]
    m, d = model.mj, mujoco.MjData(model.mj)
    mujoco.mj_forward(m, d)
    center = np.array([0.45, 0.2, 0.025 - 0.01])
    geomid = np.zeros(1, dtype=np.int32)
    radii = []
    for a in np.linspace(0, 2 * np.pi, 64, endpoint=False):
        direction = np.array([np.cos(a), np.sin(a), 0.0])
        radii.append(mujoco.mj_ray(m, d, center, direction, None, 1, -1, geomid))
    # the bore is the 16-gon whose inscribed circle is the hole: 10.05 mm at the flats
    assert min(radii) == pytest.approx(0.01005, abs=1e-7)
    assert max(radii) < 0.01005 / math.cos(math.pi / 16) + 1e-7


def test_contact_parameters_are_per_pair(models):
    m = models["pin_hole"].mj
    pairs = {(m.geom(m.pair_geom1[i]).name, m.geom(m.pair_geom2[i]).name): i for i in range(m.npair)}
    stiff = pairs[("tool_pin", "hole0_wall03")]
    flat = pairs[("tool_pin", "plate")]
    assert m.pair_solref[stiff].tolist() == [0.002, 1.0]
    assert m.pair_solimp[stiff][:3].tolist() == [0.99, 0.999, 0.0001]
    assert m.pair_solref[flat][0] > m.pair_solref[stiff][0]
    soft = models["sphere_plate"].mj
    i = [k for k in range(soft.npair) if soft.geom(soft.pair_geom2[k]).name == "plate"
         and soft.geom(soft.pair_geom1[k]).name == "tool_sphere"][0]
    assert soft.pair_solref[i].tolist() == [0.05, 1.0]
    assert soft.pair_friction[i][0] == 0.4


def test_fixtures_are_placed_by_configuration():
    model = RobotModel.load(SceneConfig.from_dict(
        {"tool": "sphere50", "plate": {"pos": [0.5, 0.1, 0.02], "rpy_deg": [0, 0, 30]}}))
    d = mujoco.MjData(model.mj)
    mujoco.mj_forward(model.mj, d)
    plate = model.mj.body("plate").id
    np.testing.assert_allclose(d.xpos[plate], [0.5, 0.1, 0.02])
    np.testing.assert_allclose(d.xmat[plate].reshape(3, 3)[:2, 0], [math.cos(math.pi / 6), math.sin(math.pi / 6)])


def test_bad_scene_configuration_says_what_is_allowed():
    with pytest.raises(RobotDescriptionError, match="known keys"):
        SceneConfig.from_dict({"tool": "sphere50", "plates": {}})
    with pytest.raises(RobotDescriptionError, match="known keys"):
        SceneConfig.from_dict({"plate": {"position": [0, 0, 0]}})
    with pytest.raises(RobotDescriptionError, match="tools: sphere50, pin20"):
        RobotModel.load(SceneConfig(tool="hammer"))
    with pytest.raises(RobotDescriptionError, match="frames:"):
        RobotModel.load(SceneConfig(plate=Plate())).frame_pose(np.zeros(6), "nowhere")


def test_model_hash_tracks_the_scene(models):
    again = RobotModel.load(SCENES["sphere"])
    assert again.model_hash == models["sphere"].model_hash
    assert models["sphere"].model_hash != models["sphere_plate"].model_hash


def _pin_on_plate(plate_contact: str, tilt_deg: float, uv: tuple[float, float], depth: float = 3e-4):
    """Contacts (dist, pos) and the joint-space constraint force of the pin pressed `depth`
    into the class-1 plate at `tilt_deg`, with the plate's contact against its box or plane."""
    from ftcollect.collect.csds import Plane
    from ftcollect.planners import ArmIK, get_class, load_ik_classes
    c = get_class(load_ik_classes(None), 1)
    model = RobotModel.load(c.scene("pin20", holes=False, plate_contact=plate_contact))
    plane = Plane.of(c, 0.03)
    tilt = math.radians(tilt_deg)
    rot = plane.rotation @ pin.exp3(tilt * np.array([math.cos(0.7), math.sin(0.7), 0.0]))
    tip = plane.point(np.array(uv)) + plane.normal * (model.tool.radius * math.sin(tilt) - depth)
    q = ArmIK(model).solve(rot, tip, branch=c.branch, seed=np.asarray(c.nominal), refine=True).q
    m = model.mj
    d = mujoco.MjData(m)
    d.qpos[:6] = q
    mujoco.mj_forward(m, d)
    contacts = sorted((d.contact[i].dist, tuple(d.contact[i].pos)) for i in range(d.ncon))
    force = np.zeros(6)
    normal = 0.0
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, force)
        normal += force[0]
    # where it must be: the rim point deepest in the plate, and MuJoCo reports the middle
    # of the overlap, depth / 2 above it
    into, axis = plane.rotation[:, 2], rot[:, 2]
    down = into - (into @ axis) * axis
    lowest = tip + model.tool.radius * down / max(np.linalg.norm(down), 1e-300)   # (flat: no one point)
    return contacts, d.qfrc_constraint[:6].copy(), normal, lowest - into * depth / 2


@pytest.mark.parametrize("tilt_deg", [8.0, 10.0, 15.0])
def test_the_plate_plane_gives_the_box_contact_for_a_tilted_pin_over_the_plate(tilt_deg):
    # the csds contact: the pin's lowest rim point on the plate, one contact either way
    # (the box's is MuJoCo's iterative convex test, to ~1e-7 m deep and ~5e-5 m along the
    # rim here; the plane's is exact)
    for uv in ((0.05, -0.03), (-0.09, 0.1)):
        (box, f_box, _, where), (plane, f_plane, _, _) = (_pin_on_plate(k, tilt_deg, uv) for k in ("box", "plane"))
        assert len(box) == len(plane) == 1
        assert plane[0][0] == pytest.approx(-3e-4, abs=1e-12)
        np.testing.assert_allclose(plane[0][1], where, atol=1e-9)
        assert box[0][0] == pytest.approx(-3e-4, abs=1e-7)
        np.testing.assert_allclose(box[0][1], where, atol=1e-4)
        np.testing.assert_allclose(f_plane, f_box, rtol=5e-3, atol=5e-3)          # what it does (Nm)


def test_the_plate_plane_carries_a_flat_pin_as_the_box_does():
    # face down, both colliders support the face at points of its rim: the same total push
    (box, _, n_box, _), (plane, _, n_plane, _) = (_pin_on_plate(k, 0.0, (0.05, -0.03)) for k in ("box", "plane"))
    assert len(box) >= 3 and len(plane) >= 3
    assert n_plane == pytest.approx(n_box, rel=0.05)


def test_a_plate_plane_keeps_the_box_for_links_and_is_refused_beside_holes():
    from ftcollect.planners import get_class, load_ik_classes
    c = get_class(load_ik_classes(None), 1)
    m = RobotModel.load(c.scene("pin20", holes=False, plate_contact="plane")).mj
    pairs = {(m.geom(m.pair_geom1[i]).name, m.geom(m.pair_geom2[i]).name) for i in range(m.npair)}
    assert ("tool_pin", "plate_top") in pairs and ("tool_pin", "plate") not in pairs
    assert m.geom("plate").contype == 2 and m.geom("plate_top").contype == m.geom("plate_top").conaffinity == 0
    with pytest.raises(RobotDescriptionError, match="holes"):
        RobotModel.load(c.scene("pin20", plate_contact="plane"))
    with pytest.raises(RobotDescriptionError, match="'box' or 'plane'"):
        Plate(contact="sphere")
