"""What the robot senses: foot contacts, base pose and velocity, and the 51-number state.

Frames: the base linear and angular velocities are expressed in the *heading frame*
(world axes turned by the base yaw: x forward along the base's heading, y left, z up), so
a policy sees the same numbers whichever way the path turns; pitch and roll are world-frame
angles (the paper: "all angles except joint angles are in the world frame").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mjx_biped.config import DepthConfig
from mjx_biped.paths import ground_height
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


# --------------------------------------------------------------------------------------
# The depth camera: one ray per pixel, a ray march over the heightfield (mjx.ray does not
# intersect heightfields) and mjx.ray against the robot's own geoms; each pixel takes the
# nearer hit. Values are distances along the ray mapped from [near, far] to [0, 1].


def camera_directions(cfg: DepthConfig) -> np.ndarray:
    """(H*W, 3) unit ray directions in the gimbal frame (x along the heading, z up).

    Row 0 is the top of the image (farthest ground), column 0 its left edge.
    """
    tan_h = np.tan(np.radians(cfg.hfov_deg) / 2)
    tan_v = np.tan(np.radians(cfg.vfov_deg) / 2)
    u = (np.arange(cfg.width) + 0.5) / cfg.width * 2 - 1  # -1 left .. 1 right
    v = (np.arange(cfg.height) + 0.5) / cfg.height * 2 - 1  # -1 top .. 1 bottom
    uu, vv = np.meshgrid(u, v)  # (H, W)
    # Camera frame: forward f, left l, up w; a pixel's ray is f - u tan_h l - v tan_v w.
    pitch = np.radians(cfg.pitch_deg)
    forward = np.array([np.cos(pitch), 0.0, -np.sin(pitch)])
    left = np.array([0.0, 1.0, 0.0])
    up = np.array([np.sin(pitch), 0.0, np.cos(pitch)])
    dirs = (forward[None, None] - (uu * tan_h)[..., None] * left
            - (vv * tan_v)[..., None] * up)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return dirs.reshape(-1, 3).astype(np.float32)


def depth_rays(cfg: DepthConfig, directions: jax.Array, base_pos: jax.Array,
               base_yaw: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World-frame ray origin (3,) and unit directions (H*W, 3) for a base pose."""
    rot = yaw_rotation(base_yaw)
    origin = base_pos + rot @ jnp.asarray(cfg.offset, jnp.float32)
    return origin, directions @ rot.T


def march_heightfield(heights: jax.Array, cell: float, grid_origin: jax.Array,
                      origin: jax.Array, dirs: jax.Array, near: float, far: float,
                      samples: int) -> jax.Array:
    """Distance along each ray to the heightfield surface (far where none within range).

    Samples the ray at `samples` evenly spaced distances from near to far, finds the first
    sample below the surface and refines the crossing by two secant steps on the height
    difference (the surface is piecewise planar, so this lands well under a cell).
    A ray already under the surface at `near` reads near.
    """
    step = (far - near) / (samples - 1)

    def gap(t: jax.Array) -> jax.Array:  # ray height above the surface at distance t
        p = origin + t[:, None] * dirs
        return p[:, 2] - ground_height(heights, cell, grid_origin, p[:, :2])

    n = dirs.shape[0]

    def body(k, carry):
        hit, t_lo, g_lo, t_hi, g_hi = carry
        t = near + k * step
        g = gap(jnp.full((n,), t))
        first = (~hit) & (g <= 0)
        t_lo = jnp.where(hit | first, t_lo, t)
        g_lo = jnp.where(hit | first, g_lo, g)
        t_hi = jnp.where(first, t, t_hi)
        g_hi = jnp.where(first, g, g_hi)
        return hit | first, t_lo, g_lo, t_hi, g_hi

    init = (jnp.zeros(n, bool), jnp.full(n, near), gap(jnp.full((n,), near)),
            jnp.full(n, far), jnp.zeros(n))
    inside = init[2] <= 0
    hit, t_lo, g_lo, t_hi, g_hi = jax.lax.fori_loop(1, samples, body, init)
    # Two secant refinements inside the bracketing interval [t_lo, t_hi].
    for _ in range(2):
        t_mid = t_lo + (t_hi - t_lo) * g_lo / jnp.maximum(g_lo - g_hi, 1e-9)
        g_mid = gap(t_mid)
        below = g_mid <= 0
        t_hi, g_hi = jnp.where(below, t_mid, t_hi), jnp.where(below, g_mid, g_hi)
        t_lo, g_lo = jnp.where(below, t_lo, t_mid), jnp.where(below, g_lo, g_mid)
    t_hit = t_lo + (t_hi - t_lo) * g_lo / jnp.maximum(g_lo - g_hi, 1e-9)
    return jnp.where(inside, near, jnp.where(hit, t_hit, far))


def robot_ray_distances(model: mjx.Model, data: mjx.Data, origin: jax.Array, dirs: jax.Array
                        ) -> jax.Array:
    """Distance along each ray to the robot's own geoms (inf where none is hit).

    `flg_static=False` leaves out world geoms (the terrain), so only the robot is tested.
    """
    dist, _ = jax.vmap(lambda d: mjx.ray(model, data, origin, d, flg_static=False))(dirs)
    return jnp.where(dist < 0, jnp.inf, dist)


def depth_image(cfg: DepthConfig, model: mjx.Model, data: mjx.Data, directions: jax.Array,
                heights: jax.Array, cell: float, grid_origin: jax.Array, robot: Robot
                ) -> jax.Array:
    """The (H, W, 1) depth image in [0, 1] for one env's state."""
    pos, _, rpy = base_pose(data, robot)
    origin, dirs = depth_rays(cfg, directions, pos, rpy[2])
    t_terrain = march_heightfield(heights, cell, grid_origin, origin, dirs, cfg.near, cfg.far,
                                  cfg.march_samples)
    t = jnp.minimum(t_terrain, robot_ray_distances(model, data, origin, dirs))
    value = (jnp.clip(t, cfg.near, cfg.far) - cfg.near) / (cfg.far - cfg.near)
    return value.reshape(cfg.height, cfg.width, 1)
