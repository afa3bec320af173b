"""The target walk: two segments, the touchdown link, and a kinematic replay at 1 m/s."""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_biped import gait
from mjx_biped.config import GaitConfig
from mjx_biped.robot import JOINT_NAMES, model_dir, resolve

CFG = GaitConfig()
HZ = 120.0
N_SEG = round(CFG.step_time * HZ)  # 60 rows per segment


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(model_dir() / "scene.xml"))


@pytest.fixture(scope="module")
def table(model: mujoco.MjModel) -> np.ndarray:
    return gait.make_trajectory(CFG, resolve(model), HZ)


def col(name: str) -> int:
    return JOINT_NAMES.index(name)


def test_table_has_two_mirrored_segments(table: np.ndarray, model: mujoco.MjModel) -> None:
    assert table.shape == (2 * N_SEG, 12)
    right_seg, left_seg = table[:N_SEG], table[N_SEG:]
    # LEFT segment is RIGHT with the legs swapped.
    np.testing.assert_allclose(left_seg[:, 6:], right_seg[:, :6], atol=1e-6)
    np.testing.assert_allclose(left_seg[:, :6], right_seg[:, 6:], atol=1e-6)
    # Sagittal only: yaw and roll joints stay at zero.
    for side in ("right", "left"):
        for j in ("hip_yaw", "hip_roll", "ankle_roll"):
            np.testing.assert_array_equal(table[:, col(f"{side}_{j}")], 0.0)
        # Sole kept flat: hip + knee + ankle pitch = 0.
        s = (table[:, col(f"{side}_hip_pitch")] + table[:, col(f"{side}_knee")]
             + table[:, col(f"{side}_ankle_pitch")])
        np.testing.assert_allclose(s, 0.0, atol=1e-5)
    # Every row within the joint limits, and the table wraps without a jump.
    rb = resolve(model)
    assert np.all(table >= rb.joint_range[:, 0]) and np.all(table <= rb.joint_range[:, 1])
    steps = np.abs(np.diff(np.concatenate([table, table[:1]]), axis=0))
    assert steps.max() < 0.1  # rad per 1/120 s


def test_leg_ik_reaches_its_targets() -> None:
    x = np.array([0.2, -0.1, 0.0, 0.25])
    z = np.array([-0.7, -0.72, -0.78, -0.6])
    hip, knee, ankle = gait.leg_ik(x, z, 0.4, 0.4)
    # Forward kinematics in the sagittal plane: pitch about +y turns -z towards -x.
    kx = -0.4 * np.sin(hip)
    kz = -0.4 * np.cos(hip)
    ax = kx - 0.4 * np.sin(hip + knee)
    az = kz - 0.4 * np.cos(hip + knee)
    np.testing.assert_allclose(ax, x, atol=1e-9)
    np.testing.assert_allclose(az, z, atol=1e-9)
    assert np.all(knee > 0)
    np.testing.assert_allclose(hip + knee + ankle, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="out of reach"):
        gait.leg_ik(np.array([0.5]), np.array([-0.7]), 0.4, 0.4)


def state(index: int, swing_left: bool, since: int = 100) -> gait.GaitState:
    return gait.GaitState(index=jnp.int32(index), swing_left=jnp.bool_(swing_left),
                          since_touchdown=jnp.int32(since), last_step=jnp.zeros(2))


def contacts(right: bool, left: bool) -> jnp.ndarray:
    return jnp.array([[right] * 4, [left] * 4])


N_ROWS = 2 * N_SEG


def test_initial_state_opens_the_right_segment() -> None:
    s = gait.initial_state()
    assert int(s.index) == 0 and bool(s.swing_left)
    np.testing.assert_array_equal(gait.swing_indicators(s), [0.0, 1.0])
    np.testing.assert_array_equal(gait.swing_indicators(state(0, False)), [1.0, 0.0])


def test_touchdown_detects_the_swing_foot_landing() -> None:
    s = state(17, swing_left=True)
    # Left (swing) foot lands: one sole is enough.
    now = jnp.array([[True] * 4, [False, True, False, False]])
    assert bool(gait.touchdown(s, now, contacts(True, False), 10))
    # Already touching before: not a new landing.
    assert not bool(gait.touchdown(s, contacts(True, True), contacts(True, True), 10))
    # The stance foot touching again is not a landing of the swing foot.
    assert not bool(gait.touchdown(s, contacts(True, False), contacts(False, False), 10))
    # Right swing foot.
    s_r = state(80, swing_left=False)
    assert bool(gait.touchdown(s_r, contacts(True, True), contacts(False, True), 10))
    assert not bool(gait.touchdown(s_r, contacts(False, True), contacts(False, True), 10))


def test_touchdown_ignores_chatter_sooner_than_min_swing() -> None:
    now, before = contacts(True, True), contacts(True, False)
    for since in range(12):
        landed = bool(gait.touchdown(state(5, True, since), now, before, 12))
        assert not landed, since
    assert bool(gait.touchdown(state(5, True, 12), now, before, 12))
    assert bool(gait.touchdown(state(5, True, 40), now, before, 12))


