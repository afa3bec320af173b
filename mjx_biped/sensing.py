"""What the robot senses: foot contacts, base pose and velocity, and the 51-number state.

Frames: the base linear and angular velocities are expressed in the *heading frame*
(world axes turned by the base yaw: x forward along the base's heading, y left, z up), so
a policy sees the same numbers whichever way the path turns; pitch and roll are world-frame
angles (the paper: "all angles except joint angles are in the world frame").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_biped.config import DepthConfig, PathObsConfig
from mjx_biped.paths import ground_height, point_at
from mjx_biped.robot import Robot
from mjx_biped.terrain import CELL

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


EDGE_DROP = 0.05  # m: the surface under a sole corner this far below a touching one's is an edge


def corners_over_edge(under: jax.Array, touching: jax.Array, drop: float = EDGE_DROP
                      ) -> jax.Array:
    """(..., 4) bool: each sole corner of a foot hanging over an edge, from the terrain
    height under each corner's centre (..., 4) and which corners touch (..., 4) bool.

    A corner is over an edge when the surface under it lies more than `drop` below the
    surface under the foot's highest touching corner: a toe past a stone's far edge, a heel
    short of its near one, a side over a pit or a stair's riser. A foot that touches nothing
    hangs over nothing. Heights only, not the corners' own: a heel lifted on flat ground at
    push-off is not over an edge.
    """
    support = jnp.max(jnp.where(touching, under, -jnp.inf), axis=-1, keepdims=True)
    return jnp.any(touching, axis=-1, keepdims=True) & (support - under > drop)


def probe_world(data: mjx.Data, geoms: jax.Array, local: jax.Array) -> jax.Array:
    """(P, 3) world positions of points fixed in geoms (robot.probe_points)."""
    return data.geom_xpos[geoms] + jnp.einsum("pij,pj->pi", data.geom_xmat[geoms], local)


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


def path_ahead(path: jax.Array, cum: jax.Array, progress: jax.Array, base_xy: jax.Array,
               base_yaw: jax.Array, lookahead: jax.Array) -> jax.Array:
    """The path's centreline points `lookahead` metres past the robot's progress, as (x, y)
    in the heading frame relative to the base (x forward, y left), flattened: (2 K,).

    Not part of the paper's state: the paper's robot sees where a path bends in its depth
    image, a blind one cannot (on the flat d10 path a robot walking perfectly straight
    leaves it at 10.5% of the evaluation distance: benchmarks/blind_ceiling.py). At lookahead 0 it is the nearest
    centreline point: the lateral offset, and the heading error once the path bends.
    """
    pts = point_at(path, cum, progress + lookahead)  # (K, 2) world
    rel = (pts - base_xy) @ yaw_rotation(base_yaw)[:2, :2]  # rows rotated into the heading frame
    return rel.reshape(-1)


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


# Side of the blocks whose lowest and highest heights bound the surface near the camera
# (height_blocks / height_band): small enough that a window of them hugs the terrain in
# view, large enough that the window is a few hundred lookups against the march's ~10^5.
BAND_BLOCK_M = 0.25
# Side of the blocks whose neighbourhoods bound the surface under a crossing-window segment
# (crossing_window): smaller blocks bound it more tightly, but each segment may then be
# at most two of them long, so more segments are needed.
# 0.12 m with 8 segments over near..far (the fewest it allows): closer to mj_ray on hurdles
# and stairs than 0.25 m blocks, and 6 cm blocks or more segments were no closer
# (benchmarks/RESULTS.md, "the crossing window").
WINDOW_BLOCK_M = 0.12


def height_blocks(heights: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) surface height per block of `block` x `block` heightfield cells.

    Cell (i, j) spans the corners (i..i+1, j..j+1), and the surface over it (two planar
    triangles) lies between their lowest and highest height; block (bi, bj) holds cells
    bi*block .. (bi+1)*block - 1 along x (likewise y), the last block holding what is left.
    Computed once per terrain grid, on the host.
    """
    h = np.asarray(heights, np.float32)
    # Pairwise along x, then along y: two grid-sized temporaries (the grid is ~10^7 cells),
    # and reduceat takes the ragged last block without padding a copy.
    lo_x, hi_x = np.minimum(h[:-1], h[1:]), np.maximum(h[:-1], h[1:])
    cell_lo = np.minimum(lo_x[:, :-1], lo_x[:, 1:])  # (nx - 1, ny - 1)
    cell_hi = np.maximum(hi_x[:, :-1], hi_x[:, 1:])
    del lo_x, hi_x
    starts_x = np.arange(0, cell_lo.shape[0], block)
    starts_y = np.arange(0, cell_lo.shape[1], block)

    def reduce(a: np.ndarray, fn: np.ufunc) -> np.ndarray:
        return fn.reduceat(fn.reduceat(a, starts_x, axis=0), starts_y, axis=1)

    return reduce(cell_lo, np.minimum), reduce(cell_hi, np.maximum)


