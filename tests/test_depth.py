"""The depth camera against an independent ray caster (plain MuJoCo's mj_ray) and geometry."""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import sensing, terrain
from mjx_biped.config import EnvConfig
from mjx_biped.env import OBS_DEPTH, make_env
from mjx_biped.robot import JOINT_NAMES

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
# The random poses and the mj_ray reference are the march benchmark's (one copy of each).
import depth_march  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

N_POSES = 3


@pytest.fixture(scope="module")
def envs():
    """One small env per terrain type at d10, with a jitted posed-render function."""
    out = {}
    for kind in terrain.TERRAINS:
        env = make_env(kind, n_levels=1, n_variants=1, levels=(10,))
        out[kind] = env
    return out


@pytest.mark.parametrize("kind", terrain.TERRAINS)
def test_depth_matches_mj_ray_on_every_terrain(envs, kind):
    """Random base poses along the path (benchmarks/depth_march.py's), every pixel."""
    frac = depth_march.accuracy(envs[kind], N_POSES, seed=7)["within_1cm"]
    assert frac >= 0.99, f"{kind}: only {frac:.4f} of pixels within 1 cm of mj_ray"


def test_flat_ground_at_known_height(envs):
    """Run-up of the gaps terrain is flat at 0: depth = camera height / -dz where no robot."""
    env = envs["gaps"]
    cfg = env.cfg.depth
    state = env.reset(jax.random.PRNGKey(0))
    origin, dirs = (np.asarray(a) for a in env.depth_rays(state))
    image = np.asarray(jax.jit(env.render)(state.pipeline_state)).ravel()
    robot = np.asarray(sensing.robot_ray_distances(env.mjx_model, state.pipeline_state,
                                                   jnp.asarray(origin), jnp.asarray(dirs),
                                                   cfg.robot_groups))
    expected = origin[2] / -dirs[:, 2]  # the run-up under the camera is at height 0
    hits = dirs[:, 2] < 0
    ground_xy = origin[:2] + expected[:, None] * dirs[:, :2]
    # flat ground there and within two cells around (a ray at a pit's edge is no analytic case)
    on_runup = hits.copy()
    for dx in (-0.04, 0.0, 0.04):
        for dy in (-0.04, 0.0, 0.04):
            h = np.asarray(env.grid.height_at(ground_xy[:, 0] + dx, ground_xy[:, 1] + dy))
            on_runup &= h == 0.0
    on_runup &= (expected < cfg.far) & ~np.isfinite(robot)
    assert on_runup.sum() > 1000  # most of the image is that flat ground
    metres = image * (cfg.far - cfg.near) + cfg.near
    assert np.abs(metres[on_runup] - expected[on_runup]).max() < 0.005
    # a ray that would travel past 2 m reads 1, and values stay inside [0, 1]
    assert image.min() >= 0.0 and image.max() <= 1.0


def test_foot_in_view_appears_at_its_pixels(envs):
    """Swing the right foot forward under the camera: the pixels it covers read its distance."""
    env = envs["gaps"]
    cfg = env.cfg.depth
    r = env.robot
    state = env.reset(jax.random.PRNGKey(0))
    qpos = np.array(state.pipeline_state.qpos)
    names = [f"right_{j}" for j in ("hip_pitch", "knee", "ankle_pitch")]
    idx = [r.joint_qpos[JOINT_NAMES.index(n)] for n in names]
    qpos[idx] = [-0.6, 0.0, 0.6]  # right leg straight out in front, sole level
    data = mjx.kinematics(env.mjx_model, state.pipeline_state.replace(qpos=jnp.asarray(qpos)))
    state = state.replace(pipeline_state=data)
    image = np.asarray(jax.jit(env.render)(data))[..., 0]
    origin, dirs = (np.asarray(a) for a in env.depth_rays(state))
    foot = np.asarray(data.geom_xpos[mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM,
                                                       "right_foot")])
    # The pixel whose ray passes closest to the foot centre.
    rel = foot - origin
    along = dirs @ rel
    miss = np.linalg.norm(rel[None] - along[:, None] * dirs, axis=1)
    k = int(np.argmin(miss))
    assert miss[k] < 0.03
    row, col = divmod(k, cfg.width)
    metres = image[row, col] * (cfg.far - cfg.near) + cfg.near
    # The foot box is 4 cm thick: the hit lies at most ~3 cm before its centre.
    assert along[k] - 0.04 < metres < along[k] + 0.005
    # and it is well in front of the ground behind it
    ground = origin[2] / -dirs[k, 2]
    assert metres < ground - 0.05
    # the right foot is in the right half of the image (column 0 is the left edge)
    assert col >= cfg.width // 2


