"""BipedEnv end to end: reset, termination, NaN handling, the respawning wrapper, to_mujoco,
and bad input."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import make_levels, quat_from_rpy, sole_bottoms, stack, with_env_info, with_qpos_qvel

import mjx_biped
from mjx_biped import curriculum, paths, terrain, wrappers
from mjx_biped.config import EnvConfig

K_RESPAWNS = 8  # wrapper steps with forced episode ends


def spawn_offset(qpos: np.ndarray, spawn: np.ndarray) -> tuple[float, float]:
    """The base's offset from a tile's spawn pose (x, y, yaw): along and across its heading."""
    off, h = np.asarray(qpos[:2]) - spawn[:2], spawn[2]
    return (float(off[0] * np.cos(h) + off[1] * np.sin(h)),
            float(-off[0] * np.sin(h) + off[1] * np.cos(h)))


# ---------------------------------------------------------------------------- reset


def test_reset_spawns_on_the_tile_of_its_level(env, reset_at) -> None:
    for diff in (1, 2):
        for seed in range(3):
            s = reset_at(jax.random.PRNGKey(seed), make_levels(diff, guide=0.4, perturb=70.0))
            info = s.info["env"]
            row = list(env.grid.levels).index(diff)
            v = int(info.variant)
            assert 0 <= v < env.grid.n_variants
            spawn = env.grid.spawn[row, v]
            qpos = np.asarray(s.pipeline_state.qpos)
            # At the tile's spawn, moved only sideways (across its heading) within
            # spawn_lateral, and facing its heading within spawn_yaw.
            along, side = spawn_offset(qpos, spawn)
            assert abs(along) < 1e-5 and abs(side) <= env.cfg.spawn_lateral + 1e-6
            yaw = 2 * np.arctan2(qpos[6], qpos[3])
            assert abs(yaw - spawn[2]) <= env.cfg.spawn_yaw + 1e-6
            ground = float(env.grid.height_at(qpos[0], qpos[1]))
            assert qpos[2] == pytest.approx(ground + env.nominal_height, abs=1e-5)
            assert float(info.path_length) == pytest.approx(env.grid.path_length[row, v])
            assert float(info.progress) == pytest.approx(0.0, abs=0.05)
            assert int(info.steps) == 0 and float(s.done) == 0.0 and float(s.reward) == 0.0
            # Levels held as given.
            assert int(info.levels.difficulty) == diff
            assert float(info.levels.guide) == pytest.approx(0.4)
            assert float(info.levels.perturb) == pytest.approx(70.0)
            # Soles on the ground at spawn (the nominal height is sole-on-ground).
            b = sole_bottoms(env.mj_model, qpos, env.robot.sole_geoms)
            assert np.abs(b[:4] - ground).max() < 2e-3
            assert set(s.metrics) == set(env.metric_names())


def test_spawn_jitter_makes_each_episode_start_somewhere_else(env, reset_at) -> None:
    """Resets on one tile start at distinct poses spread over the configured ranges; the
    jitter draws from its own key, so the tile drawn is the one drawn without it."""
    assert env.cfg.spawn_lateral == 0.05 and env.cfg.spawn_yaw == 0.1  # the defaults
    side, turn = [], []
    for seed in range(24):
        key = jax.random.PRNGKey(seed)
        s = reset_at(key, make_levels(1))
        v = int(s.info["env"].variant)
        # The variant comes from the key's first split, as before the jitter existed.
        _, k_variant = jax.random.split(key)
        assert v == int(jax.random.randint(k_variant, (), 0, env.grid.n_variants))
        spawn = env.grid.spawn[0, v]
        qpos = np.asarray(s.pipeline_state.qpos)
        side.append(spawn_offset(qpos, spawn)[1])
        turn.append(2 * np.arctan2(qpos[6], qpos[3]) - spawn[2])
    side, turn = np.array(side), np.array(turn)
    assert np.all(np.abs(side) <= 0.05 + 1e-6) and np.all(np.abs(turn) <= 0.1 + 1e-6)
    # Uniform over (-a, a): both signs, and spread (the std of U(-1, 1) is 0.577).
    assert side.min() < -0.02 and side.max() > 0.02 and np.std(side) > 0.3 * 0.05
    assert turn.min() < -0.04 and turn.max() > 0.04 and np.std(turn) > 0.3 * 0.1
    assert len(set(np.round(side, 6))) == 24


def test_jitter_pose_is_the_identity_at_zero_and_moves_across_the_heading() -> None:
    pose = jnp.array([1.0, 2.0, 0.7])
    for seed in range(5):
        key = jax.random.PRNGKey(seed)
        np.testing.assert_allclose(paths.jitter_pose(key, pose, 0.0, 0.0), pose)
        moved = np.asarray(paths.jitter_pose(key, pose, 0.1, 0.0))
        d = moved[:2] - np.asarray(pose[:2])
        assert abs(d[0] * np.cos(0.7) + d[1] * np.sin(0.7)) < 1e-6  # none along the heading
        assert 0.0 < np.hypot(*d) <= 0.1 + 1e-6 and moved[2] == pytest.approx(0.7)


@pytest.mark.parametrize("key,value", [("spawn_lateral", -0.01), ("spawn_lateral", 0.5),
                                       ("spawn_yaw", -0.1), ("spawn_yaw", 1.0),
                                       ("spawn_yaw", float("nan"))])
def test_bad_spawn_jitter_is_a_one_line_error(key: str, value: float) -> None:
    from mjx_biped.training import UsageError, resolve_config

    msg = r"spawn_lateral must be in 0..0.2 m and spawn_yaw in 0..0.5 rad"
    with pytest.raises(UsageError, match=msg):
        resolve_config("flat", [f"env.{key}={value}"], on_cpu=True)
    with pytest.raises(ValueError, match=msg):
        mjx_biped.make_env("flat", dataclasses.replace(EnvConfig(), **{key: value}))


# One bad setting per section of EnvConfig, and the words its message must hold.
BAD_ENV_SETTINGS = [
    ("sim.substeps=0", "sim.substeps must be >= 1"),
    ("sim.control_hz=0", "sim.control_hz must be > 0 Hz"),
    ("sim.impl=cuda", "sim.impl must be one of jax, warp"),
    ("sim.model_dir=/no/such/folder", "sim.model_dir must be a folder holding scene.xml"),
    ("terrain.n_variants=0", "terrain.n_variants must be >= 1"),
    ("terrain.layout=test", "terrain.layout must be one of train, eval"),
    ("terrain.levels=(10,)", "must name terrain.n_levels (10) difficulties"),
    ("terrain.n_levels=13", "terrain.n_levels must be in 1..12"),
    ("gait.step_time=0", "gait.step_time must give at least 2 control steps"),
    ("gait.foot_lift=-0.1", "gait.foot_lift must be >= 0 m"),
    ("gait.step_length=3", "target walk out of reach"),
    ("guide.joint_kp=-1", "guide.joint_kp must be >= 0"),
    ("guide.base_kd_lin=1,2,-3", "guide.base_kd_lin must be 3 gains >= 0"),
    ("guide.max_lift=-0.5", "guide.max_lift must be >= 0"),
    ("guide.max_push=inf", "guide.max_push must be >= 0"),
    ("guide.max_righting=nan", "guide.max_righting must be >= 0"),
    ("guide.base_zero_at=1", "guide.base_zero_at must be a guide level in"),
    ("perturb.rate_hz=500", "perturb.rate_hz must be in 0..sim.control_hz (120)"),
    ("perturb.duration_steps=0", "perturb.duration_steps must be >= 1"),
    ("perturb.torque_scale=-1", "perturb.torque_scale must be >= 0"),
    ("rewards.goal_c=-2", "rewards.goal_c must be >= 0"),
    ("rewards.act_w=0.1", "rewards.act_w must be <= 0"),
    ("rewards.foothold_w=0.2", "rewards.foothold_w must be <= 0 (a cost)"),
    ("rewards.pos_w=nan", "rewards.pos_w must be finite"),
    ("termination.time_limit=0", "termination.time_limit must be > 0 s"),
    ("termination.leg_depth=-0.01", "termination.leg_depth must be >= 0 m"),
    ("termination.max_tilt=4", "termination.max_tilt must be in (0, pi]"),
    ("goal_speed=-1", "goal_speed must be >= 0 m/s"),
    ("spawn_height=-0.1", "spawn_height must be in 0..0.5 m"),
    ("curriculum.guide_decay=1.5", "curriculum.guide_decay must be in (0, 1)"),
    ("depth.width=0", "depth.width"),
    ("path_obs.lookahead=(11,)", "path_obs.lookahead must be distances in 0..10 m"),
]


@pytest.mark.parametrize("override,words", BAD_ENV_SETTINGS, ids=[b[0] for b in BAD_ENV_SETTINGS])
def test_check_config_names_the_bad_setting(override: str, words: str) -> None:
    from mjx_biped import config as config_lib
    from mjx_biped.env import check_config

    cfg = config_lib.with_overrides(EnvConfig(), [override])
    with pytest.raises(ValueError) as e:
        check_config(cfg)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_check_config_gives_every_problem_at_once_and_passes_the_presets() -> None:
    from mjx_biped import config as config_lib
    from mjx_biped import presets
    from mjx_biped.env import check_config
    from mjx_biped.training import UsageError, resolve_config

    bad = config_lib.with_overrides(EnvConfig(), ["sim.substeps=0", "goal_speed=-1",
                                                  "termination.leg_depth=-1"])
    with pytest.raises(ValueError) as e:
        check_config(bad)
    assert [p.split(" must ")[0] for p in str(e.value).split("; ")] == [
        "sim.substeps", "termination.leg_depth", "goal_speed"]
    assert mjx_biped.check_config is check_config  # the public name
    for name in presets.ABLATIONS:  # every preset, and the defaults, are valid configs
        check_config(presets.apply(name, EnvConfig()))
    # train.py and make_env refuse alike, before any heightfield is generated.
    with pytest.raises(UsageError, match="termination.time_limit must be > 0 s"):
        resolve_config("stairs", ["env.termination.time_limit=0"], on_cpu=True)
    with pytest.raises(ValueError, match="perturb.duration_steps must be >= 1"):
        mjx_biped.make_env("stairs", config_lib.with_overrides(
            EnvConfig(), ["perturb.duration_steps=0"]))


def test_default_reset_uses_config_levels(env) -> None:
    cfg = env.cfg
    init = curriculum.initial_levels(cfg)
    assert int(init.difficulty) == cfg.terrain.initial_difficulty == 1
    assert float(init.guide) == cfg.guide.initial_level == 1.0
    assert float(init.perturb) == cfg.perturb.initial_magnitude == 50.0
    assert int(init.stage) == 1 and int(init.streak) == 0
    # reset and reset_at build the same state tree (shapes and dtypes, traced only).
    a = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    b = jax.eval_shape(env.reset_at, jax.random.PRNGKey(0), init)
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert all(x.shape == y.shape and x.dtype == y.dtype for x, y in
               zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    assert a.info["env"].levels.difficulty.dtype == jnp.int32


# ---------------------------------------------------------------------------- termination


def test_success_at_the_path_end(env, start, rollout) -> None:
    info = start.info["env"]
    row, v = 0, int(info.variant)
    path = env.grid.path[row, v, : env.grid.path_n[row, v]]  # the grid pads with the last point
    end, before = path[-1], path[-2]
    direction = (end - before) / np.linalg.norm(end - before)
    qpos = np.array(start.pipeline_state.qpos)
    qpos[:2] = end + 0.05 * direction  # just past the success point, still on the surface
    assert float(env.grid.height_at(qpos[0], qpos[1])) == pytest.approx(0.0)
    _, rec = rollout(with_qpos_qvel(start, qpos), n=1)
    m = {k: v[0] for k, v in rec["metrics"].items()}
    assert rec["done"][0] == 1.0
    assert m["success"] == 1.0 and m["fall"] == 0.0 and m["nonfinite"] == 0.0
    assert m["distance"] >= float(info.path_length) - 1e-3
    assert m["distance_frac"] == pytest.approx(1.0)
    assert rec["truncation"][0] == 1.0  # success is not a terminal state for the value
    # One step earlier on the path it is not done.
    qpos[:2] = path[-20]
    _, rec = rollout(with_qpos_qvel(start, qpos), n=1)
    assert rec["done"][0] == 0.0 and rec["metrics"]["success"][0] == 0.0


def _past_end_progress(grid: terrain.TerrainGrid) -> tuple[np.ndarray, np.ndarray]:
    """Progress (env's projection) of a point 5 cm past each tile's path end, and lengths."""
    project = jax.jit(jax.vmap(jax.vmap(lambda p, c, xy: paths.project(p, c, xy)[0])))
    n = grid.path_n[..., None]
    last = np.take_along_axis(grid.path, (n - 1)[..., None].repeat(2, -1), axis=2)[:, :, 0]
    prev = np.take_along_axis(grid.path, (n - 2)[..., None].repeat(2, -1), axis=2)[:, :, 0]
    u = (last - prev) / np.linalg.norm(last - prev, axis=-1, keepdims=True)
    progress = project(jnp.asarray(grid.path), jnp.asarray(grid.path_cum),
                       jnp.asarray(last + 0.05 * u, jnp.float32))
    return np.asarray(progress), grid.path_length


def test_path_end_is_reachable_on_every_tile(env) -> None:
    """Past the end, the projected progress equals the path length exactly (float32), so
    `progress >= path_length` can fire. Summing cum + t * |segment| fell a few ulp short on
    about a third of the tiles (flat d10/d12 here), which made success unreachable there."""
    grids = [env.grid, terrain.build_grid("flat", 2, 4, 0, layout="train", levels=[10, 12])]
    for grid in grids:
        progress, length = _past_end_progress(grid)
        assert np.all(progress >= length), (progress - length)
        np.testing.assert_array_equal(length, grid.path_cum[..., -1])


def _airborne(env, start, rpy=(0.0, 0.0, 0.0), base_z: float | None = None,
              fold: bool = False) -> np.ndarray:
    """qpos at the spawn with a base orientation, raised so no sole touches (or at base_z)."""
    qpos = np.array(start.pipeline_state.qpos, np.float64)
    qpos[3:7] = quat_from_rpy(*rpy)
    if fold:  # knees up: hips flexed, knees bent, so the feet sit just under the hips
        j = {n: i for i, n in enumerate(mjx_biped.robot.JOINT_NAMES)}
        for side in ("right", "left"):
            qpos[env.robot.joint_qpos[j[f"{side}_hip_pitch"]]] = -1.6
            qpos[env.robot.joint_qpos[j[f"{side}_knee"]]] = 2.3
            qpos[env.robot.joint_qpos[j[f"{side}_ankle_pitch"]]] = -0.7
    if base_z is None:
        qpos[2] += 0.02 - sole_bottoms(env.mj_model, qpos, env.robot.sole_geoms).min()
    else:
        qpos[2] = base_z
    assert sole_bottoms(env.mj_model, qpos, env.robot.sole_geoms).min() > 0.01
    return qpos


def _one_step(rollout, start, qpos, guide: float = 0.0) -> dict:
    s = with_qpos_qvel(start, qpos, np.zeros_like(start.pipeline_state.qvel))
    s = with_env_info(s, levels=make_levels(1, guide=guide, perturb=0.0))
    _, rec = rollout(s, n=1)
    return {k: (v[0] if not isinstance(v, dict) else {n: x[0] for n, x in v.items()})
            for k, v in rec.items()}


def test_fall_on_low_base(env, start, rollout) -> None:
    qpos = _airborne(env, start, base_z=0.53, fold=True)
    r = _one_step(rollout, start, qpos)
    assert r["obs"][mjx_biped.sensing.STATE_SLICES["height"]][0] < env.cfg.termination.min_height
    assert r["done"] == 1.0 and r["metrics"]["fall"] == 1.0
    assert r["metrics"]["success"] == 0.0 and r["truncation"] == 0.0
    # The same folded pose held up at 0.6 m is not a fall.
    r = _one_step(rollout, start, _airborne(env, start, base_z=0.62, fold=True))
    assert r["done"] == 0.0 and r["metrics"]["fall"] == 0.0


@pytest.mark.parametrize("rpy, falls", [
    ((1.0, 0.0, 0.0), True), ((-1.0, 0.0, 0.0), True), ((0.0, 0.95, 0.0), True),
    ((0.0, -0.95, 0.0), True), ((0.6, 0.0, 0.0), False), ((0.0, -0.6, 0.3), False),
])
def test_fall_on_tilt(env, start, rollout, rpy, falls: bool) -> None:
    r = _one_step(rollout, start, _airborne(env, start, rpy))
    assert r["metrics"]["fall"] == float(falls)
    assert r["done"] == float(falls)
    assert r["metrics"]["nonfinite"] == 0.0


def test_fall_into_a_pit_is_told_from_a_fall_on_the_surface(env, start, rollout) -> None:
    on_surface = _one_step(rollout, start, _airborne(env, start, (1.0, 0.0, 0.0)))
    assert on_surface["metrics"]["fall"] == 1.0 and on_surface["metrics"]["fall_pit"] == 0.0
    # The same tipped robot beside the path, its soles half a metre down in the pit.
    qpos = _airborne(env, start, (1.0, 0.0, 0.0))
    side = next(dy for dy in (1.5, -1.5, 2.0, -2.0)
                if env.grid.height_at(qpos[0], qpos[1] + dy) == terrain.PIT_DEPTH)
    qpos[1] += side
    qpos[2] -= 0.5
    assert sole_bottoms(env.mj_model, qpos, env.robot.sole_geoms).max() < terrain.IN_PIT_BELOW
    in_pit = _one_step(rollout, start, qpos)
    assert in_pit["metrics"]["fall"] == 1.0 and in_pit["metrics"]["fall_pit"] == 1.0


def test_timeout_ends_the_episode(env, start, rollout) -> None:
    s = with_env_info(start, steps=jnp.int32(env.cfg.episode_steps - 1))
    _, rec = rollout(s, n=1)
    assert rec["done"][0] == 1.0 and rec["metrics"]["timeout"][0] == 1.0
    assert rec["truncation"][0] == 1.0 and rec["metrics"]["fall"][0] == 0.0
    assert env.cfg.episode_steps == 2400


def test_nan_state_is_caught(env, start, rollout) -> None:
    qvel = np.array(start.pipeline_state.qvel)
    qvel[env.robot.joint_qvel[3]] = np.nan
    _, rec = rollout(with_qpos_qvel(start, qvel=qvel), n=1)
    assert not np.all(np.isfinite(rec["qvel"][0]))  # the physics did go bad
    assert rec["done"][0] == 1.0
    m = {k: v[0] for k, v in rec["metrics"].items()}
    assert m["nonfinite"] == 1.0
    assert m["fall"] == 0.0 and m["success"] == 0.0 and m["timeout"] == 0.0
    assert np.all(np.isfinite(rec["obs"][0])) and rec["obs_finite"][0]  # state and depth
    assert np.isfinite(rec["reward"][0]) and rec["reward"][0] == 0.0
    assert all(np.isfinite(v) for v in m.values())
    assert rec["truncation"][0] == 0.0


# ---------------------------------------------------------------------------- wrapper


@pytest.fixture(scope="module")
def wrapped_run(env):
    """jit: wrapper.reset_at, then one wrapper step per row of the (K, N) masks. Before each
    step the envs in `nan` get a NaN joint velocity, those in `timeout` reach the time limit
    and those in `success` are put just past their path end."""
    w = wrappers.wrap_for_training(env)
    nv = env.mj_model.nv
    grid = env.grid
    past_end = np.zeros(grid.path.shape[:2] + (2,), np.float32)  # (L, V, 2)
    for li in range(grid.n_levels):
        for v in range(grid.n_variants):
            p = grid.path[li, v, : grid.path_n[li, v]]
            u = (p[-1] - p[-2]) / np.linalg.norm(p[-1] - p[-2])
            past_end[li, v] = p[-1] + 0.05 * u
    past_end = jnp.asarray(past_end)

    def run(rng, levels, nan, timeout, success):
        state = w.reset_at(rng, levels)

        def body(s, masks):
            nan_k, timeout_k, success_k = masks
            data, info = s.pipeline_state, s.info["env"]
            qvel = jnp.where(nan_k[:, None], jnp.full((1, nv), jnp.nan), data.qvel)
            xy = jnp.where(success_k[:, None], past_end[info.row, info.variant], data.qpos[:, :2])
            steps = jnp.where(timeout_k, env.cfg.episode_steps - 1, info.steps)
            s = s.replace(pipeline_state=data.replace(qvel=qvel, qpos=data.qpos.at[:, :2].set(xy)),
                          info={**s.info, "env": info.replace(steps=steps)})
            s = w.step(s, jnp.zeros((nan_k.shape[0], env.action_size)))
            d, e = s.pipeline_state, s.info["env"]
            rec = {
                "done": s.done, "reward": s.reward, "metrics": s.metrics,
                "episode_done": s.info["episode_done"],
                "finite": jnp.all(jnp.isfinite(d.qpos), axis=1) & jnp.all(
                    jnp.isfinite(d.qvel), axis=1),
                "obs_finite": jnp.all(jnp.stack([jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)),
                                                         axis=1)
                                                 for x in jax.tree_util.tree_leaves(s.obs)]),
                                      axis=0),
                "qpos": d.qpos, "levels": e.levels, "row": e.row, "variant": e.variant,
                "steps": e.steps, "length": s.info["episode_metrics"]["length"],
            }
            return s, rec

        return state, jax.lax.scan(body, state, (nan, timeout, success))[1]

    return jax.jit(run)


LEVELS = [make_levels(2, 0.5, 100.0, stage=2, streak=1),  # NaN every step
          make_levels(1, 0.0, 1000.0, stage=3, streak=2),  # time limit every step
          make_levels(2, 0.3, 0.0, stage=2, streak=0),  # NaN every step
          make_levels(1, 1.0, 0.0, stage=1, streak=0),  # left alone: never done
          make_levels(1, 1.0, 50.0, stage=1, streak=0)]  # success, timeout, 3 successes, ...
N_ENVS = len(LEVELS)
NAN = np.zeros((K_RESPAWNS, N_ENVS), bool)
NAN[:, [0, 2]] = True
TIMEOUT = np.zeros((K_RESPAWNS, N_ENVS), bool)
TIMEOUT[:, 1] = True
SUCCESS = np.zeros((K_RESPAWNS, N_ENVS), bool)
SUCCESS[[0, 2, 3, 4], 4] = True
TIMEOUT[[1, 5, 6, 7], 4] = True
FORCED = NAN | TIMEOUT | SUCCESS


@pytest.fixture(scope="module")
def respawns(wrapped_run):
    rng = jax.random.split(jax.random.PRNGKey(7), N_ENVS)
    first, rec = wrapped_run(rng, stack(LEVELS), jnp.asarray(NAN), jnp.asarray(TIMEOUT),
                             jnp.asarray(SUCCESS))
    return first, jax.tree_util.tree_map(np.asarray, rec)


def test_wrapper_reset_at_holds_per_env_levels(respawns) -> None:
    first, _ = respawns
    got = first.info["env"].levels
    for i, lv in enumerate(LEVELS):
        for field in ("difficulty", "guide", "perturb", "stage", "streak"):
            assert np.asarray(getattr(got, field))[i] == pytest.approx(float(getattr(lv, field)))
    assert first.obs["state"].shape == (N_ENVS, 51)
    np.testing.assert_array_equal(first.info["episode_done"], 0.0)


def test_wrapper_respawns_done_envs(env, respawns) -> None:
    _, rec = respawns
    m = rec["metrics"]
    # Forced envs end that step and come back fresh; env 3 keeps its one episode.
    np.testing.assert_array_equal(rec["done"], FORCED.astype(np.float32))
    np.testing.assert_array_equal(rec["episode_done"], rec["done"])
    np.testing.assert_array_equal(m["nonfinite"], NAN.astype(np.float32))
    np.testing.assert_array_equal(m["timeout"], TIMEOUT.astype(np.float32))
    np.testing.assert_array_equal(m["success"], SUCCESS.astype(np.float32))
    np.testing.assert_array_equal(m["fall"], 0.0)
    # The NaN envs come back with a finite state, observation and reward.
    assert np.all(rec["finite"]) and np.all(rec["obs_finite"]) and np.all(np.isfinite(rec["reward"]))
    np.testing.assert_array_equal(rec["steps"][FORCED], 0)
    np.testing.assert_array_equal(rec["steps"][:, 3], np.arange(1, K_RESPAWNS + 1))
    np.testing.assert_array_equal(rec["length"][FORCED], 1.0)  # one-step episodes
    np.testing.assert_array_equal(rec["length"][:, 3], np.arange(1, K_RESPAWNS + 1))


def test_wrapper_respawn_keeps_per_env_levels(env, respawns) -> None:
    """Each respawn is at the env's own levels, moved only by the curriculum rule on the
    episode's outcome: failures keep d, f, p and stage and reset the streak; three
    successes in a row raise the difficulty."""
    _, rec = respawns
    for i, lv in enumerate(LEVELS):
        expected = lv
        for k in range(K_RESPAWNS):
            if FORCED[k, i]:
                expected = curriculum.update(env.cfg, expected, jnp.bool_(SUCCESS[k, i]))
            got = jax.tree_util.tree_map(lambda x, k=k, i=i: x[k, i], rec["levels"])
            for field in ("difficulty", "guide", "perturb", "stage", "streak"):
                assert float(getattr(got, field)) == pytest.approx(
                    float(getattr(expected, field))), (i, k, field)
    # Spelled out: failures leave everything but the streak.
    for i in (0, 1, 2):
        for field in ("difficulty", "guide", "perturb", "stage"):
            np.testing.assert_allclose(getattr(rec["levels"], field)[:, i],
                                       float(getattr(LEVELS[i], field)))
        np.testing.assert_array_equal(rec["levels"].streak[:, i], 0)
    np.testing.assert_array_equal(rec["levels"].streak[:, 4], [1, 0, 1, 2, 0, 0, 0, 0])
    np.testing.assert_array_equal(rec["levels"].difficulty[:, 4], [1, 1, 1, 1, 2, 2, 2, 2])
    # Env 3 never ended: its levels are untouched.
    np.testing.assert_array_equal(rec["levels"].stage[:, 3], 1)
    np.testing.assert_allclose(rec["levels"].guide[:, 3], 1.0)


def test_wrapper_respawns_on_a_fresh_tile_of_its_difficulty(env, respawns) -> None:
    _, rec = respawns
    levels = list(env.grid.levels)
    for k in range(K_RESPAWNS):
        for i in np.flatnonzero(FORCED[k]):
            row = levels.index(int(rec["levels"].difficulty[k, i]))
            assert rec["row"][k, i] == row
            spawn = env.grid.spawn[row, rec["variant"][k, i]]
            along, side = spawn_offset(rec["qpos"][k, i], spawn)
            assert abs(along) < 1e-5 and abs(side) <= env.cfg.spawn_lateral + 1e-6
            assert rec["qpos"][k, i, 2] == pytest.approx(env.nominal_height, abs=1e-5)
    # The tile variant is redrawn: over the respawns each always-forced env sees both.
    for i in (0, 1, 2, 4):
        assert len(set(rec["variant"][:, i].tolist())) >= 2, i
    assert len(set(rec["variant"][:, 3].tolist())) == 1  # the running env keeps its tile


def test_wrap_for_training_rejects_unsupported_options(env) -> None:
    with pytest.raises(ValueError, match="action_repeat"):
        wrappers.wrap_for_training(env, action_repeat=2)
    with pytest.raises(ValueError, match="randomization_fn"):
        wrappers.wrap_for_training(env, randomization_fn=lambda s: s)
    w = wrappers.wrap_for_training(env, episode_length=1000)
    assert w.action_size == 12 and w.unwrapped is env


# ---------------------------------------------------------------------------- to_mujoco


def test_to_mujoco_matches_each_env_of_a_batch(env, reset_at) -> None:
    states = [reset_at(jax.random.PRNGKey(i), make_levels(1 + i % 2)) for i in range(3)]
    batch = stack(states)
    for i, s in enumerate(states):
        m, d = env.to_mujoco(batch, i)
        assert isinstance(m, mujoco.MjModel) and isinstance(d, mujoco.MjData)
        np.testing.assert_array_equal(d.qpos, np.asarray(s.pipeline_state.qpos, np.float64))
        np.testing.assert_allclose(d.xpos, np.asarray(batch.pipeline_state.xpos[i]), atol=1e-4)
        np.testing.assert_allclose(d.geom_xpos, np.asarray(s.pipeline_state.geom_xpos), atol=1e-4)
        # Unbatched call gives the same.
        _, d1 = env.to_mujoco(s)
        np.testing.assert_array_equal(d1.qpos, d.qpos)
    # The three envs really differ (two difficulties: tiles far apart).
    xs = [float(s.pipeline_state.qpos[0]) for s in states]
    assert max(xs) - min(xs) > 10.0


def test_to_mujoco_model_has_the_terrain(env) -> None:
    m = env.mj_model
    hf = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
    nrow, ncol = m.hfield_nrow[hf], m.hfield_ncol[hf]
    assert (ncol, nrow) == env.grid.heights.shape
    # MuJoCo's own height (a ray straight down) at grid points inside uniform patches of
    # surface and of pit equals the grid's, and the env's bilinear lookup agrees.
    h = env.grid.heights
    flat = (h[1:-1, 1:-1] == h[:-2, 1:-1]) & (h[1:-1, 1:-1] == h[2:, 1:-1]) & (
        h[1:-1, 1:-1] == h[1:-1, :-2]) & (h[1:-1, 1:-1] == h[1:-1, 2:])
    surface = np.argwhere(flat & (h[1:-1, 1:-1] == 0.0)) + 1
    pit = np.argwhere(flat & (h[1:-1, 1:-1] == terrain.PIT_DEPTH)) + 1
    assert len(surface) > 1000 and len(pit) > 1000
    rng = np.random.default_rng(0)
    picks = np.concatenate([surface[rng.choice(len(surface), 4)], pit[rng.choice(len(pit), 4)]])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    geomid = np.zeros(1, np.int32)
    for ix, iy in picks:
        x, y = ix * env.grid.cell, iy * env.grid.cell
        dist = mujoco.mj_ray(m, d, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1,
                             -1, geomid)
        assert geomid[0] == env.robot.terrain_geom
        assert 5.0 - dist == pytest.approx(float(h[ix, iy]), abs=1e-3)
        assert float(paths.ground_height(jnp.asarray(h), env.grid.cell, jnp.zeros(2),
                                         jnp.array([x, y]))) == pytest.approx(float(h[ix, iy]),
                                                                             abs=1e-5)


# ---------------------------------------------------------------------------- bad input


def test_unknown_terrain_names_the_valid_ones() -> None:
    with pytest.raises(ValueError) as e:
        mjx_biped.make_env("lava")
    for name in terrain.TERRAINS:
        assert name in str(e.value)
    assert "lava" in str(e.value)
    assert len(terrain.TERRAINS) == 5


def test_wrong_action_shape_raises_at_trace_time(env, start) -> None:
    for shape in [(11,), (13,), (4, 12), ()]:
        with pytest.raises(ValueError, match=r"\(12,\)"):
            env.step(start, jnp.zeros(shape))
        with pytest.raises(ValueError, match=r"\(12,\)"):
            jax.jit(env.step)(start, jnp.zeros(shape))


def test_bad_terrain_override_raises() -> None:
    with pytest.raises(TypeError):
        mjx_biped.make_env("flat", n_level=2)  # not a TerrainConfig field


def test_bad_height_from_is_a_one_line_error() -> None:
    from mjx_biped.training import UsageError, resolve_config

    msg = r"height_from must be one of walkway, terrain, got 'floor'"
    with pytest.raises(UsageError, match=msg):
        resolve_config("gaps", ["env.height_from=floor"], on_cpu=True)
    with pytest.raises(ValueError, match=msg):
        mjx_biped.make_env("gaps", dataclasses.replace(EnvConfig(), height_from="floor"))
