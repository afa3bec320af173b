"""The terrain as the simulator sees it: the heightfield in the MuJoCo model, MJX contacts on
it, the spawn pose, per-env terrain samples, and the path geometry that measures distance.

Compiling `env.step` costs ~20-30 s of CPU per env, so the simulation tests share ONE env
whose terrain grid holds the five kinds' real d10 tiles (those `make_env(kind, levels=(10,))`
builds, three variants each) stacked as rows: row r is kind KINDS[r], and the env selects a
row by the difficulty in the levels, so the rows are labelled 1..5 (`ROW_LABEL`). Nothing in
the env depends on the kind, only on the tiles; the per-kind models of `make_env` are checked
on their own (heightfield test) and the per-level behaviour on a genuine multi-level grid.

The contact test uses a *standing* variant of that env (same grid, so the same MuJoCo model):
goal speed 0 and a target "walk" of zero stride and lift, so the full guide holds the robot
still instead of stepping in place. One jitted `lax.scan` of its step over a fixed batch of
BATCH envs serves every simulation test, each with its own hand-placed start states.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
import numpy as np
import pytest
from brax.envs.base import State

import mjx_biped
from mjx_biped import curriculum, paths, sensing, terrain
from mjx_biped.config import EnvConfig, GaitConfig
from mjx_biped.env import BipedEnv

KINDS = terrain.TERRAINS
D = 10  # every kind at d10
N_VARIANTS = 3
SEED = 0
N_RESETS = 16  # rngs per kind for the spawn tests
BATCH = 20  # envs per compiled rollout: 4 per kind
HOLD_STEPS = 120  # 1 s at 120 Hz
PIT = terrain.PIT_DEPTH
ROW_LABEL = {k: r + 1 for r, k in enumerate(KINDS)}  # "difficulty" selecting kind k's row


def _without_depth(cfg: EnvConfig) -> EnvConfig:
    """`cfg` with the depth camera off: no test here looks at it, and its ray march would
    add to the compile time of every step."""
    if any(f.name == "depth" for f in dataclasses.fields(cfg)):
        return dataclasses.replace(cfg, depth=dataclasses.replace(cfg.depth, enabled=False))
    return cfg


# With the leg check on (the default, set here to be sure), so that the standing tests show
# it never fires on a robot at rest, and the hurdle test that it does on one astride a bar,
# at the default tolerance (leg_depth). Without the random
# start (spawn_lateral, spawn_yaw; test_env.py checks it): these tests measure each tile's
# own spawn pose and place robots relative to it.
BASE_CFG = dataclasses.replace(
    _without_depth(EnvConfig()),
    termination=dataclasses.replace(EnvConfig().termination, leg_in_terrain=True),
    spawn_lateral=0.0, spawn_yaw=0.0)
REST_CFG = dataclasses.replace(
    BASE_CFG, goal_speed=0.0, gait=GaitConfig(step_length=0.0, foot_lift=0.0))


def levels_at(difficulty: int) -> curriculum.Levels:
    """Curriculum levels with full guide and no perturbation."""
    return curriculum.Levels(
        difficulty=jnp.int32(difficulty), guide=jnp.float32(1.0), perturb=jnp.float32(0.0),
        stage=jnp.int32(1), streak=jnp.int32(0))


def pick(tree: object, i: int) -> object:
    """Element i of a batched pytree."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def stack(trees: list) -> object:
    """Stack unbatched pytrees into one batch."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def yaw_of(quat: np.ndarray) -> float:
    """Yaw (rad) of a wxyz quaternion."""
    w, x, y, z = (float(v) for v in quat)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def real_path(grid: terrain.TerrainGrid, row: int, v: int) -> np.ndarray:
    """The unpadded world centreline of tile (row, v), float64."""
    return grid.path[row, v, : grid.path_n[row, v]].astype(np.float64)


def arc_lengths(path: np.ndarray) -> np.ndarray:
    """Arc length at each polyline point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def point_at(path: np.ndarray, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """World xy (..., 2) and heading (...) of the centreline at arc length(s) s."""
    cum = arc_lengths(path)
    s = np.asarray(s, np.float64)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2)
    seg = path[k + 1] - path[k]
    t = (s - cum[k]) / np.linalg.norm(seg, axis=-1)
    return path[k] + t[..., None] * seg, np.arctan2(seg[..., 1], seg[..., 0])


def sole_bottoms(env: BipedEnv, qpos: np.ndarray) -> np.ndarray:
    """(..., 8, 3) world position of the lowest point of each sole sphere (plain MuJoCo)."""
    m, r = env.mj_model, env.robot
    d = mujoco.MjData(m)
    flat = qpos.reshape(-1, m.nq)
    out = np.zeros((len(flat), len(r.sole_geoms), 3))
    for i, q in enumerate(flat):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[i] = d.geom_xpos[r.sole_geoms]
    out[..., 2] -= r.sole_radius
    return out.reshape(qpos.shape[:-1] + (len(r.sole_geoms), 3))


# paths.project over a batch of points, jitted once per path-table shape.
_project = jax.jit(jax.vmap(paths.project, in_axes=(None, None, 0)))