def test_depth_schedule_and_obs_key(envs):
    """20 Hz: the image changes only on every 6th control step and sits in obs."""
    env = envs["stairs"]
    assert env.depth_every == 6
    step = jax.jit(env.step)
    state = env.reset(jax.random.PRNGKey(1))
    assert state.obs[OBS_DEPTH].shape == (48, 48, 1)
    changed = []
    for _ in range(12):
        prev = np.asarray(state.obs[OBS_DEPTH])
        state = step(state, jnp.zeros(env.action_size))
        changed.append(bool(np.any(np.asarray(state.obs[OBS_DEPTH]) != prev)))
    assert changed == [False] * 5 + [True] + [False] * 5 + [True]


def test_depth_off_has_no_pixels():
    cfg = EnvConfig()
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(cfg.depth, enabled=False))
    env = make_env("flat", cfg, n_levels=1, n_variants=1)
    assert set(env.observation_size) == {"state"}


# ---- the height band (depth.march_band) ---------------------------------------------------


def test_height_blocks_bound_every_cell_they_hold() -> None:
    """Each block's (lowest, highest) is that of the corners of its cells, edge blocks too."""
    h = np.random.default_rng(0).normal(size=(30, 17)).astype(np.float32)
    block = 4
    lo, hi = sensing.height_blocks(h, block)
    assert lo.shape == hi.shape == (8, 4)  # 29 and 16 cells in blocks of 4
    for bi in range(8):
        for bj in range(4):
            corners = h[bi * block: min((bi + 1) * block, 29) + 1,
                        bj * block: min((bj + 1) * block, 16) + 1]
            assert lo[bi, bj] == corners.min() and hi[bi, bj] == corners.max()


def test_height_band_holds_all_terrain_within_the_radius() -> None:
    """Conservative everywhere, the grid's edges and beyond included (ground_height clamps
    there): the band holds the surface at every point within the radius of the centre."""
    from mjx_biped.paths import ground_height

    rng = np.random.default_rng(1)
    h = rng.normal(size=(120, 60)).astype(np.float32)
    cell, block, radius = 0.02, 12, 0.5
    lo, hi = (jnp.asarray(a) for a in sensing.height_blocks(h, block))
    band = jax.jit(lambda c: sensing.height_band(lo, hi, block, cell, jnp.zeros(2), c, radius))
    hj = jnp.asarray(h)
    size = np.array([119 * cell, 59 * cell])
    for center in [*rng.uniform(-0.3, 1.0, (20, 2)) * size, np.array([-2.0, 5.0]),
                   size + 0.3, np.array([0.0, 0.0])]:
        b_lo, b_hi = (float(x) for x in band(jnp.asarray(center, jnp.float32)))
        pts = center + rng.uniform(-radius, radius, (4000, 2))
        surface = np.asarray(ground_height(hj, cell, jnp.zeros(2), jnp.asarray(pts)))
        assert b_lo <= surface.min() and surface.max() <= b_hi, center
        assert b_hi - b_lo <= float(h.max() - h.min())


