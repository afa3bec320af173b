"""What the robot senses: foot contacts, base pose and velocity, and the 51-number state.

Frames: the base linear and angular velocities are expressed in the *heading frame*
(world axes turned by the base yaw: x forward along the base's heading, y left, z up), so
a policy sees the same numbers whichever way the path turns; pitch and roll are world-frame
angles (the paper: "all angles except joint angles are in the world frame").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx

from mjx_biped.robot import Robot

# The robot state rs_t, in the order of the paper and SPEC. Named once, used everywhere.
STATE_LAYOUT = (
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("contact", 8),
    ("prev_contact", 8),
    ("base_lin_vel", 3),
    ("base_ang_vel", 3),
    ("pitch_roll", 2),
    ("height", 1),
    ("swing", 2),
)


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, size in STATE_LAYOUT:
        out[name] = slice(start, start + size)
        start += size
    return out


STATE_SLICES: dict[str, slice] = _slices()
STATE_SIZE = sum(size for _, size in STATE_LAYOUT)
assert STATE_SIZE == 51

CONTACT_DISTANCE = 1e-3  # m: a sole sphere within this of the terrain counts as touching


def sole_contacts(data: mjx.Data, sole_geoms: jax.Array) -> jax.Array:
    """(8,) bool: each sole sphere touching the terrain (right foot's four, then left's).

    With `max_contact_points` MJX keeps only the most penetrating contacts, so which geoms a
    contact slot holds changes from step to step: match slots to soles by their geom ids.
    """
    contact = data._impl.contact
    touching = contact.dist < CONTACT_DISTANCE  # (ncon,)
    geom = contact.geom  # (ncon, 2)
    is_sole = (geom[:, :1] == sole_geoms[None]) | (geom[:, 1:] == sole_geoms[None])  # (ncon, 8)
    return jnp.any(is_sole & touching[:, None], axis=0)


def geometric_contacts(sole_xyz: jax.Array, ground: jax.Array, radius: float) -> jax.Array:
    """(8,) bool from geometry alone: each sole sphere's bottom within CONTACT_DISTANCE of the
    terrain height under it (used at spawn, before any collision pass has run)."""
    return sole_xyz[:, 2] - radius - ground < CONTACT_DISTANCE


def quat_to_rpy(q: jax.Array) -> jax.Array:
    """Roll, pitch, yaw (ZYX Euler, rad) of a wxyz unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def yaw_rotation(yaw: jax.Array) -> jax.Array:
    """3x3 rotation about world z."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.array([[c, -s, zero], [s, c, zero], [zero, zero, one]])


def base_pose(data: mjx.Data, robot: Robot) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Base position (3,), rotation matrix (3, 3) and roll/pitch/yaw (3,)."""
    q = data.qpos[robot.root_qpos + 3: robot.root_qpos + 7]
    pos = data.qpos[robot.root_qpos: robot.root_qpos + 3]
    return pos, data.xmat[robot.base_body], quat_to_rpy(q)


def base_velocity_world(data: mjx.Data, robot: Robot) -> tuple[jax.Array, jax.Array]:
    """Base linear and angular velocity in world axes.

    MuJoCo's free joint stores the linear velocity in world axes and the angular velocity
    in the body's own axes.
    """
    lin = data.qvel[robot.root_qvel: robot.root_qvel + 3]
    ang_local = data.qvel[robot.root_qvel + 3: robot.root_qvel + 6]
    return lin, data.xmat[robot.base_body] @ ang_local


def robot_state(data: mjx.Data, robot: Robot, contact: jax.Array, prev_contact: jax.Array,
                height: jax.Array, swing: jax.Array) -> jax.Array:
    """The 51-number robot state rs_t (STATE_LAYOUT order), unnormalised."""
    _, _, rpy = base_pose(data, robot)
    lin, ang = base_velocity_world(data, robot)
    to_heading = yaw_rotation(rpy[2]).T
    parts = {
        "joint_pos": data.qpos[robot.joint_qpos],
        "joint_vel": data.qvel[robot.joint_qvel],
        "contact": contact.astype(jnp.float32),
        "prev_contact": prev_contact.astype(jnp.float32),
        "base_lin_vel": to_heading @ lin,
        "base_ang_vel": to_heading @ ang,
        "pitch_roll": jnp.stack([rpy[1], rpy[0]]),
        "height": jnp.reshape(height, (1,)),
        "swing": swing,
    }
    return jnp.concatenate([parts[name] for name, _ in STATE_LAYOUT])
