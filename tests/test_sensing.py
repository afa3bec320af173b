"""The 51-number robot state, slice by slice, from hand-set MJX states stepped by the env.

Each case sets qpos/qvel by hand (a base with known yaw, roll, pitch, linear and angular
velocity; known joint angles and velocities), takes one zero-torque control step with the
guide and perturbations off (the env's own path from physics to `obs["state"]`), and checks
every slice twice: exactly against the stepped MJX state, recomputed here with plain MuJoCo
and numpy, and loosely against the values that were set (one 1/120 s step moves them a little).
"""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import (
    make_levels,
    quat_from_rpy,
    quat_to_mat,
    rz,
    sole_bottoms,
    with_env_info,
    with_qpos_qvel,
)

from mjx_biped import sensing
from mjx_biped.env import OBS_DEPTH, OBS_STATE
from mjx_biped.robot import JOINT_NAMES, SOLE_NAMES

S = sensing.STATE_SLICES
ROLL, PITCH, YAW = 0.12, -0.18, 0.7
LIN_WORLD = np.array([0.4, -0.3, 0.05])  # m/s, world axes
ANG_WORLD = np.array([0.3, -0.2, 0.5])  # rad/s, world axes
DT = 1 / 120


def test_layout_follows_spec() -> None:
    names = [n for n, _ in sensing.STATE_LAYOUT]
    assert names == ["joint_pos", "joint_vel", "contact", "prev_contact", "base_lin_vel",
                     "base_ang_vel", "pitch_roll", "height", "swing"]
    sizes = {"joint_pos": 12, "joint_vel": 12, "contact": 8, "prev_contact": 8,
             "base_lin_vel": 3, "base_ang_vel": 3, "pitch_roll": 2, "height": 1, "swing": 2}
    start = 0
    for name in names:
        sl = S[name]
        assert (sl.start, sl.stop) == (start, start + sizes[name])
        start = sl.stop
    assert start == sensing.STATE_SIZE == 51


def test_observation_size(env) -> None:
    depth = env.cfg.depth
    assert env.observation_size == {OBS_STATE: (51,), OBS_DEPTH: (depth.height, depth.width, 1)}
    assert (depth.height, depth.width) == (48, 48)
    assert env.action_size == 12


@pytest.mark.parametrize("seed", range(4))
def test_quat_to_rpy_inverts_zyx_euler(seed: int) -> None:
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
    q = quat_from_rpy(roll, pitch, yaw)
    np.testing.assert_allclose(sensing.quat_to_rpy(jnp.asarray(q)), [roll, pitch, yaw], atol=1e-5)
    np.testing.assert_allclose(sensing.yaw_rotation(jnp.float32(yaw)), rz(yaw), atol=1e-6)