def test_banded_march_is_exact_on_a_plane_with_two_samples() -> None:
    """Over a level plane the band is a few millimetres thick, so even 2 samples (its ends)
    bracket the crossing; rays whose band part lies beyond `far` read far."""
    heights = jnp.full((200, 200), 0.3, jnp.float32)
    blocks = sensing.height_blocks(np.asarray(heights), 12)
    dirs = jnp.asarray(sensing.camera_directions(EnvConfig().depth))
    origin = jnp.array([2.0, 2.0, 1.3])
    band = sensing.height_band(jnp.asarray(blocks[0]), jnp.asarray(blocks[1]), 12, 0.02,
                               jnp.zeros(2), origin[:2], 2.0)
    assert np.allclose(band, (0.3, 0.3))
    expected = np.asarray((origin[2] - 0.3) / -dirs[:, 2])
    in_range = expected < 2.0
    march = functools.partial(sensing.march_heightfield, heights, 0.02, jnp.zeros(2), origin,
                              dirs, 0.25, 2.0)
    banded = np.asarray(march(2, band))
    assert np.abs(banded[in_range] - expected[in_range]).max() < 1e-4
    assert np.all(banded[~in_range] == 2.0)  # beyond range: no hit, as before
    assert np.abs(np.asarray(march(48))[in_range] - expected[in_range]).max() < 1e-3


def _blocky_heights(rng: np.random.Generator) -> np.ndarray:
    """A 6 x 4 m grid (2 cm cells) of flat-topped boxes, risers and thin walls, as the
    stairs, steps and hurdles have, with a little roughness."""
    coarse = rng.choice([0.0, 0.0, 0.15, 0.3, 0.45, -0.5], size=(15, 10))
    h = np.kron(coarse, np.ones((20, 20)))  # 0.4 m boxes
    walls = rng.integers(0, 300, 6)
    h[walls] = h[walls] + 0.25  # 2 cm thick walls across the grid
    return (h + rng.uniform(0.0, 0.005, h.shape)).astype(np.float32)