def test_link_restarts_at_the_landing_foots_segment() -> None:
    # Left swing foot lands: target restarts at the LEFT segment, right foot now swings.
    s = gait.advance(state(37, swing_left=True), jnp.bool_(True), jnp.float32(0.48), N_ROWS, True)
    assert int(s.index) == N_SEG and not bool(s.swing_left)
    assert int(s.since_touchdown) == 0
    np.testing.assert_allclose(s.last_step, [0.0, 0.48])
    # Right swing foot lands, anywhere in the table (here late in LEFT): back to row 0.
    s = gait.advance(state(N_SEG + 52, swing_left=False), jnp.bool_(True), jnp.float32(0.52),
                     N_ROWS, True)
    assert int(s.index) == 0 and bool(s.swing_left)
    np.testing.assert_allclose(s.last_step, [0.52, 0.0])
    # No landing: one row forward, wrapping at the end, swing foot unchanged.
    s = gait.advance(state(N_ROWS - 1, True, since=7), jnp.bool_(False), jnp.float32(9.0),
                     N_ROWS, True)
    assert int(s.index) == 0 and bool(s.swing_left) and int(s.since_touchdown) == 8
    np.testing.assert_array_equal(s.last_step, [0.0, 0.0])


def test_without_link_the_index_only_advances() -> None:
    s = state(37, swing_left=True)
    for k in range(1, 3 * N_ROWS):
        landed = jnp.bool_(k % 45 == 0)
        prev_swing = bool(s.swing_left)
        s = gait.advance(s, landed, jnp.float32(0.5), N_ROWS, False)
        assert int(s.index) == (37 + k) % N_ROWS
        # The swing foot still flips on a landing (the indicators stay true to the robot).
        assert bool(s.swing_left) == (prev_swing != bool(landed))


def test_kinematic_replay_walks_at_1_m_per_s(model: mujoco.MjModel, table: np.ndarray) -> None:
    """Play the table on a base moving at 1 m/s: stance soles stay put, swing soles lift."""
    rb = resolve(model)
    d = mujoco.MjData(model)
    base_z = CFG.hip_height + rb.hip_below_base
    soles = []
    for i, row in enumerate(np.concatenate([table, table])):  # two strides, four steps
        d.qpos[:] = 0.0
        d.qpos[0:3] = [i / HZ * 1.0, 0.0, base_z]
        d.qpos[3] = 1.0
        d.qpos[rb.joint_qpos] = row
        mujoco.mj_kinematics(model, d)
        soles.append(d.geom_xpos[rb.sole_geoms].copy())
    soles = np.asarray(soles).reshape(-1, 2, 4, 3)  # time, foot (right, left), corner, xyz
    bottom = soles[..., 2] - rb.sole_radius  # (T, 2, 4)
    foot_x = soles[..., 0].mean(axis=2)  # (T, 2)
    heights = bottom.min(axis=2)  # (T, 2)
    for k in range(4):  # each step: RIGHT, LEFT, RIGHT, LEFT segment
        rows = slice(k * N_SEG, (k + 1) * N_SEG)
        stance, swing = (0, 1) if k % 2 == 0 else (1, 0)
        # Stance foot: flat on the ground, not sliding along x.
        np.testing.assert_allclose(bottom[rows, stance], 0.0, atol=2e-3)
        assert np.ptp(foot_x[rows, stance]) < 0.01
        # Swing foot: clear of the ground inside the step, foot_lift up at mid-swing.
        inner = slice(k * N_SEG + 3, (k + 1) * N_SEG - 3)
        assert heights[inner, swing].min() > 0.005
        mid = k * N_SEG + N_SEG // 2
        assert heights[mid, swing] == pytest.approx(CFG.foot_lift, abs=0.01)
        assert heights[rows, swing].max() == pytest.approx(CFG.foot_lift, abs=0.01)
        # It travels one stride (two step lengths) forward during its swing.
        travel = foot_x[(k + 1) * N_SEG - 1, swing] - foot_x[k * N_SEG, swing]
        assert travel == pytest.approx(2 * CFG.step_length, abs=0.02)
    # Step length at each impact (segment start): landing foot leads the other by ~0.5 m,
    # which at 0.5 s a step is the 1 m/s the base moves at.
    for k in range(4):
        lead, trail = (0, 1) if k % 2 == 0 else (1, 0)
        t = k * N_SEG
        assert foot_x[t, lead] - foot_x[t, trail] == pytest.approx(CFG.step_length, abs=0.01)
    assert CFG.step_length / CFG.step_time == pytest.approx(1.0)
    # Alternating contacts: exactly one foot down in mid-step, right then left.
    down = heights < 0.003
    for k in range(4):
        mid = k * N_SEG + N_SEG // 2
        assert down[mid].tolist() == ([True, False] if k % 2 == 0 else [False, True])