def _joint_index(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """qpos / qvel addresses of the 12 hinges, in JOINT_NAMES order, straight from MuJoCo."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    return model.jnt_qposadr[ids], model.jnt_dofadr[ids]


def _hand_set_state(env, start, planted: bool):
    """A base at the spawn with the module's pose/velocities; right foot flat on the ground
    (4 mm into it) if `planted`, else both feet at least 5 cm up. Returns (state, set values)."""
    model, r = env.mj_model, env.robot
    qadr, vadr = _joint_index(model)
    j = {n: i for i, n in enumerate(JOINT_NAMES)}
    ang = np.zeros(12)
    # Right foot level: hip roll undoes the base roll, the pitch chain undoes the base pitch.
    ang[j["right_hip_roll"]] = -ROLL
    ang[j["right_hip_pitch"]], ang[j["right_knee"]] = -0.3, 0.6
    ang[j["right_ankle_pitch"]] = -PITCH + 0.3 - 0.6
    ang[[j["left_hip_yaw"], j["left_hip_roll"], j["left_hip_pitch"], j["left_knee"],
         j["left_ankle_pitch"], j["left_ankle_roll"]]] = [0.1, 0.05, -0.8, 1.2, -0.3, 0.05]
    joint_vel = np.zeros(12)
    joint_vel[6:] = [0.5, -0.4, 1.0, -1.5, 0.8, 0.3]  # the lifted left leg moves
    if not planted:
        joint_vel[:6] = [-0.2, 0.3, -0.6, 0.9, -0.5, 0.2]
    qpos = np.array(start.pipeline_state.qpos, np.float64)
    qpos[3:7] = quat_from_rpy(ROLL, PITCH, YAW)
    qpos[qadr] = ang
    ground = float(env.grid.height_at(qpos[0], qpos[1]))
    bottoms = sole_bottoms(model, qpos, r.sole_geoms)
    qpos[2] += ground - bottoms[:4].mean() + (-0.004 if planted else 0.05)
    bottoms = sole_bottoms(model, qpos, r.sole_geoms)
    if planted:
        np.testing.assert_allclose(bottoms[:4], ground - 0.004, atol=1e-6)
        assert bottoms[4:].min() > ground + 0.05
    else:
        assert bottoms.min() > ground + 0.04
    qvel = np.zeros(model.nv)
    qvel[0:3] = LIN_WORLD
    qvel[3:6] = quat_to_mat(qpos[3:7]).T @ ANG_WORLD  # free joint: angular velocity in body axes
    qvel[vadr] = joint_vel
    state = with_qpos_qvel(start, qpos, qvel)
    set_values = {"qpos": qpos, "joint_vel": joint_vel, "ground": ground}
    return state, set_values


def _check_common(env, rec, set_values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every slice but contacts and swing: against the stepped state and the set values."""
    model = env.mj_model
    qadr, vadr = _joint_index(model)
    obs, qpos, qvel = rec["obs"][0], rec["qpos"][0].astype(np.float64), rec["qvel"][0]
    assert obs.shape == (51,) and np.all(np.isfinite(obs))
    # Joint angles and velocities, by name.
    np.testing.assert_array_equal(obs[S["joint_pos"]], qpos[qadr].astype(np.float32))
    np.testing.assert_array_equal(obs[S["joint_vel"]], qvel[vadr])
    set_q = set_values["qpos"]
    np.testing.assert_allclose(obs[S["joint_pos"]], set_q[qadr], atol=0.03)
    # Base pose from the stepped quaternion (plain MuJoCo matrix, ZYX angles by hand).
    rot = quat_to_mat(qpos[3:7])
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    pitch = -np.arcsin(rot[2, 0])
    roll = np.arctan2(rot[2, 1], rot[2, 2])
    np.testing.assert_allclose(obs[S["pitch_roll"]], [pitch, roll], atol=1e-5)
    np.testing.assert_allclose(obs[S["pitch_roll"]], [PITCH, ROLL], atol=0.01)
    assert yaw == pytest.approx(YAW, abs=0.01)
    # Velocities in the heading frame: world axes turned by the base yaw.
    lin_h = rz(yaw).T @ qvel[0:3]
    ang_h = rz(yaw).T @ rot @ qvel[3:6]
    np.testing.assert_allclose(obs[S["base_lin_vel"]], lin_h, atol=1e-5)
    # The env rotates by the base frame of the last substep's forward pass (MJX fills xmat
    # before integrating), a lag of |w| dt / 2 rad.
    np.testing.assert_allclose(obs[S["base_ang_vel"]], ang_h, atol=3e-3)
    # Height above the terrain under the base (the terrain's own numpy lookup).
    ground = float(env.grid.height_at(qpos[0], qpos[1]))
    assert obs[S["height"]][0] == pytest.approx(qpos[2] - ground, abs=1e-5)
    return obs, lin_h, ang_h


def test_airborne_state_slices(env, start, rollout) -> None:
    state, set_values = _hand_set_state(env, start, planted=False)
    prev = np.array([1, 0, 1, 0, 0, 1, 0, 1], bool)
    state = with_env_info(state, contact=jnp.asarray(prev),
                          gait=start.info["env"].gait.replace(swing_left=jnp.bool_(False)))
    state = state.replace(info={**state.info, "env": state.info["env"].replace(
        levels=make_levels(1, guide=0.0, perturb=0.0))})
    _, rec = rollout(state, n=1)
    obs, _, _ = _check_common(env, rec, set_values)
    # In free flight one step changes the set values only by gravity, joint damping (which
    # takes up to 15 % off a light link's speed in 1/120 s) and a little coupling.
    np.testing.assert_allclose(obs[S["joint_vel"]], set_values["joint_vel"], rtol=0.2, atol=0.02)
    expected_lin = rz(YAW).T @ (LIN_WORLD - np.array([0, 0, 9.81 * DT]))
    np.testing.assert_allclose(obs[S["base_lin_vel"]], expected_lin, atol=2e-3)
    np.testing.assert_allclose(obs[S["base_ang_vel"]], rz(YAW).T @ ANG_WORLD, atol=0.03)
    # Spelled out for yaw 0.7: world x velocity splits into forward and rightward parts.
    assert obs[S["base_lin_vel"]][0] == pytest.approx(0.4 * np.cos(0.7) - 0.3 * np.sin(0.7),
                                                      abs=2e-3)
    assert obs[S["height"]][0] == pytest.approx(
        set_values["qpos"][2] + LIN_WORLD[2] * DT - set_values["ground"], abs=2e-3)
    # No sole touches; the previous contacts are the ones the state carried; right swings.
    np.testing.assert_array_equal(obs[S["contact"]], 0.0)
    np.testing.assert_array_equal(obs[S["prev_contact"]], prev.astype(np.float32))
    np.testing.assert_array_equal(obs[S["swing"]], [1.0, 0.0])
    assert not rec["swing_left"][0]


def test_planted_right_foot_lands_and_flips_swing(env, start, rollout) -> None:
    state, set_values = _hand_set_state(env, start, planted=True)
    # The right foot was swinging and lifted the step before; the left was down.
    prev = np.array([0, 0, 0, 0, 1, 1, 1, 1], bool)
    gait0 = start.info["env"].gait.replace(swing_left=jnp.bool_(False),
                                           since_touchdown=jnp.int32(30), index=jnp.int32(77))
    state = with_env_info(state, contact=jnp.asarray(prev), gait=gait0,
                          levels=make_levels(1, guide=0.0, perturb=0.0))
    final, rec = rollout(state, n=1)
    obs, _, _ = _check_common(env, rec, set_values)
    # Contacts now: the right foot's four soles down, the lifted left foot's four up.
    np.testing.assert_array_equal(obs[S["contact"]], [1, 1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(obs[S["prev_contact"]], prev.astype(np.float32))
    np.testing.assert_array_equal(rec["contact"][0], [1, 1, 1, 1, 0, 0, 0, 0])
    # Plain MuJoCo agrees on which soles touch the terrain.
    m, d = env.to_mujoco(final)
    touching = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
                for c in d.contact[: d.ncon] if c.dist < sensing.CONTACT_DISTANCE
                for g in c.geom if g != env.robot.terrain_geom}
    assert touching == set(SOLE_NAMES[:4])
    # The right swing foot landed: swing flips to the left foot, the target restarts at 0.
    np.testing.assert_array_equal(obs[S["swing"]], [0.0, 1.0])
    assert rec["swing_left"][0] and rec["gait_index"][0] == 0
    assert rec["metrics"]["reward/step"][0] > 0


def test_sole_contacts_match_geoms_by_id(env, start) -> None:
    """Contacts are matched to soles by geom id, whatever slot MJX put them in."""
    contact = start.pipeline_state._impl.contact
    sole = np.asarray(env.robot.sole_geoms)
    n = contact.dist.shape[0]
    geom = np.zeros((n, 2), np.int32)
    dist = np.full(n, 1.0, np.float32)
    geom[:, 0] = env.robot.terrain_geom
    geom[0, 1], dist[0] = sole[6], -0.002  # left back-left touching
    geom[1, 1], dist[1] = sole[1], 0.0005  # right front-right within the threshold
    geom[2, 1], dist[2] = sole[3], 0.01  # right back-right 1 cm away
    geom[3] = [sole[2], env.robot.terrain_geom]  # order of a pair does not matter
    dist[3] = -0.001
    fake = start.pipeline_state.replace(_impl=start.pipeline_state._impl.replace(
        contact=contact.replace(geom=jnp.asarray(geom), dist=jnp.asarray(dist))))
    got = np.asarray(sensing.sole_contacts(fake, jnp.asarray(sole)))
    np.testing.assert_array_equal(got, [0, 1, 1, 0, 0, 0, 1, 0])


def test_spawn_observation(env, start) -> None:
    """At spawn: standing on both feet at the nominal height, at rest, target row 0."""
    obs = np.asarray(start.obs["state"])
    np.testing.assert_allclose(obs[S["joint_pos"]], np.asarray(env.trajectory[0]), atol=1e-6)
    np.testing.assert_array_equal(obs[S["joint_vel"]], 0.0)
    np.testing.assert_array_equal(obs[S["base_lin_vel"]], 0.0)
    np.testing.assert_array_equal(obs[S["base_ang_vel"]], 0.0)
    np.testing.assert_allclose(obs[S["pitch_roll"]], 0.0, atol=1e-6)
    assert obs[S["height"]][0] == pytest.approx(env.nominal_height, abs=1e-5)
    np.testing.assert_array_equal(obs[S["swing"]], [0.0, 1.0])
    np.testing.assert_array_equal(obs[S["contact"]], obs[S["prev_contact"]])
    assert obs[S["contact"]][:4].sum() >= 2  # the planted right foot touches
    assert set(start.obs) == {OBS_STATE, OBS_DEPTH}
    image = np.asarray(start.obs[OBS_DEPTH])
    assert image.min() >= 0.0 and image.max() <= 1.0 and image.min() < 1.0