def test_crossing_window_holds_every_first_crossing() -> None:
    """On blocky terrain and rays from the camera at random places: where a ray crosses the
    surface within its band part, the first crossing (a 1 mm march) lies inside the
    narrowed window; a ray given the zero-length window crosses nowhere in its band part
    (or starts under the surface); and the windowed march finds what a dense march does."""
    from mjx_biped.paths import ground_height

    rng = np.random.default_rng(4)
    h = _blocky_heights(rng)
    hj, cell, zero = jnp.asarray(h), 0.02, jnp.zeros(2)
    blocks = sensing.make_height_blocks(h, 12, sensing.window_block_cells(cell))
    cfg = EnvConfig().depth
    segments = sensing.segments_needed(cfg.near, cfg.far, blocks.near_block * cell)
    assert segments == 8
    dirs0 = sensing.camera_directions(cfg)

    @jax.jit
    def windows(origin, dirs):
        band = sensing.height_band(blocks.lo, blocks.hi, 12, cell, zero, origin[:2], cfg.far)
        t0, t1 = sensing.band_window(band, origin, dirs, cfg.near, cfg.far)
        w0, w1 = sensing.crossing_window(blocks.near, blocks.near_block, cell, zero, origin,
                                         dirs, t0, t1, segments)
        # the first crossing in t0..t1 by 1 mm steps (inf: none)
        ts = t0[:, None] + jnp.arange(0.0, cfg.far - cfg.near + 1e-3, 1e-3)[None]
        ts = jnp.minimum(ts, t1[:, None])
        p = origin + ts[..., None] * dirs[:, None]
        under = p[..., 2] <= ground_height(hj, cell, zero, p[..., :2])
        first = jnp.where(jnp.any(under, 1), ts[jnp.arange(ts.shape[0]), jnp.argmax(under, 1)],
                          jnp.inf)
        march = functools.partial(sensing.march_heightfield, hj, cell, zero, origin, dirs,
                                  cfg.near, cfg.far, 24, band)
        return t0, t1, w0, w1, first, march(), march(window=(blocks, segments))

    checked = crossing = good_w = good_p = 0
    widths = []
    for _ in range(12):
        yaw = rng.uniform(-np.pi, np.pi)
        c, s_ = np.cos(yaw), np.sin(yaw)
        dirs = dirs0 @ np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]).T
        xy = rng.uniform([0.5, 0.5], [5.5, 3.5])
        ground = float(h[int(xy[0] / cell), int(xy[1] / cell)])
        origin = np.array([*xy, ground + rng.uniform(0.8, 1.2)], np.float32)
        t0, t1, w0, w1, first, plain, windowed = (np.asarray(a) for a in windows(
            jnp.asarray(origin), jnp.asarray(dirs, jnp.float32)))
        found = np.isfinite(first)
        inside = first == t0
        # the window holds every first crossing (within the reference's 1 mm step)
        assert np.all(w0[found] <= first[found] + 1e-4)
        assert np.all(first[found] <= w1[found] + 1e-3)
        # a zero-length window: no crossing, or under the surface at the start
        empty = w1 <= w0
        assert np.all(~found[empty] | inside[empty])
        # the windowed march finds the crossings at least as well as the plain one
        near_ref = found & (first < cfg.far - 0.01)
        good_w += int(np.sum(np.abs(windowed - first)[near_ref] < 0.01))
        good_p += int(np.sum(np.abs(plain - first)[near_ref] < 0.01))
        checked += dirs.shape[0]
        crossing += int(found.sum())
        assert np.all(w0 >= t0 - 1e-6) and np.all(w1 <= t1 + 1e-6)
        widths.append(np.mean(w1[found] - w0[found]) / np.mean(t1[found] - t0[found]))
    assert crossing > 0.5 * checked
    # The window is a fraction of the band's part (0.60 at this seed) and its 24 samples
    # find more crossings within 1 cm (94.0% against 90.4% at this seed).
    assert np.mean(widths) < 0.75, widths
    assert good_w > good_p + 0.02 * crossing


def test_windowed_image_matches_mj_ray_on_hurdles() -> None:
    """The image with the crossing window (depth.march_segments=8, 24 samples) against
    plain MuJoCo's mj_ray on the terrain whose thin walls the march finds hardest."""
    base = EnvConfig()
    cfg = dataclasses.replace(base, depth=dataclasses.replace(
        base.depth, march_samples=24, march_segments=8))
    env = make_env("hurdles", cfg, n_levels=1, n_variants=1, levels=(10,))
    frac = depth_march.accuracy(env, N_POSES, seed=7)["within_1cm"]
    assert frac >= 0.99, f"only {frac:.4f} of pixels within 1 cm of mj_ray"


def test_image_is_the_nearer_of_its_two_halves(envs):
    """render = the nearer of the terrain march and the robot's rays, clipped and scaled
    (the split benchmarks/profile_step.py times part by part)."""
    env = envs["stairs"]
    cfg = env.cfg.depth
    state = env.reset(jax.random.PRNGKey(3))
    data = state.pipeline_state
    origin, dirs = env.depth_rays(state)
    assert env.height_blocks is not None  # depth and the band are on by default
    terrain_t = sensing.terrain_ray_distances(cfg, env.tables.heights, env.tables.cell,
                                              env.tables.origin, origin, dirs,
                                              env.height_blocks)
    robot_t = sensing.robot_ray_distances(env.mjx_model, data, origin, dirs, cfg.robot_groups)
    t = np.clip(np.minimum(np.asarray(terrain_t), np.asarray(robot_t)), cfg.near, cfg.far)
    image = np.asarray(jax.jit(env.render)(data)).ravel()
    assert np.isfinite(np.asarray(robot_t)).sum() > 0  # the feet are in view
    np.testing.assert_allclose(image, (t - cfg.near) / (cfg.far - cfg.near), atol=1e-5)