def stacked_grid(grids: list[terrain.TerrainGrid]) -> terrain.TerrainGrid:
    """One grid whose row r is the single row of grids[r] (same tile shape and variants),
    laid along world x like build_grid lays levels; rows are labelled 1..len(grids)."""
    nx, _ = grids[0].tile_shape
    p_max = max(g.path.shape[2] for g in grids)

    def pad(a: np.ndarray) -> np.ndarray:  # repeat the last path point, as build_grid does
        return np.concatenate([a, np.repeat(a[:, :, -1:], p_max - a.shape[2], axis=2)], axis=2)

    shift = [np.array([r * nx * g.cell, 0.0], np.float32) for r, g in enumerate(grids)]
    return terrain.TerrainGrid(
        kind="+".join(g.kind for g in grids), layout=grids[0].layout, cell=grids[0].cell,
        heights=np.concatenate([g.heights for g in grids], axis=0),
        walkway=np.concatenate([g.walkway for g in grids], axis=0),
        tile_shape=grids[0].tile_shape,
        levels=np.arange(1, len(grids) + 1, dtype=np.int32),
        seeds=np.concatenate([g.seeds for g in grids]),
        tile_origin=np.concatenate([g.tile_origin + s for g, s in zip(grids, shift)]),
        path=np.concatenate([pad(g.path) + s for g, s in zip(grids, shift)]),
        path_cum=np.concatenate([pad(g.path_cum[..., None])[..., 0] for g in grids]),
        path_n=np.concatenate([g.path_n for g in grids]),
        path_length=np.concatenate([g.path_length for g in grids]),
        spawn=np.concatenate([g.spawn + np.append(s, 0.0) for g, s in zip(grids, shift)]),
    )


def on_tile(state: State, row: int, v: int, grid: terrain.TerrainGrid) -> State:
    """A fresh state of `row` moved onto variant v (the per-tile fields of its EnvInfo)."""
    info = state.info["env"]
    assert int(info.row) == row
    info = info.replace(variant=jnp.int32(v), path_length=jnp.float32(grid.path_length[row, v]))
    return state.replace(info={**state.info, "env": info})


