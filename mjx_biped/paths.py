"""Path and heightfield geometry in JAX, for the jitted env step.

The terrain generators (terrain.py, numpy) produce each sample's centreline as a padded
polyline; these functions project the robot onto it (distance travelled, lateral offset,
heading) and look up the walking-surface height under a point.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def project(path: jax.Array, cum: jax.Array, xy: jax.Array) -> tuple[jax.Array, ...]:
    """Project a point onto a polyline.

    path: (P, 2) points (padding repeats the last point); cum: (P,) arc length at each point;
    xy: (2,). Returns (progress along the path in m, signed lateral offset in m, left positive,
    heading of the nearest segment in rad).
    """
    a, b = path[:-1], path[1:]
    seg = b - a
    seg_len2 = jnp.sum(seg**2, axis=-1)
    valid = seg_len2 > 1e-12  # padding segments have zero length
    t = jnp.clip(jnp.sum((xy - a) * seg, axis=-1) / jnp.where(valid, seg_len2, 1.0), 0.0, 1.0)
    foot = a + t[:, None] * seg
    dist2 = jnp.where(valid, jnp.sum((xy - foot) ** 2, axis=-1), jnp.inf)
    i = jnp.argmin(dist2)
    seg_len = jnp.sqrt(jnp.where(valid[i], seg_len2[i], 1.0))
    # Interpolate the stored arc lengths (not cum[i] + t |seg| in float32), so the end of
    # the path projects to exactly cum[-1] == the path length and success can fire there.
    progress = cum[i] + t[i] * (cum[i + 1] - cum[i])
    d = seg[i] / seg_len
    rel = xy - a[i]
    lateral = d[0] * rel[1] - d[1] * rel[0]
    heading = jnp.arctan2(d[1], d[0])
    return progress, lateral, heading


MAX_SPAWN_LATERAL = 0.2  # m: the feet stay on the narrowest walkway (the flat path, 0.9 m at d12)
MAX_SPAWN_YAW = 0.5  # rad: the robot still faces along its path


def check_spawn_jitter(lateral: float, yaw: float) -> None:
    """Raise ValueError, naming the keys and what is valid, for spawn ranges out of range."""
    if not (np.isfinite(lateral) and 0.0 <= lateral <= MAX_SPAWN_LATERAL
            and np.isfinite(yaw) and 0.0 <= yaw <= MAX_SPAWN_YAW):
        raise ValueError(f"spawn_lateral must be in 0..{MAX_SPAWN_LATERAL:g} m and spawn_yaw in "
                         f"0..{MAX_SPAWN_YAW:g} rad, got {lateral} and {yaw}")


def jitter_pose(key: jax.Array, pose: jax.Array, lateral: float, yaw: float) -> jax.Array:
    """A spawn pose (x, y, yaw) moved sideways by U(-lateral, lateral) m, across its own
    heading, and turned by U(-yaw, yaw) rad. Zero ranges give the pose back unchanged."""
    k_side, k_yaw = jax.random.split(key)
    side = lateral * jax.random.uniform(k_side, (), minval=-1.0, maxval=1.0)
    turn = yaw * jax.random.uniform(k_yaw, (), minval=-1.0, maxval=1.0)
    heading = pose[2]
    return jnp.stack([pose[0] - side * jnp.sin(heading), pose[1] + side * jnp.cos(heading),
                      heading + turn])


def point_at(path: jax.Array, cum: jax.Array, s: jax.Array) -> jax.Array:
    """The point(s) of a polyline at arc length(s) `s` (...,): (..., 2).

    path: (P, 2) points (padding repeats the last point); cum: (P,) arc length at each point.
    Before the start it is the start. Past the end the line goes on along its last segment:
    the path command's points ahead then look, near the end, like anywhere else on a
    straight (every path ends in a straight run-out), instead of collapsing onto the end
    point, states that only ever precede a success and that PPO's value never learns
    (RESULTS.md, the path command on the CPU).
    """
    length = cum[-1]
    s = jnp.maximum(s, 0.0)
    inside = jnp.minimum(s, length)
    # The segment holding s: the last point with cum <= s (padding segments have zero length
    # and are never chosen before the end, where both ends coincide).
    i = jnp.clip(jnp.searchsorted(cum, inside, side="right") - 1, 0, cum.shape[0] - 2)
    span = cum[i + 1] - cum[i]
    t = jnp.where(span > 1e-9, (inside - cum[i]) / jnp.where(span > 1e-9, span, 1.0), 0.0)
    point = path[i] + t[..., None] * (path[i + 1] - path[i])
    seg = path[1:] - path[:-1]
    seg_len = jnp.sqrt(jnp.sum(seg**2, axis=-1))
    last = seg.shape[0] - 1 - jnp.argmax(seg_len[::-1] > 1e-9)  # the last real segment
    direction = seg[last] / jnp.maximum(seg_len[last], 1e-9)
    return point + (s - inside)[..., None] * direction


def ground_height(heights: jax.Array, cell: float, origin: jax.Array, xy: jax.Array) -> jax.Array:
    """Height of the heightfield surface at world point(s) xy (..., 2); clamped at the edges.

    Interpolates on MuJoCo's own triangulation of a heightfield (each cell split along the
    diagonal from its (x0, y0) to its (x1, y1) corner), so the value is the surface the sole
    spheres collide with and `mj_ray` hits, not a bilinear approximation of it.
    """
    g = (xy - origin) / cell
    nx, ny = heights.shape
    g = jnp.clip(g, 0.0, jnp.array([nx - 1.0, ny - 1.0]) - 1e-4)
    i0 = jnp.floor(g).astype(jnp.int32)
    f = g - i0
    ix, iy = i0[..., 0], i0[..., 1]
    h00 = heights[ix, iy]
    h10 = heights[ix + 1, iy]
    h01 = heights[ix, iy + 1]
    h11 = heights[ix + 1, iy + 1]
    fx, fy = f[..., 0], f[..., 1]
    lower = h00 + fx * (h10 - h00) + fy * (h11 - h10)  # triangle (0,0) (1,0) (1,1)
    upper = h00 + fy * (h01 - h00) + fx * (h11 - h01)  # triangle (0,0) (0,1) (1,1)
    return jnp.where(fx >= fy, lower, upper)


def wrap_angle(a: jax.Array) -> jax.Array:
    """Angle wrapped to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi
