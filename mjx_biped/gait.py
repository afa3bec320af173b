"""The hand-designed target walk ("simple target policy") and its link to foot contacts.

The trajectory is a table of 12 joint positions per control step, in two segments of one
step each. Segment RIGHT starts at the right foot's impact (right foot in front, on the
ground; the left foot swings forward); segment LEFT mirrors it. It is designed kinematically
(physics off): in the sagittal plane the stance ankle slides back under the hip at the walk
speed while the swing ankle moves forward on a raised arc, both solved by two-link inverse
kinematics, with the ankle pitched to keep the sole parallel to the ground.

The link (paper, "Simple Target Policy"): whenever the robot's swing foot touches down, the
target restarts at the first row of that foot's segment. Without the link ("no link"
ablation) the index only advances, one row per control step, from where it started.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_biped.config import GaitConfig
from mjx_biped.robot import JOINTS_PER_LEG, Robot

RIGHT, LEFT = 0, 1
_HIP_PITCH = JOINTS_PER_LEG.index("hip_pitch")
_KNEE = JOINTS_PER_LEG.index("knee")
_ANKLE_PITCH = JOINTS_PER_LEG.index("ankle_pitch")


def check_gait(cfg: GaitConfig, control_hz: float) -> None:
    """Raise ValueError, naming the keys and what is valid, for a walk that cannot be tabled.

    The stride's reach needs the robot's legs: env.check_robot builds the table to check it.
    """
    problems = []
    if control_hz > 0 and np.isfinite(control_hz):  # sim.control_hz is checked on its own
        # Two rows at least: a one-row segment has no swing (its phase never leaves 0).
        if not (np.isfinite(cfg.step_time) and round(cfg.step_time * control_hz) >= 2):
            problems.append(f"gait.step_time must give at least 2 control steps a step "
                            f"(>= {1.5 / control_hz:.4g} s at {control_hz:g} Hz), "
                            f"got {cfg.step_time}")
    for key in ("step_length", "foot_lift"):
        value = getattr(cfg, key)
        if not (np.isfinite(value) and value >= 0):
            problems.append(f"gait.{key} must be >= 0 m, got {value}")
    if not (np.isfinite(cfg.hip_height) and cfg.hip_height > 0):
        problems.append(f"gait.hip_height must be > 0 m, got {cfg.hip_height}")
    if problems:
        raise ValueError("; ".join(problems))


def leg_ik(x: np.ndarray, z: np.ndarray, thigh: float, shank: float) -> tuple[np.ndarray, ...]:
    """Hip pitch, knee and ankle pitch (rad) that put the ankle at (x, z) from the hip, sole flat.

    Pitch is about +y, so a leg pointing forward has a negative hip angle and a flexed knee a
    positive one. Raises if a point is out of reach (the gait config asks too long a stride).
    """
    dist = np.hypot(x, z)
    if np.any(dist >= thigh + shank):
        raise ValueError(
            f"target walk out of reach: hip-ankle distance up to {dist.max():.3f} m, leg "
            f"{thigh + shank:.3f} m; lower gait.hip_height or shorten gait.step_length"
        )
    cos_knee = (dist**2 - thigh**2 - shank**2) / (2 * thigh * shank)
    knee = np.arccos(np.clip(cos_knee, -1.0, 1.0))
    # Direction (-sin a, -cos a) of the hip->ankle line, less the thigh/line angle.
    line = np.arctan2(-x, -z)
    hip = line - np.arctan2(shank * np.sin(knee), thigh + shank * np.cos(knee))
    ankle = -(hip + knee)
    return hip, knee, ankle


def make_trajectory(cfg: GaitConfig, robot: Robot, control_hz: float) -> np.ndarray:
    """The target table, shape (2 * steps_per_segment, 12): RIGHT segment rows, then LEFT."""
    n = int(round(cfg.step_time * control_hz))
    s = np.arange(n) / n  # phase within a step, 0 at the impact that opens the segment
    half = cfg.step_length / 2
    z0 = -(cfg.hip_height - robot.ankle_height)
    # Stance ankle slides from front to back under the hip at the walk speed.
    stance_x = half - cfg.step_length * s
    stance_z = np.full(n, z0)
    # Swing ankle travels back->front with zero speed at both ends, lifted on a half sine.
    swing_x = -half + cfg.step_length * (1 - np.cos(np.pi * s)) / 2
    swing_z = z0 + cfg.foot_lift * np.sin(np.pi * s)
    stance = leg_ik(stance_x, stance_z, robot.thigh_length, robot.shank_length)
    swing = leg_ik(swing_x, swing_z, robot.thigh_length, robot.shank_length)

    def leg_rows(angles: tuple[np.ndarray, ...]) -> np.ndarray:
        rows = np.zeros((n, len(JOINTS_PER_LEG)))
        rows[:, _HIP_PITCH], rows[:, _KNEE], rows[:, _ANKLE_PITCH] = angles
        return rows

    right_seg = np.concatenate([leg_rows(stance), leg_rows(swing)], axis=1)  # right stance
    left_seg = np.concatenate([leg_rows(swing), leg_rows(stance)], axis=1)  # left stance
    return np.concatenate([right_seg, left_seg], axis=0).astype(np.float32)


@struct.dataclass
class GaitState:
    """Per-env target-walk bookkeeping (part of the env state)."""

    index: jax.Array  # int32, row of the target table
    swing_left: jax.Array  # bool, True while the left foot is the swing foot
    since_touchdown: jax.Array  # int32, control steps since the last swing-foot landing
    last_step: jax.Array  # (2,) m, last right and left step lengths along the path


def initial_state() -> GaitState:
    """At spawn the target opens the RIGHT segment: right foot planted in front, left swings."""
    return GaitState(
        index=jnp.int32(0),
        swing_left=jnp.bool_(True),
        since_touchdown=jnp.int32(0),
        last_step=jnp.zeros(2, jnp.float32),
    )


def touchdown(state: GaitState, foot_contact: jax.Array, prev_contact: jax.Array,
              min_swing_steps: int) -> jax.Array:
    """True when the swing foot lands now: any of its soles touches, none touched before.

    `foot_contact`, `prev_contact`: (2, 4) bool, right foot then left. A landing sooner than
    `min_swing_steps` after the previous one is contact chatter of the foot just lifted.
    """
    swing = state.swing_left.astype(jnp.int32)
    now = jnp.any(foot_contact[swing])
    before = jnp.any(prev_contact[swing])
    return now & ~before & (state.since_touchdown >= min_swing_steps)


def advance(state: GaitState, landed: jax.Array, step_length: jax.Array, n_rows: int,
            link: bool) -> GaitState:
    """One control step of the target: advance a row; on a landing flip the swing foot.

    With `link`, a landing of foot X restarts the table at the first row of X's segment.
    `step_length`: the landing foot's lead over the other foot along the path (m).
    """
    n_seg = n_rows // 2
    landed_foot = state.swing_left.astype(jnp.int32)  # the swing foot is the one that landed
    next_index = (state.index + 1) % n_rows
    if link:
        next_index = jnp.where(landed, landed_foot * n_seg, next_index)
    last_step = jnp.where(landed, state.last_step.at[landed_foot].set(step_length),
                          state.last_step)
    return GaitState(
        index=next_index.astype(jnp.int32),
        swing_left=jnp.where(landed, ~state.swing_left, state.swing_left),
        since_touchdown=jnp.where(landed, 0, state.since_touchdown + 1).astype(jnp.int32),
        last_step=last_step,
    )


def swing_indicators(state: GaitState) -> jax.Array:
    """(s_right, s_left) as floats: 1 for the swing foot."""
    left = state.swing_left.astype(jnp.float32)
    return jnp.stack([1.0 - left, left])