def placed(rest: BipedEnv, state: State, xy: np.ndarray, yaw: float,
           ground: float | None = None) -> State:
    """`state` with the robot in the standing pose, at rest, at world xy facing yaw, its
    soles on the surface under the base (or at height `ground`)."""
    r = rest.robot
    qpos = np.array(state.pipeline_state.qpos, np.float64)
    if ground is None:
        ground = float(rest.grid.height_at(xy[0], xy[1]))
    qpos[r.root_qpos: r.root_qpos + 3] = [xy[0], xy[1], ground + rest.nominal_height]
    qpos[r.root_qpos + 3: r.root_qpos + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    qpos[r.joint_qpos] = np.asarray(rest.trajectory[0])
    data = state.pipeline_state.replace(
        qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.zeros_like(state.pipeline_state.qvel))
    return state.replace(pipeline_state=data)


def level_spot(grid: terrain.TerrainGrid, row: int, v: int) -> tuple[np.ndarray, float, float]:
    """A centreline point of tile (row, v) away from the spawn whose path-aligned
    0.6 m x 0.5 m footprint is level surface: the highest such point (stairs: a landing), ties
    broken towards mid-path. Returns (xy, heading, ground height)."""
    path = real_path(grid, row, v)
    length = float(grid.path_length[row, v])
    s = np.arange(1.0, length - 0.5, 0.05)
    xy, heading = point_at(path, s)  # (S, 2), (S,)
    along, across = np.meshgrid(np.linspace(-0.3, 0.3, 13), np.linspace(-0.25, 0.25, 11))
    c, sn = np.cos(heading)[:, None, None], np.sin(heading)[:, None, None]
    px = xy[:, 0, None, None] + along * c - across * sn
    py = xy[:, 1, None, None] + along * sn + across * c
    z = grid.height_at(px, py).reshape(len(s), -1)
    ok = (z.min(axis=1) > PIT) & (np.ptp(z, axis=1) < 1e-6)
    assert ok.any(), f"no level footprint on the path of row {row}"
    key = np.where(ok, np.round(z.min(axis=1), 6) * 1e3 - np.abs(s - length / 2), -np.inf)
    i = int(np.argmax(key))
    return xy[i], float(heading[i]), float(z[i].min())


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def kind_envs() -> dict[str, BipedEnv]:
    """Each kind as make_env builds it: d10, three variants, default config."""
    return {k: mjx_biped.make_env(k, BASE_CFG, n_levels=1, levels=(D,), n_variants=N_VARIANTS,
                                  seed=SEED)
            for k in KINDS}


@pytest.fixture(scope="module")
def env(kind_envs: dict[str, BipedEnv]) -> BipedEnv:
    """One env over the five kinds' d10 tiles (row r = KINDS[r]), default config."""
    return BipedEnv(BASE_CFG, stacked_grid([kind_envs[k].grid for k in KINDS]))


@pytest.fixture(scope="module")
def rest_env(env: BipedEnv) -> BipedEnv:
    """The standing variant of `env`, on the very same grid (and so the same model)."""
    return BipedEnv(REST_CFG, env.grid)


@pytest.fixture(scope="module")
def spawns(env: BipedEnv) -> State:
    """N_RESETS fresh episodes per kind, from the jitted, vmapped reset_at: env i is on row
    i // N_RESETS."""
    labels = np.repeat([ROW_LABEL[k] for k in KINDS], N_RESETS)
    levels = stack([levels_at(int(d)) for d in labels])
    rngs = jax.random.split(jax.random.PRNGKey(7), len(labels))
    return jax.jit(jax.vmap(env.reset_at))(rngs, levels)


def spawns_of(spawns: State, kind: str) -> State:
    """The fresh episodes on `kind`'s row."""
    r = KINDS.index(kind)
    return jax.tree_util.tree_map(lambda x: x[r * N_RESETS: (r + 1) * N_RESETS], spawns)


def template(spawns: State, grid: terrain.TerrainGrid, kind: str, v: int) -> State:
    """A fresh episode on tile (kind's row, v)."""
    r = KINDS.index(kind)
    return on_tile(pick(spawns, r * N_RESETS), r, v, grid)


@pytest.fixture(scope="module")
def hold(rest_env: BipedEnv) -> Callable[[list], dict]:
    """jit(BATCH start states) -> per-step records of HOLD_STEPS zero-action steps of the
    standing env, as numpy (T, BATCH, ...)."""
    def run(state: State) -> dict:
        def body(s: State, _: None) -> tuple[State, dict]:
            s = jax.vmap(rest_env.step)(s, jnp.zeros((BATCH, rest_env.action_size)))
            rec = {"qpos": s.pipeline_state.qpos, "contact": s.info["env"].contact,
                   "done": s.done, "success": s.metrics["success"],
                   "fall": s.metrics["fall"], "fall_leg": s.metrics["fall_leg"],
                   "distance": s.metrics["distance"],
                   "distance_frac": s.metrics["distance_frac"],
                   "height": s.obs["state"][:, sensing.STATE_SLICES["height"]][:, 0],
                   "base_wrench": s.pipeline_state.xfrc_applied[:, rest_env.robot.base_body]}
            return s, rec
        return jax.lax.scan(body, state, None, length=HOLD_STEPS)[1]
    jitted = jax.jit(run)

    def call(starts: list) -> dict:
        assert len(starts) == BATCH
        return jax.tree_util.tree_map(np.asarray, jitted(stack(starts)))
    return call


# --------------------------------------------------------------------------- 1. heightfield


def _ray_heights(env: BipedEnv, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """World z where a ray cast straight down from z = 5 m hits, plain MuJoCo; only geom
    group 0 (the terrain; the robot's geoms are groups 1 and 3) and static geoms."""
    m = env.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    geom = np.zeros(1, np.int32)
    z = np.empty(len(x))
    for i, (px, py) in enumerate(zip(x, y)):
        dist = mujoco.mj_ray(m, d, np.array([px, py, 5.0]), np.array([0.0, 0.0, -1.0]),
                             group, 1, -1, geom)
        assert geom[0] == env.robot.terrain_geom, f"ray at ({px}, {py}) hit geom {geom[0]}"
        z[i] = 5.0 - dist
    return z


@pytest.mark.parametrize("kind", KINDS + ("stacked",))
def test_hfield_in_the_model_equals_the_grid(kind_envs: dict[str, BipedEnv], env: BipedEnv,
                                             kind: str) -> None:
    e = env if kind == "stacked" else kind_envs[kind]
    grid = e.grid
    h = grid.heights
    nx, ny = h.shape
    rng = np.random.default_rng(1)
    # Sample points: anywhere, on the surface, and on raised/lowered features (not 0, not pit).
    anywhere = np.stack([rng.integers(0, nx, 150), rng.integers(0, ny, 150)], axis=1)
    surface = np.argwhere(h > PIT)
    feature = np.argwhere((h > PIT) & (np.abs(h) > 1e-6))
    idx = [anywhere, surface[rng.integers(0, len(surface), 150)]]
    if len(feature):
        idx.append(feature[rng.integers(0, len(feature), 100)])
    idx = np.concatenate(idx)
    x, y = idx[:, 0] * grid.cell, idx[:, 1] * grid.cell
    # At the samples MuJoCo's triangles and the grid's bilinear surface agree exactly.
    ray = _ray_heights(e, x, y)
    np.testing.assert_allclose(ray, h[idx[:, 0], idx[:, 1]], atol=1e-3)
    np.testing.assert_allclose(ray, grid.height_at(x, y), atol=1e-3)
    # Heights span the kind's features (a transposed or mis-scaled hfield would not match).
    assert ray.min() == pytest.approx(PIT, abs=1e-3)
    if kind == "hurdles":
        assert ray.max() == pytest.approx(terrain.artifact_size(kind, D), abs=1e-3)
    if kind in ("stairs", "stacked"):
        assert ray.max() >= 5 * terrain.artifact_size("stairs", D) - 1e-3

    # Random points: MuJoCo splits each cell into two triangles, so it equals the bilinear
    # height where the cell's four samples are equal, and lies between them elsewhere.
    near = np.concatenate([surface[rng.integers(0, len(surface), 300)], anywhere[:100]])
    fx = np.clip(near[:, 0] + rng.uniform(0, 1, len(near)), 0, nx - 1.001)
    fy = np.clip(near[:, 1] + rng.uniform(0, 1, len(near)), 0, ny - 1.001)
    rx, ry = fx * grid.cell, fy * grid.cell
    ray_r = _ray_heights(e, rx, ry)
    i, j = np.floor(fx).astype(int), np.floor(fy).astype(int)
    corners = np.stack([h[i, j], h[i + 1, j], h[i, j + 1], h[i + 1, j + 1]], axis=1)
    level = np.ptp(corners, axis=1) < 1e-6
    bilinear = grid.height_at(rx, ry)
    assert 0.8 < level.mean() < 1.0  # mostly level cells, but edges and risers are sampled too
    np.testing.assert_allclose(ray_r[level], bilinear[level], atol=1e-3)
    assert np.all(ray_r >= corners.min(axis=1) - 1e-3)
    assert np.all(ray_r <= corners.max(axis=1) + 1e-3)
    assert np.mean(np.abs(ray_r - bilinear) < 0.01) > 0.9

    # The JAX lookup the step uses (paths.ground_height) agrees with the grid at the samples
    # and on level cells, and with the surface MuJoCo collides with (its triangles) everywhere.
    def ground(px: np.ndarray, py: np.ndarray) -> np.ndarray:
        xy = jnp.asarray(np.stack([px, py], axis=-1), jnp.float32)
        return np.asarray(paths.ground_height(e.tables.heights, e.tables.cell, e.tables.origin,
                                              xy))
    np.testing.assert_allclose(ground(x, y), grid.height_at(x, y), atol=1e-4)
    np.testing.assert_allclose(ground(rx, ry)[level], bilinear[level], atol=1e-4)
    np.testing.assert_allclose(ground(rx, ry), ray_r, atol=1e-3)


# --------------------------------------------------------------------------- 2. contacts at rest


def test_soles_rest_on_every_terrain_without_sinking(rest_env: BipedEnv, spawns: State,
                                                     hold: Callable) -> None:
    grid = rest_env.grid
    # Per kind: standing at each variant's spawn, and on a level spot further along the path
    # (stairs: on a landing, well above base level; flat: on the curve).
    starts, spot_ground = [], {}
    for r, kind in enumerate(KINDS):
        for v in range(N_VARIANTS):
            starts.append(placed(rest_env, template(spawns, grid, kind, v), grid.spawn[r, v, :2],
                                 float(grid.spawn[r, v, 2])))
        xy, heading, spot_ground[kind] = level_spot(grid, r, 0)
        starts.append(placed(rest_env, template(spawns, grid, kind, 0), xy, heading))
    assert spot_ground["stairs"] >= 5 * terrain.artifact_size("stairs", D) - 1e-3
    rec = hold(starts)

    qpos = rec["qpos"]  # (T, B, nq)
    soles = sole_bottoms(rest_env, qpos)  # (T, B, 8, 3)
    under = grid.height_at(soles[..., 0], soles[..., 1])
    assert np.all(under > PIT), "a sole left the surface"
    gap = soles[..., 2] - under
    worst = np.unravel_index(np.argmin(gap), gap.shape)
    assert gap.min() >= -0.01, (
        f"a sole sank {-gap.min() * 100:.2f} cm into {KINDS[worst[1] // 4]} at step {worst[0]}")
    # Standing, not hovering: both feet flat on the ground and carrying the robot (every sole
    # in contact is test_soles_rest_anywhere_within_a_cell's business).
    assert np.all(gap[-1] < 0.005)
    assert np.all(rec["contact"][-1].reshape(BATCH, 2, 4).any(axis=-1))
    base = qpos[..., :3]
    height = base[..., 2] - grid.height_at(base[..., 0], base[..., 1])
    assert height.min() > 0.6
    # Held near the gantry's target (the legs give a little under the robot's weight).
    assert np.all(np.abs(height[-1] - rest_env.nominal_height) < 0.05)
    assert np.all(rec["done"] == 0)
    # At rest: the base stays where it was put.
    put = np.asarray(stack(starts).pipeline_state.qpos)[:, :3]
    np.testing.assert_allclose(base[-1], put, atol=0.05)


def test_soles_rest_anywhere_within_a_cell(rest_env: BipedEnv, spawns: State,
                                           hold: Callable) -> None:
    # The same standing robot at BATCH sub-cell offsets on level ground (flat d10, variant 0
    # spawn): on the cell diagonal, along a cell edge, and in between. The grid's cells are
    # 2 cm, so where the soles land within a cell is arbitrary in training.
    grid = rest_env.grid
    row = KINDS.index("flat")
    corner = np.floor(grid.spawn[row, 0, :2] / grid.cell) * grid.cell
    offsets = [(k, k) for k in range(10)] + [(10, k) for k in range(0, 20, 2)]  # mm
    starts = [placed(rest_env, template(spawns, grid, "flat", 0),
                     corner + np.array(o) * 1e-3, 0.0) for o in offsets]
    rec = hold(starts)
    soles = sole_bottoms(rest_env, rec["qpos"])
    gap = soles[..., 2] - grid.height_at(soles[..., 0], soles[..., 1])
    in_contact = rec["contact"][-1].sum(axis=-1)
    assert np.all(in_contact == 8), f"soles in contact at rest: {in_contact.tolist()}"
    assert gap.min() >= -0.01, f"a sole sank {-gap.min() * 1000:.1f} mm"


def _first_bar(grid: terrain.TerrainGrid, row: int, v: int) -> tuple[float, float]:
    """World x of the centre of the first hurdle bar on tile (row, v)'s centreline, and the
    centreline's y there (hurdle corridors run along +x)."""
    path = real_path(grid, row, v)
    x = np.arange(path[0, 0], path[-1, 0], 0.005)
    y = np.interp(x, path[:, 0], path[:, 1])
    high = grid.height_at(x, y) > terrain.artifact_size("hurdles", D) / 2
    first = np.flatnonzero(high)
    run = first[: np.argmax(np.diff(first) > 1)] if np.any(np.diff(first) > 1) else first
    return float(x[run].mean()), float(y[run[0]])


def _foot_x(rest: BipedEnv, state: State) -> float:
    """World x of the right foot box's centre in a placed state (plain MuJoCo)."""
    m = rest.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(state.pipeline_state.qpos)
    mujoco.mj_kinematics(m, d)
    return float(d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "right_foot")][0])