def dilate_blocks(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each block's (lowest, highest) taken over itself and its eight neighbours (edge blocks
    repeated outward): bounds on the surface within one block side of any point of the
    block, which is what `crossing_window` needs of a segment's midpoint. On the host."""
    lo_p, hi_p = np.pad(lo, 1, mode="edge"), np.pad(hi, 1, mode="edge")
    nx, ny = lo.shape
    shifts = [(i, j) for i in range(3) for j in range(3)]
    near_lo = np.min([lo_p[i: i + nx, j: j + ny] for i, j in shifts], axis=0)
    near_hi = np.max([hi_p[i: i + nx, j: j + ny] for i, j in shifts], axis=0)
    return near_lo, near_hi


class HeightBlocks(NamedTuple):
    """What the depth march knows of the terrain beyond its heights, built once per grid.

    `lo`, `hi`: lowest and highest surface per block of `block` x `block` cells
    (`height_blocks`), for the band; `near` (nbx, nby, 2): the (lowest, highest) per block
    of `near_block` x `near_block` cells taken over each one's 3 x 3 neighbourhood
    (`dilate_blocks`), for the crossing window.
    """

    lo: jax.Array
    hi: jax.Array
    block: int
    near: jax.Array
    near_block: int


def make_height_blocks(heights: np.ndarray, block: int, near_block: int) -> HeightBlocks:
    """The grid's HeightBlocks (on the host; about a second on the full grid)."""
    lo, hi = height_blocks(heights, block)
    near = np.stack(dilate_blocks(*height_blocks(heights, near_block)), axis=-1)
    return HeightBlocks(jnp.asarray(lo), jnp.asarray(hi), block, jnp.asarray(near), near_block)


def window_block_cells(cell: float) -> int:
    """Cells per side of the crossing window's height blocks on a grid of `cell` metres."""
    return max(1, int(round(WINDOW_BLOCK_M / cell)))


def segments_needed(near: float, far: float, block_m: float) -> int:
    """The fewest crossing-window segments over near..far whose half-length is at most one
    block side, so that a segment lies within its midpoint block's neighbourhood."""
    return max(1, int(np.ceil((far - near) / (2 * block_m) - 1e-9)))


def height_band(block_lo: jax.Array, block_hi: jax.Array, block: int, cell: float,
                grid_origin: jax.Array, center: jax.Array, radius: float
                ) -> tuple[jax.Array, jax.Array]:
    """(lowest, highest) surface height anywhere within `radius` (m) of world xy `center`.

    A square window of blocks around `center` (a static size, shifted inward at the grid's
    edges, where `ground_height` clamps to the edge cells, which the shifted window holds).
    """
    nbx, nby = block_lo.shape
    span = int(np.ceil(2 * radius / (cell * block))) + 2  # blocks a 2-radius square can touch
    wx, wy = min(span, nbx), min(span, nby)
    n_cells = jnp.array([nbx * block, nby * block], jnp.float32)
    g = jnp.clip((center - radius - grid_origin) / cell, 0.0, n_cells - 1.0)
    first = jnp.floor(g).astype(jnp.int32) // block
    start = jnp.clip(first, 0, jnp.array([nbx - wx, nby - wy]))
    lo = jax.lax.dynamic_slice(block_lo, (start[0], start[1]), (wx, wy))
    hi = jax.lax.dynamic_slice(block_hi, (start[0], start[1]), (wx, wy))
    return jnp.min(lo), jnp.max(hi)


