"""The biped MJCF: it loads in MuJoCo and MJX, and its joints, masses and collisions are as stated."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import robot as R

SCENE = R.model_dir() / "scene.xml"
BIPED = R.model_dir() / "biped.xml"


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(SCENE))


def _name(model: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, kind, i)


@pytest.mark.parametrize("path", [SCENE, BIPED], ids=["scene", "biped"])
def test_loads_in_mujoco_and_mjx(path) -> None:
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 12
    assert model.nq == 7 + 12 and model.nv == 6 + 12
    m = mjx.put_model(model)
    assert m.nq == model.nq and m.nu == 12
    # One plain MuJoCo step from the initial pose stays finite.
    d = mujoco.MjData(model)
    mujoco.mj_step(model, d)
    assert np.all(np.isfinite(d.qpos))


def test_joints_and_actuators_in_named_order(scene: mujoco.MjModel) -> None:
    assert len(R.JOINT_NAMES) == 12
    hinges = [j for j in range(scene.njnt) if scene.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 12
    free = [j for j in range(scene.njnt) if scene.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    assert [_name(scene, mujoco.mjtObj.mjOBJ_JOINT, j) for j in free] == [R.ROOT_JOINT]
    assert scene.nu == 12
    for a, name in enumerate(R.JOINT_NAMES):
        # Actuators appear in JOINT_NAMES order, each a motor (gain 1, no bias) on its joint.
        assert _name(scene, mujoco.mjtObj.mjOBJ_ACTUATOR, a) == name
        j = scene.actuator_trnid[a, 0]
        assert _name(scene, mujoco.mjtObj.mjOBJ_JOINT, j) == name
        assert scene.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert scene.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert scene.actuator_gainprm[a, 0] == pytest.approx(1.0)
        assert np.all(scene.actuator_biasprm[a] == 0.0)
        assert scene.actuator_gear[a, 0] == pytest.approx(1.0)
    rb = R.resolve(scene)
    # resolve() hands back the qpos/qvel addresses of the hinges in the same order.
    ids = [mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_JOINT, n) for n in R.JOINT_NAMES]
    np.testing.assert_array_equal(rb.joint_qpos, scene.jnt_qposadr[ids])
    np.testing.assert_array_equal(rb.joint_qvel, scene.jnt_dofadr[ids])
    np.testing.assert_array_equal(rb.actuator, np.arange(12))
    assert rb.root_qpos == 0 and rb.root_qvel == 0


def test_joint_axes_per_leg(scene: mujoco.MjModel) -> None:
    axes = {"hip_yaw": 2, "hip_roll": 0, "hip_pitch": 1, "knee": 1, "ankle_pitch": 1,
            "ankle_roll": 0}
    for name in R.JOINT_NAMES:
        j = mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_JOINT, name)
        expected = np.zeros(3)
        expected[axes[name.split("_", 1)[1]]] = 1.0
        np.testing.assert_allclose(scene.jnt_axis[j], expected)


def test_mass_and_leg_length(scene: mujoco.MjModel) -> None:
    rb = R.resolve(scene)
    assert rb.mass == pytest.approx(42.2, abs=1e-6)
    assert float(np.sum(scene.body_mass)) == pytest.approx(42.2, abs=1e-6)
    assert rb.leg_length == pytest.approx(0.86, abs=1e-9)
    assert rb.thigh_length == pytest.approx(0.40) and rb.shank_length == pytest.approx(0.40)
    assert rb.ankle_height == pytest.approx(0.06)
    # Measured in the posed model: straight legs, base origin at 0.99 m (the XML comment),
    # soles touch z = 0 and the hip-pitch axis is 0.86 m above them.
    d = mujoco.MjData(scene)
    mujoco.mj_kinematics(scene, d)
    assert d.qpos[2] == pytest.approx(0.99)
    bottoms = d.geom_xpos[rb.sole_geoms, 2] - scene.geom_size[rb.sole_geoms, 0]
    np.testing.assert_allclose(bottoms, 0.0, atol=1e-9)
    for side in R.SIDES:
        j = mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_hip_pitch")
        assert d.xanchor[j, 2] - bottoms.min() == pytest.approx(0.86, abs=1e-9)
    assert d.qpos[2] - rb.hip_below_base - rb.leg_length == pytest.approx(0.0, abs=1e-9)


def test_only_soles_collide_and_only_with_terrain(scene: mujoco.MjModel) -> None:
    rb = R.resolve(scene)
    sole_ids = {int(g) for g in rb.sole_geoms}
    assert len(sole_ids) == 8
    assert [_name(scene, mujoco.mjtObj.mjOBJ_GEOM, g) for g in rb.sole_geoms] == list(R.SOLE_NAMES)
    ct, ca = scene.geom_contype, scene.geom_conaffinity
    pairs = set()
    for a in range(scene.ngeom):
        for b in range(a + 1, scene.ngeom):
            if (ct[a] & ca[b]) or (ct[b] & ca[a]):
                pairs.add((a, b))
    expected = {tuple(sorted((g, rb.terrain_geom))) for g in sole_ids}
    assert pairs == expected
    assert len(pairs) == 8
    # Same-body filtering is moot: the soles cannot even touch each other.
    for g in sole_ids:
        assert scene.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert scene.geom_size[g, 0] == pytest.approx(0.02)
    assert scene.npair == 0 and scene.nexclude == 0


def test_sole_corners_form_a_rectangle_per_foot(scene: mujoco.MjModel) -> None:
    rb = R.resolve(scene)
    d = mujoco.MjData(scene)
    mujoco.mj_kinematics(scene, d)
    soles = d.geom_xpos[rb.sole_geoms].reshape(2, 4, 3)  # right, left x FL, FR, BL, BR
    for foot in soles:
        fl, fr, bl, br = foot
        assert fl[0] - bl[0] == pytest.approx(0.20) and fr[0] - br[0] == pytest.approx(0.20)
        assert fl[1] - fr[1] == pytest.approx(0.08) and bl[1] - br[1] == pytest.approx(0.08)
    # The right foot is on the right (-y), the left one mirrors it.
    assert soles[0, :, 1].mean() == pytest.approx(-soles[1, :, 1].mean())
    assert soles[0, :, 1].mean() < 0


def test_joint_ranges_and_torque_limits(scene: mujoco.MjModel) -> None:
    rb = R.resolve(scene)
    lo, hi = rb.joint_range[:, 0], rb.joint_range[:, 1]
    assert np.all(hi > lo)
    assert np.all(lo >= -np.pi) and np.all(hi <= np.pi)
    ids = [mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_JOINT, n) for n in R.JOINT_NAMES]
    assert np.all(scene.jnt_limited[ids] == 1)
    # Zero (the straight standing pose) lies in every range; knee bends one way only.
    assert np.all((lo <= 0) & (hi >= 0))
    knee = [R.JOINT_NAMES.index(f"{s}_knee") for s in R.SIDES]
    assert np.all(lo[knee] == 0.0) and np.all(hi[knee] > 2.0)
    assert np.all(rb.torque_limit > 0) and np.all(rb.torque_limit <= 500)
    assert np.all(scene.actuator_ctrllimited == 1)
    np.testing.assert_allclose(scene.actuator_ctrlrange[:, 0], -scene.actuator_ctrlrange[:, 1])
    # Legs mirror each other in limits.
    np.testing.assert_allclose(rb.torque_limit[:6], rb.torque_limit[6:])
    np.testing.assert_allclose(rb.joint_range[:6], rb.joint_range[6:])


def test_resolve_rejects_a_model_missing_a_name() -> None:
    spec = mujoco.MjSpec.from_file(str(SCENE))
    spec.actuator("right_knee").name = "right_knee_motor"
    with pytest.raises(ValueError, match="right_knee"):
        R.resolve(spec.compile())


def test_foot_geoms_are_each_foots_box_and_soles(scene: mujoco.MjModel) -> None:
    robot = R.resolve(scene)
    feet = R.foot_geoms(scene)
    assert len(feet) == len(R.SIDES) == 2
    for side, ids, soles in zip(R.SIDES, feet, robot.sole_geoms.reshape(2, 4)):
        names = {_name(scene, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in ids}
        assert names == {f"{side}_foot", *(f"{side}_sole_{c}" for c in R.SOLE_CORNERS)}
        assert set(soles.tolist()) <= set(ids.tolist())


def _lowered_into_flat_ground(sim) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The env's compiled model under `sim`, the robot lowered until its corner soles sit
    8 mm in flat ground, forward-run in MuJoCo."""
    import dataclasses

    from mjx_biped import env as E
    from mjx_biped import terrain
    from mjx_biped.config import EnvConfig

    grid = terrain.build_grid("flat", 1, 1, 0)
    m = E.build_model(dataclasses.replace(EnvConfig(), sim=sim), grid)
    rb = R.resolve(m)
    soles = np.asarray(rb.sole_geoms)
    d = mujoco.MjData(m)
    spawn = grid.spawn[0, 0][:2] + grid.tile_origin[0, 0][:2]
    d.qpos[:3], d.qpos[3:7] = [spawn[0], spawn[1], 0.0], [1, 0, 0, 0]
    mujoco.mj_kinematics(m, d)
    d.qpos[2] = -((d.geom_xpos[soles, 2] - rb.sole_radius).min()) - 0.008
    mujoco.mj_forward(m, d)
    return m, d