def test_a_foot_astride_a_hurdle_bar_is_a_fall(rest_env: BipedEnv, spawns: State,
                                               hold: Callable) -> None:
    # Only the soles collide, so a standing robot can be put with a 38 cm bar between the
    # front and back soles of its feet, through the foot boxes and shanks, its soles on the
    # corridor floor: no contact notices, the leg probes do. The same robot a step before
    # the bar, and on every other terrain (test_soles_rest_on_every_terrain_without_sinking),
    # is not a fall.
    grid, row = rest_env.grid, KINDS.index("hurdles")
    bar_x, bar_y = _first_bar(grid, row, 0)
    floor = float(grid.height_at(bar_x - 0.5, bar_y))
    assert floor == pytest.approx(0.0, abs=1e-6)
    starts = []
    for dx in (0.0, -0.45):  # the bar under the right foot's centre; 45 cm before it
        s = placed(rest_env, template(spawns, grid, "hurdles", 0), np.array([bar_x, bar_y]),
                   0.0, ground=floor)
        shift = bar_x + dx - _foot_x(rest_env, s)
        s = placed(rest_env, s, np.array([bar_x + shift, bar_y]), 0.0, ground=floor)
        starts.append(s)
    astride, before = starts
    soles = sole_bottoms(rest_env, np.asarray(astride.pipeline_state.qpos))
    under = grid.height_at(soles[:, 0], soles[:, 1])
    assert np.all(np.abs(soles[:, 2] - floor) < 1e-3) and np.all(np.abs(under - floor) < 1e-6)
    assert abs(_foot_x(rest_env, astride) - bar_x) < 1e-4  # qpos is float32
    rec = hold(starts + [before] * (BATCH - 2))
    assert rec["done"][0, 0] == 1 and rec["fall"][0, 0] == 1 and rec["fall_leg"][0, 0] == 1
    assert np.all(rec["done"][:, 1:] == 0) and np.all(rec["fall_leg"][:, 1:] == 0)
    # The check itself, on the placed states' kinematics, before any physics step.
    kin = jax.jit(lambda d: rest_env.leg_in_terrain(mjx.kinematics(rest_env.mjx_model, d)))
    assert bool(kin(astride.pipeline_state)) and not bool(kin(before.pipeline_state))