# ---- which of the robot's geoms the camera sees (depth.robot_groups) ----------------------

def _sole_facing_rays(env, state):
    """Rays from the camera straight at each sole sphere's outermost point (past the box)."""
    data = state.pipeline_state
    origin, _ = env.depth_rays(state)
    soles = np.asarray(data.geom_xpos)[np.asarray(env.robot.sole_geoms)]
    dirs = soles - np.asarray(origin)[None]
    return origin, jnp.asarray(dirs / np.linalg.norm(dirs, axis=1, keepdims=True), jnp.float32)


def test_robot_groups_select_the_geoms_the_rays_hit(envs):
    """The default (0, 1, 2) leaves the collision-only sole spheres (group 3) out, as MuJoCo's
    renderer does; naming group 3 brings them back; () leaves the robot out entirely."""
    env = envs["gaps"]
    state = env.reset(jax.random.PRNGKey(0))
    data = state.pipeline_state
    m = env.mj_model
    assert set(m.geom_group[np.asarray(env.robot.sole_geoms)]) == {3}
    origin, dirs = _sole_facing_rays(env, state)
    cast = {groups: np.asarray(sensing.robot_ray_distances(env.mjx_model, data, origin, dirs,
                                                           groups))
            for groups in ((0, 1, 2), (0, 1, 2, 3), (3,), ())}
    centre = np.linalg.norm(np.asarray(data.geom_xpos)[np.asarray(env.robot.sole_geoms)]
                            - np.asarray(origin)[None], axis=1)
    # With group 3 every ray stops on its sphere (radius 2 cm) or on the box in front of it.
    assert np.all(cast[(0, 1, 2, 3)] <= centre - 0.0199)
    assert np.all(np.abs(cast[(3,)] - (centre - 0.02)) < 1e-3)  # the sphere alone: exact
    # Without it a ray either misses or ends on the foot box, never on a sphere's surface.
    seen = cast[(0, 1, 2)]
    assert np.all(np.isinf(seen) | (np.abs(seen - (centre - 0.02)) > 1e-3))
    assert np.all(np.isinf(cast[()]))


def test_image_without_robot_is_the_terrain_alone(envs):
    env = envs["stairs"]
    blind = make_env("stairs", dataclasses.replace(
        env.cfg, depth=dataclasses.replace(env.cfg.depth, robot_groups=())),
        n_levels=1, n_variants=1, levels=(10,))
    state = env.reset(jax.random.PRNGKey(3))
    data = state.pipeline_state
    cfg = env.cfg.depth
    origin, dirs = env.depth_rays(state)
    terrain_t = np.asarray(sensing.terrain_ray_distances(
        cfg, env.tables.heights, env.tables.cell, env.tables.origin, origin, dirs,
        env.height_blocks))
    expected = (np.clip(terrain_t, cfg.near, cfg.far) - cfg.near) / (cfg.far - cfg.near)
    with_robot = np.asarray(jax.jit(env.render)(data)).ravel()
    without = np.asarray(jax.jit(blind.render)(data)).ravel()
    np.testing.assert_allclose(without, expected, atol=1e-5)
    assert np.sum(without - with_robot > 0.05) > 10  # the legs were in the default image