def _mjx_touching(m: mujoco.MjModel, d: mujoco.MjData, geoms: list[int]) -> tuple[int, bool]:
    """MJX's contacts of `geoms` at d's pose, and whether all eight corner soles touch."""
    import jax

    from mjx_biped import sensing

    dd = mjx.make_data(m).replace(qpos=jax.numpy.asarray(d.qpos))
    dd = jax.jit(mjx.forward)(mjx.put_model(m), dd)
    c = dd._impl.contact
    touching = np.asarray(c.dist) < 0
    n = int((np.isin(np.asarray(c.geom), geoms).any(axis=1) & touching).sum())
    soles = jax.numpy.asarray(R.resolve(m).sole_geoms)
    return n, bool(np.asarray(sensing.sole_contacts(dd, soles)).all())


def test_six_sole_spheres_add_a_middle_pair() -> None:
    # sim.sole_spheres=6: a sole-class sphere midway between heel and toe on each edge of
    # each foot, colliding like the corners, massless, 4 x 4 more contact slots; the corner
    # soles (the state's 8 contacts) are untouched and all still touch in MJX.
    from mjx_biped.config import SimConfig
    from mjx_biped.env import check_sim

    base, _ = _lowered_into_flat_ground(SimConfig())
    m, d = _lowered_into_flat_ground(SimConfig(sole_spheres=6))
    mids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_sole_mid_{e}")
            for s in R.SIDES for e in ("left", "right")]
    assert min(mids) >= 0 and m.ngeom == base.ngeom + 4
    assert m.body_subtreemass[0] == pytest.approx(base.body_subtreemass[0])
    assert m.numeric_data[0] == 48
    for g in mids:
        side, edge = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g).split("_sole_mid_")
        front, back = (m.geom(f"{side}_sole_{c}_{edge}").pos for c in ("front", "back"))
        np.testing.assert_allclose(m.geom_pos[g], (front + back) / 2)
        assert m.geom_contype[g] == 1 and m.geom_size[g][0] == pytest.approx(0.02)
    corners = R.resolve(m).sole_geoms  # by name: the ids after the right foot's moved on
    assert len(corners) == 8 and not np.isin(corners, mids).any()
    assert np.isin(d.contact.geom[: d.ncon], mids).any()
    n, all_soles = _mjx_touching(m, d, mids)
    assert n >= 4 and all_soles
    with pytest.raises(ValueError, match="sim.sole_spheres must be one of 4, 6, got 5"):
        check_sim(SimConfig(sole_spheres=5))