def _first_gap(grid: terrain.TerrainGrid, row: int, v: int) -> tuple[float, float]:
    """World x of the centre of the first gap on tile (row, v)'s centreline, and the
    centreline's y there (gap corridors run along +x)."""
    path = real_path(grid, row, v)
    x = np.arange(path[0, 0] + 0.3, path[-1, 0], 0.005)  # from in front of the heels
    y = np.interp(x, path[:, 0], path[:, 1])
    hole = np.flatnonzero(grid.height_at(x, y) < PIT / 2)
    run = hole[: np.argmax(np.diff(hole) > 1)] if np.any(np.diff(hole) > 1) else hole
    return float(x[run].mean()), float(y[run[0]])


def test_base_height_is_measured_from_the_walkway(rest_env: BipedEnv, spawns: State,
                                                  hold: Callable) -> None:
    # A robot put at the standing height over the middle of a 1 m gap (its soles 1 m above
    # the pit floor) or over a 38 cm hurdle bar observes the height, and gets the guide's
    # wrench, that it does at the same height over the corridor floor: the walkway bridges
    # the gap and leaves out the bar (EnvConfig.height_from). Measured from the heightfield
    # the gap would read 1 m higher and the guide pull the base towards the pit floor; the
    # bar 38 cm lower (under termination.min_height, a fall) and push it up.
    grid = rest_env.grid
    gap_xy = np.array(_first_gap(grid, KINDS.index("gaps"), 0))
    bar_xy = np.array(_first_bar(grid, KINDS.index("hurdles"), 0))
    assert float(grid.height_at(*gap_xy)) == pytest.approx(PIT)
    assert float(grid.height_at(*bar_xy)) == pytest.approx(terrain.artifact_size("hurdles", D))
    cases = []
    for kind, xy in (("gaps", gap_xy), ("hurdles", bar_xy)):
        assert float(grid.walkway_at(*xy)) == 0.0
        t = template(spawns, grid, kind, 0)
        floor_xy = xy - np.array([0.8, 0.0])  # 30 cm before the gap's edge, on the floor
        assert float(grid.height_at(*floor_xy)) == 0.0
        cases += [placed(rest_env, t, xy, 0.0, ground=0.0),
                  placed(rest_env, t, floor_xy, 0.0, ground=0.0)]
    rec = hold(cases + [cases[-1]] * (BATCH - len(cases)))
    height, wrench = rec["height"][0], rec["base_wrench"][0]  # after the first step
    for over, floor in ((0, 1), (2, 3)):
        assert height[over] == pytest.approx(rest_env.nominal_height, abs=5e-3)
        assert height[over] == pytest.approx(height[floor], abs=1e-3)
        np.testing.assert_allclose(wrench[over], wrench[floor], atol=1.0)  # N, N m
    # The rule before the walkway, on the same grid: the base over the gap stands 1 m higher.
    old = BipedEnv(dataclasses.replace(REST_CFG, height_from="terrain"), grid)
    assert old.tables.base_ground is old.tables.heights
    assert float(old._base_ground(jnp.asarray(gap_xy))) == pytest.approx(PIT)
    assert float(rest_env._base_ground(jnp.asarray(gap_xy))) == 0.0