def test_mj_ray_mask_keeps_the_terrain_and_refuses_a_clash(envs):
    m = envs["flat"].mj_model
    np.testing.assert_array_equal(sensing.mj_ray_geomgroup(m, (1, 2)), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(sensing.mj_ray_geomgroup(m, ()), [1, 0, 0, 0, 0, 0])
    clash = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom type='plane' size='1 1 1'/>"
        "<body><freejoint/><geom type='sphere' size='0.1'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="share group"):
        sensing.mj_ray_geomgroup(clash, (1,))


@pytest.mark.parametrize("override, fragment", [
    ("env.depth.robot_groups=(1,7)", "depth.robot_groups must be distinct geom groups in 0..5"),
    ("env.depth.robot_groups=(1,1)", "depth.robot_groups must be distinct"),
    ("env.depth.march_samples=1", "depth.march_samples must be >= 2"),
    ("env.depth.near=2.5", "0 < near < far"),
    ("env.depth.respawn_budget=-1", "depth.respawn_budget must be >= 0 images (0 = none)"),
    ("env.depth.march_segments=4", "depth.march_segments must be 0 (no crossing window) or >= 8"),
    ("env.depth.march_segments=-1", "got -1"),
])
def test_bad_depth_settings_are_one_line_usage_errors(override, fragment):
    from mjx_biped.training import UsageError, resolve_config
    with pytest.raises(UsageError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        resolve_config("flat", [override])


@pytest.mark.parametrize("args, words, as_script", first_as_script([
    (["--segments", "4"], ["--segments 4", "depth.march_segments must be 0", ">= 8"]),
    (["--segments", "0", "-1"], ["--segments -1", "got -1"]),
    (["--samples", "1"], ["--samples must each be >= 2"]),
    (["--batch", "-1"], ["--batch must be >= 0"]),
]))
def test_depth_march_bad_input_is_a_usage_error(args, words, as_script, tmp_path, capsys):
    out = tmp_path / "march.json"
    assert_benchmark_usage_error("depth_march.py", [*args, "--json", str(out)], words, [out],
                                 None if as_script else capsys)


def _wrapped(env, budget: int):
    from mjx_biped.wrappers import AutoResetEnv

    cfg = dataclasses.replace(env.cfg, depth=dataclasses.replace(env.cfg.depth,
                                                                  respawn_budget=budget))
    return AutoResetEnv(make_env("stairs", cfg, n_levels=1, n_variants=1, levels=(10,)))


def test_respawned_envs_get_their_image_within_the_budget(envs):
    """Off-tick, up to respawn_budget respawned envs are rendered on their new tile; the
    others (done or not) keep the image they had."""
    env = envs["stairs"]
    wrapped = _wrapped(env, 1)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(3), 3))
    old = np.asarray(state.info["env"].depth).copy()
    # Move every base 0.3 m forward, so each env's true image differs from the one it holds.
    qpos = state.pipeline_state.qpos.at[:, 0].add(0.3)
    state = state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos))
    state = state.replace(pipeline_state=jax.jit(jax.vmap(
        lambda d: mjx.kinematics(env.mjx_model, d)))(state.pipeline_state))
    done = jnp.array([False, True, True])
    out = jax.jit(wrapped._render_respawned)(state, done)
    new = np.asarray(out.info["env"].depth)
    want = np.asarray(jax.jit(jax.vmap(env.render))(state.pipeline_state))
    np.testing.assert_array_equal(new[0], old[0])  # not done
    np.testing.assert_allclose(new[1], want[1], atol=1e-6)  # the first done env: rendered
    np.testing.assert_array_equal(new[2], old[2])  # over the budget of 1: waits for a tick
    assert np.any(want[1] != old[1])
    np.testing.assert_array_equal(np.asarray(out.obs[OBS_DEPTH]), new)


def test_a_zero_respawn_budget_casts_no_rays_off_tick(envs):
    """respawn_budget=0: the off-tick branch of the wrapper's step holds no render, so its
    program has one fewer ray march than the default's (traced, not compiled)."""
    def loops(budget: int) -> int:
        wrapped = _wrapped(envs["stairs"], budget)
        state = jax.eval_shape(wrapped.reset, jax.random.split(jax.random.PRNGKey(0), 2))
        action = jax.ShapeDtypeStruct((2, envs["stairs"].action_size), jnp.float32)
        text = str(jax.make_jaxpr(wrapped.step)(state, action))
        return text.count("while[") + text.count("scan[")
    assert loops(0) < loops(64)