def band_window(band: tuple[jax.Array, jax.Array], origin: jax.Array, dirs: jax.Array,
                near: float, far: float) -> tuple[jax.Array, jax.Array]:
    """(start, end) distances of the part of near..far where each ray is inside the height
    band (lowest, highest): above it a ray cannot have met the surface, below it it must
    have."""
    lo, hi = band[0] - 1e-3, band[1] + 1e-3  # margin: strictly outside at the ends
    dz, oz = dirs[:, 2], origin[2]
    down = dz < -1e-6
    # Rays that do not descend never leave the band downward; above it they never hit.
    t_in = jnp.where(down, (oz - hi) / jnp.where(down, -dz, 1.0),
                     jnp.where(oz <= hi, near, jnp.inf))
    t_out = jnp.where(down, (oz - lo) / jnp.where(down, -dz, 1.0), jnp.inf)
    return jnp.clip(t_in, near, far), jnp.clip(t_out, near, far)


# Height slack (m) of the crossing window's tests: float rounding must not drop a crossing.
WINDOW_SLACK = 1e-4


def crossing_window(near: jax.Array, block: int, cell: float, grid_origin: jax.Array,
                    origin: jax.Array, dirs: jax.Array, t_start: jax.Array, t_end: jax.Array,
                    segments: int) -> tuple[jax.Array, jax.Array]:
    """Each ray's march window start..end narrowed to where its first crossing can lie.

    The window is cut into `segments` equal segments, each at most two block sides long
    (`segments_needed`), so it lies within its midpoint block's 3 x 3 neighbourhood, whose
    (lowest, highest) surface (`near`, (nbx, nby, 2): `dilate_blocks`) bounds the surface
    under it. A segment whose ray heights straddle those bounds may hold a crossing; one
    wholly above holds none; one wholly below comes after the crossing. Because the bounds
    are conservative and the ray and the surface are continuous, the first crossing lies in
    a straddling segment and before the first segment wholly below: the new window runs
    from the first straddling segment's start to the start of the first wholly-below
    segment after it (or the old end). A ray that straddles nowhere, or starts wholly
    below, gets the zero-length window at its start (it misses, or reads its start, as
    `march_heightfield` says). The march's samples then lie closer together where the
    surface can be: on stairs and hurdles, where the band alone spans the whole height of
    the terrain in range.
    """
    nbx, nby = near.shape[:2]
    span = t_end - t_start
    n = dirs.shape[0]

    def edge(k: jax.Array) -> jax.Array:  # distance of segment boundary k, 0..S
        return t_start + span * (k.astype(jnp.float32) / segments)

    # One segment at a time, elementwise over the rays, like the march (a (rays, segments)
    # array reduced over its short last axis is several times slower in XLA:CPU).
    def body(k, carry):
        first, stop, below_0 = carry
        t0, t1 = edge(k), edge(k + 1)
        z0, z1 = origin[2] + t0 * dirs[:, 2], origin[2] + t1 * dirs[:, 2]
        xy = origin[:2] + (0.5 * (t0 + t1))[:, None] * dirs[:, :2]
        g = jnp.maximum((xy - grid_origin) / cell, 0.0)  # ground_height clamps below 0 too
        bx = jnp.minimum(jnp.floor(g[:, 0]).astype(jnp.int32) // block, nbx - 1)
        by = jnp.minimum(jnp.floor(g[:, 1]).astype(jnp.int32) // block, nby - 1)
        bounds = near[bx, by]  # (n, 2): one read for both bounds
        lo, hi = bounds[:, 0], bounds[:, 1]
        straddle = (jnp.minimum(z0, z1) <= hi + WINDOW_SLACK) & (
            jnp.maximum(z0, z1) >= lo - WINDOW_SLACK)
        below = jnp.maximum(z0, z1) < lo - WINDOW_SLACK
        first = jnp.where((first == segments) & straddle, k, first)
        stop = jnp.where((stop == segments) & (first < segments) & below, k, stop)
        return first, stop, jnp.where(k == 0, below, below_0)

    none = jnp.full(n, segments, jnp.int32)
    first, stop, below_0 = jax.lax.fori_loop(0, segments, body,
                                             (none, none, jnp.zeros(n, bool)))
    empty = below_0 | (first == segments)
    return jnp.where(empty, t_start, edge(first)), jnp.where(empty, t_start, edge(stop))


def march_heightfield(heights: jax.Array, cell: float, grid_origin: jax.Array,
                      origin: jax.Array, dirs: jax.Array, near: float, far: float,
                      samples: int, band: tuple[jax.Array, jax.Array] | None = None,
                      window: tuple[HeightBlocks, int] | None = None) -> jax.Array:
    """Distance along each ray to the heightfield surface (far where none within range).

    Samples the ray at `samples` evenly spaced distances, finds the first sample below the
    surface and refines the crossing by two secant steps on the height difference (the
    surface is piecewise planar, so this lands well under a cell). A ray already under the
    surface where its march starts reads that distance (`near` without a band).

    Without `band` the samples span near..far. With `band` = (lowest, highest) surface
    height within reach (`height_band`), each ray is marched only over the part of
    near..far where it is inside that height range: above it the ray cannot have met the
    surface, below it it must have. The same samples then lie closer together (on flat
    ground the part is a few millimetres), so fewer buy the same accuracy. With `window` =
    (the grid's HeightBlocks, segments) each ray's part is narrowed further to where its
    first crossing can lie (`crossing_window`).
    """
    n = dirs.shape[0]
    t_start, t_end = jnp.full(n, near), jnp.full(n, far)
    if band is not None:
        t_start, t_end = band_window(band, origin, dirs, near, far)
    if window is not None:
        blocks, segments = window
        t_start, t_end = crossing_window(blocks.near, blocks.near_block, cell, grid_origin,
                                         origin, dirs, t_start, t_end, segments)
    step = (t_end - t_start) / (samples - 1)

    def gap(t: jax.Array) -> jax.Array:  # ray height above the surface at distance t
        p = origin + t[:, None] * dirs
        return p[:, 2] - ground_height(heights, cell, grid_origin, p[:, :2])

    def body(k, carry):
        hit, t_lo, g_lo, t_hi, g_hi = carry
        t = t_start + k * step
        g = gap(t)
        first = (~hit) & (g <= 0)
        t_lo = jnp.where(hit | first, t_lo, t)
        g_lo = jnp.where(hit | first, g_lo, g)
        t_hi = jnp.where(first, t, t_hi)
        g_hi = jnp.where(first, g, g_hi)
        return hit | first, t_lo, g_lo, t_hi, g_hi

    init = (jnp.zeros(n, bool), t_start, gap(t_start), jnp.full(n, far), jnp.zeros(n))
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
    return jnp.where(inside, t_start, jnp.where(hit, t_hit, far))


def terrain_ray_distances(cfg: DepthConfig, heights: jax.Array, cell: float,
                          grid_origin: jax.Array, origin: jax.Array, dirs: jax.Array,
                          blocks: HeightBlocks | None = None) -> jax.Array:
    """Distance along each ray to the heightfield (`cfg.far` where none within range): the
    march, banded when `blocks` are given and `cfg.march_band` is on, and windowed when
    `cfg.march_segments` is too (see depth_image)."""
    band = window = None
    if blocks is not None and cfg.march_band:
        # Any point of a ray within `far` of the camera is within `far` of it horizontally.
        band = height_band(blocks.lo, blocks.hi, blocks.block, cell, grid_origin, origin[:2],
                           cfg.far)
    if blocks is not None and cfg.march_segments:
        window = (blocks, cfg.march_segments)
    return march_heightfield(heights, cell, grid_origin, origin, dirs, cfg.near, cfg.far,
                             cfg.march_samples, band, window)


def geomgroup_mask(groups: tuple[int, ...]) -> tuple[int, ...]:
    """`groups` as the include-mask over MuJoCo's geom groups that mj_ray and mjx.ray take."""
    return tuple(int(g in groups) for g in range(mujoco.mjNGROUP))


def mj_ray_geomgroup(mj_model: mujoco.MjModel, groups: tuple[int, ...]) -> np.ndarray:
    """The geomgroup mask with which plain MuJoCo's mj_ray / mj_multiRay see what the camera
    sees: the robot's `groups` plus the groups of the world's own geoms (the terrain).

    Raises ValueError if a robot geom outside `groups` shares a group with a world geom,
    where no mask can tell the two apart.
    """
    world = mj_model.geom_bodyid == 0
    world_groups = set(int(g) for g in mj_model.geom_group[world])
    hidden = ~world & ~np.isin(mj_model.geom_group, list(groups))
    clash = world_groups & set(int(g) for g in mj_model.geom_group[hidden])
    if clash:
        raise ValueError(f"robot geoms outside depth.robot_groups share group(s) {sorted(clash)} "
                         "with the terrain: no geomgroup mask separates them")
    return np.asarray(geomgroup_mask(tuple(sorted(set(groups) | world_groups))), np.uint8)


def check_depth(cfg: DepthConfig) -> None:
    """Raise ValueError, naming the key and what is valid, for a camera that cannot work."""
    problems = []
    if cfg.width < 1 or cfg.height < 1:
        problems.append(f"depth.width and depth.height must be >= 1 pixel, got "
                        f"{cfg.width} x {cfg.height}")
    if not 0 < cfg.near < cfg.far:
        problems.append(f"depth.near and depth.far must satisfy 0 < near < far (m), got "
                        f"{cfg.near} and {cfg.far}")
    if cfg.march_samples < 2:
        problems.append(f"depth.march_samples must be >= 2, got {cfg.march_samples}")
    if cfg.near < cfg.far:  # else reported above
        block_m = window_block_cells(CELL) * CELL
        need = segments_needed(cfg.near, cfg.far, block_m)
        if cfg.march_segments != 0 and not cfg.march_segments >= need:
            problems.append(
                f"depth.march_segments must be 0 (no crossing window) or >= {need} for "
                f"near..far of {cfg.far - cfg.near:g} m (each segment at most two "
                f"{block_m:g} m height blocks long), got {cfg.march_segments}")
    if cfg.respawn_budget < 0:
        problems.append(f"depth.respawn_budget must be >= 0 images (0 = none), got "
                        f"{cfg.respawn_budget}")
    groups = tuple(cfg.robot_groups)
    if (any(not isinstance(g, int) or not 0 <= g < mujoco.mjNGROUP for g in groups)
            or len(set(groups)) != len(groups)):
        problems.append(f"depth.robot_groups must be distinct geom groups in "
                        f"0..{mujoco.mjNGROUP - 1} (() = robot not in the image), got {groups}")
    if problems:
        raise ValueError("; ".join(problems))


MAX_LOOKAHEAD = 10.0  # m: the path command looks no further than this


def check_path_obs(cfg: PathObsConfig) -> None:
    """Raise ValueError, naming the key and what is valid, for lookaheads out of range."""
    ahead = tuple(cfg.lookahead)
    if any(not np.isfinite(a) or not 0.0 <= a <= MAX_LOOKAHEAD for a in ahead):
        raise ValueError(f"path_obs.lookahead must be distances in 0..{MAX_LOOKAHEAD:g} m "
                         f"(() = off), got {ahead}")


def robot_ray_distances(model: mjx.Model, data: mjx.Data, origin: jax.Array, dirs: jax.Array,
                        groups: tuple[int, ...]) -> jax.Array:
    """Distance along each ray to the robot's geoms in `groups` (inf where none is hit).

    `flg_static=False` leaves out world geoms (the terrain), so only the robot is tested.
    The group mask is applied when mjx.ray is traced, so a geom left out costs nothing.
    """
    if not groups:
        return jnp.full(dirs.shape[:-1], jnp.inf, dtype=dirs.dtype)
    mask = geomgroup_mask(tuple(groups))
    dist, _ = jax.vmap(lambda d: mjx.ray(model, data, origin, d, geomgroup=mask,
                                         flg_static=False))(dirs)
    return jnp.where(dist < 0, jnp.inf, dist)


def depth_image(cfg: DepthConfig, model: mjx.Model, data: mjx.Data, directions: jax.Array,
                heights: jax.Array, cell: float, grid_origin: jax.Array, robot: Robot,
                blocks: HeightBlocks | None = None) -> jax.Array:
    """The (H, W, 1) depth image in [0, 1] for one env's state.

    `blocks`: the grid's HeightBlocks. With them and `cfg.march_band` each ray is marched
    only inside the height band of the terrain within the camera's range, and with
    `cfg.march_segments` only where its first crossing can lie within that.
    """
    pos, _, rpy = base_pose(data, robot)
    origin, dirs = depth_rays(cfg, directions, pos, rpy[2])
    t_terrain = terrain_ray_distances(cfg, heights, cell, grid_origin, origin, dirs, blocks)
    t = jnp.minimum(t_terrain, robot_ray_distances(model, data, origin, dirs,
                                                   cfg.robot_groups))
    value = (jnp.clip(t, cfg.near, cfg.far) - cfg.near) / (cfg.far - cfg.near)
    return value.reshape(cfg.height, cfg.width, 1)