def test_leg_depth_is_the_tolerance_of_the_check(rest_env: BipedEnv, spawns: State) -> None:
    """A standing robot on flat lowered into the ground: its deepest probe point (a foot
    box's axis) 1 cm less deep than termination.leg_depth is not a fall, 1 cm deeper is."""
    grid, row = rest_env.grid, KINDS.index("flat")
    spawn = grid.spawn[row, 0]
    s = placed(rest_env, template(spawns, grid, "flat", 0), spawn[:2], float(spawn[2]))

    @jax.jit
    def deepest_and_check(qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        d = mjx.kinematics(rest_env.mjx_model, s.pipeline_state.replace(qpos=qpos))
        pts = sensing.probe_world(d, rest_env._probe_geoms, rest_env._probe_local)
        under = paths.ground_height(rest_env.tables.heights, rest_env.tables.cell,
                                    rest_env.tables.origin, pts[:, :2])
        return jnp.max(under - pts[:, 2]), rest_env.leg_in_terrain(d)

    qpos = np.asarray(s.pipeline_state.qpos)
    depth0, inside0 = deepest_and_check(jnp.asarray(qpos))
    assert float(depth0) < 0 and not bool(inside0)  # standing: every probe above the ground
    tol = rest_env.cfg.termination.leg_depth
    assert tol == pytest.approx(0.04)
    for extra, expected in ((-0.01, False), (0.01, True)):
        lowered = qpos.copy()
        lowered[rest_env.robot.root_qpos + 2] -= tol + extra - float(depth0)
        depth, inside = deepest_and_check(jnp.asarray(lowered))
        assert float(depth) == pytest.approx(tol + extra, abs=1e-4)
        assert bool(inside) is expected, (extra, float(depth))

# --------------------------------------------------------------------------- 3. respawn pose


@pytest.mark.parametrize("kind", KINDS)
def test_respawn_pose_at_the_sample_start(env: BipedEnv, spawns: State, kind: str) -> None:
    grid, r = env.grid, env.robot
    row = KINDS.index(kind)
    s = spawns_of(spawns, kind)
    info = s.info["env"]
    variant = np.asarray(info.variant)
    assert np.all(np.asarray(info.row) == row)
    assert len(set(variant.tolist())) >= 2  # the variant is drawn at random
    assert np.all((variant >= 0) & (variant < N_VARIANTS))
    qpos = np.asarray(s.pipeline_state.qpos)
    spawn = grid.spawn[row, variant]  # (N, 3)
    np.testing.assert_allclose(qpos[:, r.root_qpos: r.root_qpos + 2], spawn[:, :2], atol=1e-5)
    yaw = np.array([yaw_of(q) for q in qpos[:, r.root_qpos + 3: r.root_qpos + 7]])
    np.testing.assert_allclose(yaw, spawn[:, 2], atol=1e-5)
    for i, v in enumerate(variant):
        path = real_path(grid, row, v)
        first = path[1] - path[0]
        assert yaw[i] == pytest.approx(math.atan2(first[1], first[0]), abs=1e-4)
        _, lateral, heading = _project(jnp.asarray(grid.path[row, v]),
                                       jnp.asarray(grid.path_cum[row, v]),
                                       jnp.asarray(qpos[i: i + 1, :2]))
        assert float(heading[0]) == pytest.approx(yaw[i], abs=1e-4)
        assert abs(float(lateral[0])) < 1e-3
    # On the ground: the stance (right) foot's four soles on the surface under them, and the
    # base at the nominal height above it.
    soles = sole_bottoms(env, qpos)  # (N, 8, 3)
    under = grid.height_at(soles[..., 0], soles[..., 1])
    stance = slice(0, 4)  # right foot: gait.initial_state opens the RIGHT segment
    assert np.all(under[:, stance] > PIT)
    np.testing.assert_allclose(soles[:, stance, 2], under[:, stance], atol=0.01)
    assert np.all(np.asarray(info.contact)[:, stance])
    ground = grid.height_at(qpos[:, 0], qpos[:, 1])
    np.testing.assert_allclose(qpos[:, 2] - ground, env.nominal_height, atol=1e-3)
    # Initial progress ~0, bookkeeping of this sample.
    np.testing.assert_allclose(np.asarray(info.progress), 0.0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(info.max_progress), np.asarray(info.progress))
    np.testing.assert_allclose(np.asarray(info.path_length), grid.path_length[row, variant])
    assert np.all(np.asarray(info.steps) == 0)


def test_spawn_heels_have_ground(env: BipedEnv, spawns: State) -> None:
    soles = sole_bottoms(env, np.asarray(spawns.pipeline_state.qpos))  # every kind's spawns
    under = env.grid.height_at(soles[..., 0], soles[..., 1])
    # terrain.py: "the surface also reaches BACK_MARGIN behind the spawn so the heels have
    # ground": every sole of both feet at spawn should be on the surface.
    gap = soles[..., 2] - under
    off = np.abs(gap) > 0.01
    names = sorted({mujoco.mj_id2name(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM,
                                      int(env.robot.sole_geoms[i])) for i in np.nonzero(off)[1]})
    assert not off.any(), (
        f"{off.sum()} of {off.size} soles not on the surface at spawn (up to {gap.max():.2f} m "
        f"above it; {np.sum(under <= PIT)} wholly over the pit): {', '.join(names)}")


# --------------------------------------------------------------------------- 4. per-env samples


@pytest.fixture(scope="module")
def multi_level_env() -> BipedEnv:
    """Gaps at three difficulties (rows), three variants each, as make_env builds it."""
    return mjx_biped.make_env("gaps", BASE_CFG, n_levels=3, levels=(2, 6, 10), n_variants=3,
                              seed=SEED)


def test_each_env_runs_its_own_level_and_respawns_at_it(multi_level_env: BipedEnv) -> None:
    env, grid, r = multi_level_env, multi_level_env.grid, multi_level_env.robot
    difficulty = np.array([2, 6, 10, 10, 6, 2])
    n = len(difficulty)
    levels = stack([levels_at(int(d)) for d in difficulty])
    rows = np.array([list(grid.levels).index(d) for d in difficulty])
    n_respawns = 20

    def episodes(rng: jax.Array, levels: curriculum.Levels) -> State:
        first = jax.vmap(env.reset_at)(rng, levels)

        def body(s: State, _: None) -> tuple[State, State]:
            nxt = jax.vmap(env.respawn)(s)
            return nxt, nxt
        _, later = jax.lax.scan(body, first, None, length=n_respawns)
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, later)

    s = jax.jit(episodes)(jax.random.split(jax.random.PRNGKey(3), n), levels)  # (1 + 20, n)
    info = s.info["env"]
    variant = np.asarray(info.variant)
    qpos = np.asarray(s.pipeline_state.qpos)
    # The difficulty never changes, and every episode runs on a tile of its env's own row.
    assert np.all(np.asarray(info.levels.difficulty) == difficulty[None])
    assert np.all(np.asarray(info.row) == rows[None])
    spawn = grid.spawn[rows[None], variant]  # (21, n, 3)
    np.testing.assert_allclose(qpos[..., r.root_qpos: r.root_qpos + 2], spawn[..., :2],
                               atol=1e-5)
    np.testing.assert_allclose(np.asarray(info.path_length), grid.path_length[rows[None], variant])
    tile_x = grid.tile_shape[0] * grid.cell
    assert np.all(np.floor(qpos[..., 0] / tile_x) == rows[None])
    np.testing.assert_allclose(np.asarray(info.progress), 0.0, atol=1e-3)
    # The rows are distinguishable: no path length of one row appears in another.
    lengths = [set(np.round(grid.path_length[i], 4).tolist()) for i in range(grid.n_levels)]
    assert not (lengths[0] & lengths[1]) and not (lengths[1] & lengths[2])
    assert not (lengths[0] & lengths[2])
    # A respawn draws a fresh random variant of the same level.
    for e in range(n):
        assert len(set(variant[:, e].tolist())) >= 2, f"env {e} never changed variant"
    assert np.all((variant >= 0) & (variant < grid.n_variants))


# --------------------------------------------------------------------------- 5. path geometry


@pytest.fixture(scope="module")
def eval_flat_grid() -> terrain.TerrainGrid:
    """The flat curved path at d10 in the evaluation layout (seven bends)."""
    return terrain.build_grid("flat", 1, 2, SEED, layout="eval", levels=[D])


N_NEAR, N_LINE = 1500, 2000  # fixed point counts: one compile per path table shape


def _check_projection(grid: terrain.TerrainGrid, v: int, rng: np.random.Generator) -> None:
    path = real_path(grid, 0, v)
    table, cum = jnp.asarray(grid.path[0, v]), jnp.asarray(grid.path_cum[0, v])
    seg = np.diff(path, axis=0)
    normal = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / np.linalg.norm(seg, axis=1)[:, None]
    # Points scattered within 0.4 m either side of the path, and some beyond its ends.
    n_end = 40
    k = rng.integers(0, len(seg), N_NEAR - n_end)
    t = rng.uniform(0, 1, len(k))
    pts = path[k] + t[:, None] * seg[k] + rng.uniform(-0.4, 0.4, len(k))[:, None] * normal[k]
    ends = np.concatenate([path[0] + rng.uniform(-0.3, 0.3, (n_end // 2, 2)) - [0.3, 0.0],
                           path[-1] + rng.uniform(-0.3, 0.3, (n_end // 2, 2))])
    pts = np.concatenate([pts, ends])
    progress, lateral, _ = map(np.asarray, _project(table, cum, jnp.asarray(pts, jnp.float32)))
    ref_p, ref_l = terrain.path_progress(path, pts)
    np.testing.assert_allclose(lateral, ref_l, atol=1e-3)
    # Inside a bend, a point on the bisector of a polyline corner is equally near both
    # segments, whose feet lie either side of the corner (progress jumps there by up to
    # |lateral| x the corner angle, ~8 mm), and float32 may pick either. There the JAX
    # progress must be one of the two feet; everywhere else it must match numpy's.
    rel = pts[:, None] - path[None, :-1]
    seg_len = np.linalg.norm(seg, axis=-1)
    tt = np.clip(np.sum(rel * seg, -1) / seg_len**2, 0.0, 1.0)
    dist = np.linalg.norm(rel - tt[..., None] * seg, axis=-1)
    best = np.argsort(dist, axis=1)[:, :2]
    two = np.take_along_axis(dist, best, axis=1)
    foot = arc_lengths(path)[best] + np.take_along_axis(tt, best, axis=1) * seg_len[best]
    tie = (two[:, 1] - two[:, 0] < 2e-6) & (np.abs(foot[:, 1] - foot[:, 0]) > 1e-3)
    assert tie.mean() < 0.02
    np.testing.assert_allclose(progress[~tie], ref_p[~tie], atol=1e-3)
    assert np.all(np.abs(progress[:, None] - foot).min(axis=1)[tie] < 1e-3)
    # The padded table gives the same answer in numpy too.
    pad_p, _ = terrain.path_progress(grid.path[0, v], pts)
    np.testing.assert_allclose(pad_p, ref_p, atol=1e-3)

    # Along the centreline, progress rises monotonically with the arc length, lateral ~0.
    length = float(grid.path_length[0, v])
    s = np.linspace(0.0, length, N_LINE)
    line, _ = point_at(path, s)
    progress, lateral, _ = map(np.asarray, _project(table, cum, jnp.asarray(line, jnp.float32)))
    assert np.all(np.diff(progress) >= -1e-4)
    np.testing.assert_allclose(progress, s, atol=1e-3)
    np.testing.assert_allclose(lateral, 0.0, atol=1e-3)


@pytest.mark.parametrize("kind", KINDS)
def test_jax_projection_matches_numpy(kind_envs: dict[str, BipedEnv], kind: str) -> None:
    grid = kind_envs[kind].grid
    rng = np.random.default_rng(5)
    for v in range(N_VARIANTS):
        _check_projection(grid, v, rng)


def test_jax_projection_matches_numpy_on_the_eval_flat_path(
        eval_flat_grid: terrain.TerrainGrid) -> None:
    rng = np.random.default_rng(6)
    for v in range(eval_flat_grid.n_variants):
        path = real_path(eval_flat_grid, 0, v)
        heading = np.arctan2(*np.diff(path, axis=0)[:, ::-1].T)
        assert np.ptp(heading) > math.radians(200)  # it bends both ways, by 120 deg
        _check_projection(eval_flat_grid, v, rng)


def _end_states(rest_env: BipedEnv, spawns: State, beyond: float) -> list[State]:
    """Per kind and variant, standing `beyond` m past the path end along its last segment
    (negative: short of the end, on the centreline)."""
    grid, starts = rest_env.grid, []
    for r, kind in enumerate(KINDS):
        for v in range(N_VARIANTS):
            path = real_path(grid, r, v)
            if beyond >= 0:
                d = (path[-1] - path[-2]) / np.linalg.norm(path[-1] - path[-2])
                xy, yaw = path[-1] + beyond * d, math.atan2(d[1], d[0])
            else:
                xy, yaw = point_at(path, float(grid.path_length[r, v]) + beyond)
            starts.append(placed(rest_env, template(spawns, grid, kind, v), xy, float(yaw)))
    return starts


def test_no_success_short_of_the_path_end(rest_env: BipedEnv, spawns: State,
                                          hold: Callable) -> None:
    grid = rest_env.grid
    short = _end_states(rest_env, spawns, -0.3)  # 0.3 m before the end, every tile
    rec = hold(short + short[:BATCH - len(short)])
    n = len(short)
    np.testing.assert_array_equal(rec["success"][0], 0.0)
    np.testing.assert_array_equal(rec["done"][0], 0.0)
    length = grid.path_length[:, :].reshape(-1)
    np.testing.assert_allclose(rec["distance"][0, :n], length - 0.3, atol=0.01)
    np.testing.assert_allclose(rec["distance_frac"][0, :n], 1 - 0.3 / length, atol=0.01)


def test_success_when_the_base_passes_the_path_end(rest_env: BipedEnv, spawns: State,
                                                   hold: Callable) -> None:
    past = _end_states(rest_env, spawns, 0.1)  # 10 cm past the end (the surface runs 0.3 m on)
    rec = hold(past + past[:BATCH - len(past)])
    np.testing.assert_allclose(rec["distance_frac"][0], 1.0, atol=1e-4)
    failed = [f"{KINDS[i // N_VARIANTS]} v{i % N_VARIANTS}"
              for i in np.flatnonzero(rec["success"][0] != 1.0)]
    assert not failed, f"no success past the end on: {', '.join(failed)}"
    np.testing.assert_array_equal(rec["done"][0], 1.0)
    np.testing.assert_array_equal(rec["fall"][0], 0.0)


def test_progress_past_the_end_reaches_the_path_length(
        kind_envs: dict[str, BipedEnv], eval_flat_grid: terrain.TerrainGrid) -> None:
    # The env's success rule, on every tile make_env builds here, for a base 1-30 cm past the
    # end along the last segment: progress clamps to the end and must reach path_length
    # exactly (float32 cum[i] + t |seg| once fell short of it: hurdles d10 seed 0 v2,
    # 4.0148544 < 4.0148549, so that tile could never be finished).
    short = []
    for grid in [kind_envs[k].grid for k in KINDS] + [eval_flat_grid]:
        for v in range(grid.n_variants):
            path = real_path(grid, 0, v)
            d = (path[-1] - path[-2]) / np.linalg.norm(path[-1] - path[-2])
            pts = path[-1] + np.linspace(0.01, 0.3, 30)[:, None] * d
            progress, _, _ = _project(jnp.asarray(grid.path[0, v]),
                                      jnp.asarray(grid.path_cum[0, v]),
                                      jnp.asarray(pts, jnp.float32))
            length = jnp.asarray(grid.path_length[0, v])
            if not bool(jnp.all(progress >= length)):
                short.append(f"{grid.kind}/{grid.layout} v{v}: "
                             f"{float(progress.min()):.7f} < {float(length):.7f}")
    assert not short, "progress past the end short of path_length: " + "; ".join(short)


def test_distance_is_the_projection_on_the_curved_path(rest_env: BipedEnv, spawns: State,
                                                       hold: Callable) -> None:
    grid = rest_env.grid
    row = KINDS.index("flat")
    # Base on the centreline at arc length s, from halfway round the first bend to the end.
    cases = [(i % N_VARIANTS, frac) for i, frac in enumerate(np.linspace(0.45, 0.9, BATCH))]
    starts, arc, dx = [], [], []
    for v, frac in cases:
        s = frac * float(grid.path_length[row, v])
        xy, heading = point_at(real_path(grid, row, v), s)
        starts.append(placed(rest_env, template(spawns, grid, "flat", v), xy, float(heading)))
        arc.append(s)
        dx.append(xy[0] - grid.spawn[row, v, 0])
    rec = hold(starts)
    arc, dx = np.array(arc), np.array(dx)
    np.testing.assert_allclose(rec["distance"][0], arc, atol=0.01)
    lengths = grid.path_length[row, [v for v, _ in cases]]
    np.testing.assert_allclose(rec["distance_frac"][0], arc / lengths, atol=1e-3)
    # Along a path of 120 deg bends the arc length runs well ahead of the x displacement.
    assert np.all(arc - dx > 0.5), (arc, dx)
    assert np.all(rec["success"][0] == 0) and np.all(rec["done"][0] == 0)
