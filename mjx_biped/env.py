"""BipedEnv: reset / step on MJX states, a thin orchestrator over the package's modules.

`make_env` builds the MuJoCo model once (MJCF + the terrain tile grid in the heightfield),
puts it on the device and keeps only static things on the env object. Everything that
changes lives in the `State`: the `mjx.Data` (as `pipeline_state`), the observation and,
under `info["env"]`, one typed `EnvInfo` with the episode bookkeeping and the curriculum
levels. `reset` and `step` are pure, jittable and vmappable; Brax PPO drives them through
`wrappers.wrap_for_training`, which owns the auto-reset.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from flax import struct
from mujoco import mjx

from mjx_biped import curriculum, gait, guide, paths, rewards, sensing, terrain
from mjx_biped.config import EnvConfig, SimConfig, TerminationConfig
from mjx_biped.robot import SIDES, TERRAIN_GEOM, TERRAIN_HFIELD, Robot, model_dir, resolve

OBS_STATE = "state"
OBS_DEPTH = "pixels/depth"  # Brax's vision PPO keeps "pixels/" keys out of normalisation
# The critic's own input (EnvConfig.critic_levels): obs["state"] + the curriculum levels.
OBS_PRIVILEGED = "privileged_state"


@struct.dataclass
class EnvInfo:
    """Per-env bookkeeping carried in `State.info["env"]`."""

    rng: jax.Array
    levels: curriculum.Levels
    row: jax.Array  # int32, row of the terrain grid (its difficulty) this episode runs on
    variant: jax.Array  # int32, column of the terrain grid this episode runs on
    gait: gait.GaitState
    perturb: guide.PerturbState
    contact: jax.Array  # (8,) bool, sole contacts after the last step
    steps: jax.Array  # int32, control steps in this episode
    progress: jax.Array  # m along the path (projection of the base)
    max_progress: jax.Array  # m, furthest progress this episode
    path_length: jax.Array  # m
    depth: jax.Array  # (H, W, 1) last depth image, held between 20 Hz updates ((0,0,1) if off)


@dataclasses.dataclass(frozen=True)
class TerrainTables:
    """The terrain grid as device arrays the step indexes per env."""

    heights: jax.Array  # (NX, NY) m
    base_ground: jax.Array  # (NX, NY) m, what the base height is measured from (height_from)
    origin: jax.Array  # (2,) world xy of heights[0, 0]
    cell: float
    levels: jax.Array  # (L,) difficulty of each grid row
    path: jax.Array  # (L, V, P, 2)
    path_cum: jax.Array  # (L, V, P)
    path_length: jax.Array  # (L, V)
    spawn: jax.Array  # (L, V, 3) x, y, yaw


def _hfield_layout(spec: mujoco.MjSpec, grid: terrain.TerrainGrid) -> np.ndarray:
    """Size the scene's hfield and place its geom for the grid; returns the elevation data.

    MuJoCo stores elevation normalised to [0, 1] and scaled by size[2] above the geom's z:
    the geom sits at the grid's lowest height and size[2] spans its range.
    """
    heights = np.asarray(grid.heights, np.float64)
    nx, ny = heights.shape
    lo, hi = float(heights.min()), float(heights.max())
    span = max(hi - lo, 1e-3)
    hf = spec.hfield(TERRAIN_HFIELD)
    hf.nrow, hf.ncol = ny, nx  # MuJoCo rows run along y, columns along x
    rx, ry = (nx - 1) * grid.cell / 2, (ny - 1) * grid.cell / 2
    hf.size = [rx, ry, span, 0.1]
    spec.geom(TERRAIN_GEOM).pos = [rx, ry, lo]  # the grid's heights[0, 0] is at world (0, 0)
    elevation = ((heights.T - lo) / span).astype(np.float32).ravel()
    hf.userdata = elevation  # already in [0, 1]; written again after compiling, exactly
    return elevation


# Contacts MJX's heightfield collider emits per sphere; scene.xml's max_contact_points (32)
# is the eight corner soles' share.
HFIELD_PAIR_CONTACTS = 4


def _add_mid_soles(spec: mujoco.MjSpec) -> None:
    """sim.sole_spheres=6: a sphere of the sole class midway between each heel and toe
    sphere, on both edges of both feet (named <side>_sole_mid_<edge>), and MJX's contact cap
    grown by their share. Not in SOLE_NAMES, so not in the state's contacts."""
    default = spec.find_default("sole")
    for side in SIDES:
        foot = spec.body(f"{side}_foot")
        for edge in ("left", "right"):
            front = spec.geom(f"{side}_sole_front_{edge}").pos
            back = spec.geom(f"{side}_sole_back_{edge}").pos
            mid = foot.add_geom(default)
            mid.name = f"{side}_sole_mid_{edge}"
            mid.pos = (front + back) / 2
    cap = spec.numeric("max_contact_points")
    cap.data = [cap.data[0] + HFIELD_PAIR_CONTACTS * 2 * len(SIDES)]


def build_model(cfg: EnvConfig, grid: terrain.TerrainGrid,
                edit: Callable[[mujoco.MjSpec], None] | None = None) -> mujoco.MjModel:
    """Compile scene.xml with the terrain grid and the config's physics settings.

    `edit` may change the spec before compiling; render.py adds render-only geoms that way
    (the simulator never passes one).
    """
    spec = mujoco.MjSpec.from_file(str(model_dir(cfg.sim.model_dir) / "scene.xml"))
    elevation = _hfield_layout(spec, grid)
    spec.option.timestep = cfg.sim.timestep
    spec.option.iterations = cfg.sim.solver_iterations
    spec.option.ls_iterations = cfg.sim.ls_iterations
    if cfg.sim.sole_spheres == 6:
        _add_mid_soles(spec)
    if edit is not None:
        edit(spec)
    model = spec.compile()
    hf = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, TERRAIN_HFIELD)
    adr = model.hfield_adr[hf]
    model.hfield_data[adr: adr + elevation.size] = elevation
    return model


class BipedEnv(Env):
    """The biped on one terrain type; each env of a batch on its own tile and levels."""

    def __init__(self, cfg: EnvConfig, grid: terrain.TerrainGrid):
        check_config(cfg)  # also for a BipedEnv built around a grid of one's own
        self.cfg = cfg
        self.grid = grid
        self.mj_model = build_model(cfg, grid)
        self.robot: Robot = resolve(self.mj_model)
        # MJX defaults to jax.devices()[0], which in a multi-process run is process 0's.
        device = jax.local_devices()[0]
        self.mjx_model = mjx.put_model(self.mj_model, device=device, impl=cfg.sim.impl)
        self.trajectory = jnp.asarray(
            gait.make_trajectory(cfg.gait, self.robot, cfg.sim.control_hz))
        self.nominal_height = cfg.gait.hip_height + self.robot.hip_below_base
        # N, what the guide's effort metrics measure its forces against (guide.effort).
        self.weight = self.robot.mass * float(-self.mj_model.opt.gravity[2])
        heights = jnp.asarray(grid.heights, jnp.float32)
        self.tables = TerrainTables(
            heights=heights,
            # One device array when they are the same (flat, stairs, or height_from=terrain).
            base_ground=(heights if cfg.height_from == "terrain" or grid.walkway is grid.heights
                         else jnp.asarray(grid.walkway, jnp.float32)),
            origin=jnp.zeros(2, jnp.float32),  # the grid puts heights[0, 0] at world (0, 0)
            cell=float(grid.cell),
            levels=jnp.asarray(grid.levels, jnp.int32),
            path=jnp.asarray(grid.path, jnp.float32),
            path_cum=jnp.asarray(grid.path_cum, jnp.float32),
            path_length=jnp.asarray(grid.path_length, jnp.float32),
            spawn=jnp.asarray(grid.spawn, jnp.float32),
        )
        self._data0 = mjx.make_data(self.mjx_model, device=device)
        self._lookahead = jnp.asarray(cfg.path_obs.lookahead, jnp.float32)
        self._sole_geoms = jnp.asarray(self.robot.sole_geoms)
        self._probe_geoms = jnp.asarray(self.robot.probe_geoms)
        self._probe_local = jnp.asarray(self.robot.probe_local)
        # A landing sooner than 0.4 of a step after the last one is the lifted foot chattering.
        self._min_swing_steps = max(1, int(round(0.4 * cfg.gait.step_time * cfg.sim.control_hz)))
        self._camera_dirs = jnp.asarray(sensing.camera_directions(cfg.depth))
        # Lowest and highest surface per block of cells: each image marches its rays only
        # through the height band of the terrain in range (DepthConfig.march_band), and
        # within it where a ray's first crossing can lie (march_segments). Not built when
        # no image uses them (about a second on the full grid).
        self._height_blocks = None
        if cfg.depth.enabled and (cfg.depth.march_band or cfg.depth.march_segments):
            block = max(1, int(round(sensing.BAND_BLOCK_M / grid.cell)))
            # check_config has held march_segments to what blocks of this size need.
            self._height_blocks = sensing.make_height_blocks(
                grid.heights, block, sensing.window_block_cells(grid.cell))
        self.depth_every = int(round(cfg.sim.control_hz / cfg.depth.rate_hz))

    # ---- Brax Env interface -----------------------------------------------------------
    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """Observation shapes by key, derived from a traced reset."""
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs
        return {k: v.shape for k, v in obs.items()}

    @property
    def action_size(self) -> int:
        """12 joint torques."""
        return len(self.robot.actuator)

    @property
    def backend(self) -> str:
        """Physics backend name."""
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode at the config's initial levels."""
        return self.reset_at(rng, curriculum.initial_levels(self.cfg))

    def reset_at(self, rng: jax.Array, levels: curriculum.Levels, render: bool = True) -> State:
        """A fresh episode on a random tile of `levels.difficulty`, at the path start.

        `render=False` leaves the depth image blank (the training wrapper renders the
        respawned envs itself, so that it does not pay for an image per env per step).
        """
        rng, k_variant = jax.random.split(rng)
        n_variants = self.tables.path.shape[1]
        variant = jax.random.randint(k_variant, (), 0, n_variants)
        row = self._row(levels.difficulty)
        # Its own key, folded from the variant's, so that the variant drawn (and every
        # episode of a run without jitter) stays what it was before the jitter existed.
        spawn = paths.jitter_pose(jax.random.fold_in(k_variant, 1),
                                  self.tables.spawn[row, variant],
                                  self.cfg.spawn_lateral, self.cfg.spawn_yaw)
        ground = paths.ground_height(self.tables.heights, self.tables.cell, self.tables.origin,
                                     spawn[:2])
        r = self.robot
        qpos = jnp.zeros(self.mj_model.nq)
        qpos = qpos.at[r.root_qpos: r.root_qpos + 3].set(
            jnp.array([spawn[0], spawn[1], ground + self.nominal_height + self.cfg.spawn_height]))
        half = spawn[2] / 2
        qpos = qpos.at[r.root_qpos + 3: r.root_qpos + 7].set(
            jnp.array([jnp.cos(half), 0.0, 0.0, jnp.sin(half)]))
        gait_state = gait.initial_state()
        qpos = qpos.at[r.joint_qpos].set(self.trajectory[gait_state.index])
        data = self._data0.replace(qpos=qpos, qvel=jnp.zeros(self.mj_model.nv))
        # Kinematics only: the next mjx.step recomputes everything from qpos/qvel, so a full
        # forward (collision + constraint solve) here would be paid for nothing on every
        # auto-reset. Spawn contacts come from the sole heights above the terrain instead.
        data = mjx.kinematics(self.mjx_model, data)
        sole_xyz = data.geom_xpos[r.sole_geoms]
        contact = sensing.geometric_contacts(sole_xyz, self._ground(sole_xyz[:, :2]),
                                             r.sole_radius)
        path, cum = self.tables.path[row, variant], self.tables.path_cum[row, variant]
        progress, _, _ = paths.project(path, cum, qpos[:2])
        info = EnvInfo(
            rng=rng, levels=levels, row=row.astype(jnp.int32), variant=variant.astype(jnp.int32),
            gait=gait_state,
            perturb=guide.no_perturbation(), contact=contact, steps=jnp.int32(0),
            progress=progress, max_progress=progress,
            path_length=self.tables.path_length[row, variant],
            depth=self._blank_depth(),
        )
        if render:
            info = info.replace(depth=self.render(data))
        height = qpos[2] - self._base_ground(spawn[:2])
        obs = self._observe(data, info, contact, height,
                            path_cmd=self._path_command(path, cum, progress, qpos[:2], spawn[2]))
        metrics = {name: jnp.float32(0.0) for name in self.metric_names()}
        return State(pipeline_state=data, obs=obs, reward=jnp.float32(0.0),
                     done=jnp.float32(0.0), metrics=metrics,
                     info={"env": info, "truncation": jnp.float32(0.0)})

    def respawn(self, state: State, render: bool = True, update_levels: bool = True) -> State:
        """The next episode of this env after `state` ended: a fresh tile at its new levels.

        In the per-env curriculum mode the levels first take the episode's outcome
        (`curriculum.update`); in the global mode, or with `update_levels` False (the
        wrapper's guide_rejoin_gap rule), the wrapper has already updated them.
        """
        info = state.info["env"]
        levels = info.levels
        if self.cfg.curriculum.mode == "per_env" and update_levels:
            levels = curriculum.update(self.cfg, levels, state.metrics["success"] > 0)
        return self.reset_at(jax.random.fold_in(info.rng, 1), levels, render=render)

    def step(self, state: State, action: jax.Array, render: bool | None = None) -> State:
        """One 120 Hz control step: torques + guide + perturbation, physics, sensing, reward.

        The depth image is recomputed every `depth_every`-th step of the episode (20 Hz) and
        held in between. Under `jax.vmap` both branches of that schedule run, so the training
        wrapper passes `render=False` and renders on its own batch-wide clock instead
        (`render=True` forces an image now).
        """
        if action.shape != (self.action_size,):
            raise ValueError(
                f"action must have shape ({self.action_size},) for one env, got "
                f"{tuple(action.shape)}; jax.vmap the step over a batch")
        cfg, r, info = self.cfg, self.robot, state.info["env"]
        data: mjx.Data = state.pipeline_state
        rng, k_perturb = jax.random.split(info.rng)
        # The tile is fixed for the episode, even if a global curriculum moves the levels.
        path = self.tables.path[info.row, info.variant]
        cum = self.tables.path_cum[info.row, info.variant]

        action = jnp.clip(action, -1.0, 1.0)
        q, qd = data.qpos[r.joint_qpos], data.qvel[r.joint_qvel]
        q_target = self.trajectory[info.gait.index]
        tau_guide = guide.joint_torques(cfg.guide, info.levels.guide, q, qd, q_target)
        pos, _, rpy = sensing.base_pose(data, r)
        lin, ang = sensing.base_velocity_world(data, r)
        _, lateral, heading = paths.project(path, cum, pos[:2])
        ground = self._base_ground(pos[:2])
        guide_wrench = guide.base_wrench(cfg.guide, info.levels.guide, pos, lin, rpy, ang,
                                         heading, lateral, ground + self.nominal_height,
                                         cfg.goal_speed, self.weight)
        perturb = guide.perturb_step(cfg.perturb, info.perturb, info.levels.perturb,
                                     cfg.sim.control_hz, k_perturb)
        wrench = guide_wrench + guide.perturb_wrench(perturb)
        tau_policy = action * jnp.asarray(r.torque_limit)
        data = data.replace(
            ctrl=tau_policy,
            qfrc_applied=jnp.zeros(self.mj_model.nv).at[r.joint_qvel].set(tau_guide),
            xfrc_applied=jnp.zeros((self.mj_model.nbody, 6)).at[r.base_body].set(wrench),
        )
        data = jax.lax.fori_loop(0, cfg.sim.substeps,
                                 lambda _, d: mjx.step(self.mjx_model, d), data)
        out = self._after_physics(state, data, info, action, rng, perturb, path, cum)
        effort = guide.effort(tau_guide, tau_policy, guide_wrench, heading, self.weight)
        out = out.replace(metrics={**out.metrics, **effort})
        if not self.cfg.depth.enabled or render is False:
            return out
        if render is None:
            due = out.info["env"].steps % self.depth_every == 0
            image = jax.lax.cond(due, self.render, lambda d: out.info["env"].depth,
                                 out.pipeline_state)
        else:
            image = self.render(out.pipeline_state)
        return self.with_depth(out, image)

    # ---- depth ---------------------------------------------------------------------------
    def render(self, data: mjx.Data) -> jax.Array:
        """The (H, W, 1) depth image of one env's physics state (blank if depth is off)."""
        if not self.cfg.depth.enabled:
            return self._blank_depth()
        return sensing.depth_image(self.cfg.depth, self.mjx_model, data, self._camera_dirs,
                                   self.tables.heights, self.tables.cell, self.tables.origin,
                                   self.robot, self._height_blocks)

    def with_depth(self, state: State, image: jax.Array) -> State:
        """`state` holding `image` as its current depth image (and observation)."""
        image = jnp.where(jnp.isfinite(image), image, 1.0)  # a NaN state must not leak
        info = state.info["env"].replace(depth=image)
        obs = {**state.obs, OBS_DEPTH: image} if self.cfg.depth.enabled else state.obs
        return state.replace(obs=obs, info={**state.info, "env": info})

    @property
    def height_blocks(self) -> sensing.HeightBlocks | None:
        """The terrain's per-block (lowest, highest) heights, plain and over each block's
        neighbourhood, that the depth march reads (None unless depth and
        `depth.march_band` or `depth.march_segments` are on)."""
        return self._height_blocks

    def depth_rays(self, state: State) -> tuple[jax.Array, jax.Array]:
        """World-frame origin (3,) and unit directions (H*W, 3) of the rays the camera casts
        for one env's state, for checking the image with another ray caster."""
        pos, _, rpy = sensing.base_pose(state.pipeline_state, self.robot)
        return sensing.depth_rays(self.cfg.depth, self._camera_dirs, pos, rpy[2])

    def _blank_depth(self) -> jax.Array:
        d = self.cfg.depth
        return jnp.ones((d.height, d.width, 1) if d.enabled else (0, 0, 1), jnp.float32)

    # ---- pieces of the step ------------------------------------------------------------
    def _after_physics(self, state: State, data: mjx.Data, info: EnvInfo, action: jax.Array,
                       rng: jax.Array, perturb: guide.PerturbState, path: jax.Array,
                       cum: jax.Array) -> State:
        cfg, r = self.cfg, self.robot
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        contact = sensing.sole_contacts(data, self._sole_geoms)
        pos, _, rpy = sensing.base_pose(data, r)
        lin, _ = sensing.base_velocity_world(data, r)
        progress, lateral, heading = paths.project(path, cum, pos[:2])
        height = pos[2] - self._base_ground(pos[:2])

        # Target walk: detect the swing foot's landing, measure the step, advance the table.
        landed = gait.touchdown(info.gait, contact.reshape(2, 4), info.contact.reshape(2, 4),
                                self._min_swing_steps)
        feet = jnp.mean(data.geom_xpos[r.sole_geoms].reshape(2, 4, 3), axis=1)
        direction = jnp.array([jnp.cos(heading), jnp.sin(heading)])
        lead = jnp.dot(feet[:, :2], direction)  # right, left foot along the path direction
        swing = info.gait.swing_left.astype(jnp.int32)
        step_length = lead[swing] - lead[1 - swing]
        gait_state = gait.advance(info.gait, landed, step_length, self.trajectory.shape[0],
                                  cfg.gait.link)

        inputs = rewards.RewardInputs(
            heading_vel=jnp.dot(lin[:2], direction), goal_speed=jnp.float32(cfg.goal_speed),
            joint_pos=data.qpos[r.joint_qpos], target_pos=self.trajectory[gait_state.index],
            joint_vel=data.qvel[r.joint_qvel], height_error=height - self.nominal_height,
            roll=rpy[0], pitch=rpy[1], landed=landed, step_lengths=gait_state.last_step,
            action=action, lateral=lateral, yaw_error=paths.wrap_angle(rpy[2] - heading),
            over_edge=self._corners_over_edge(data, contact))
        reward, terms = rewards.compute(inputs, cfg.rewards)

        t = cfg.termination
        fall = (height < t.min_height) | (jnp.abs(rpy[0]) > t.max_tilt) | (
            jnp.abs(rpy[1]) > t.max_tilt)
        if t.max_lateral > 0:
            fall = fall | (jnp.abs(lateral) > t.max_lateral)
        leg_in = self.leg_in_terrain(data) if t.leg_in_terrain else jnp.bool_(False)
        fall = fall | leg_in
        success = progress >= info.path_length - t.end_margin
        steps = info.steps + 1
        timeout = steps >= cfg.episode_steps
        nonfinite = ~finite
        fall = fall & finite
        # A fall with a foot in a pit (off the path, into a gap) rather than on the surface.
        in_pit = jnp.min(data.geom_xpos[r.sole_geoms][:, 2]) < terrain.IN_PIT_BELOW
        success = success & finite & ~fall
        done = fall | success | timeout | nonfinite
        # Success and time limit end the episode without being terminal states for the value
        # function (Brax masks truncated steps), so finishing the path is never punished.
        truncation = (timeout | success) & ~fall & ~nonfinite

        max_progress = jnp.where(finite, jnp.maximum(info.max_progress, progress),
                                 info.max_progress)
        new_info = info.replace(
            rng=rng, gait=gait_state, perturb=perturb, contact=contact, steps=steps,
            progress=jnp.where(finite, progress, info.progress), max_progress=max_progress)
        obs = self._observe(data, new_info, contact, height, prev_contact=info.contact,
                            path_cmd=self._path_command(path, cum, progress, pos[:2], rpy[2]))
        obs = jax.tree_util.tree_map(lambda x: jnp.where(jnp.isfinite(x), x, 0.0), obs)
        reward = jnp.where(finite, reward, 0.0)
        terms = {k: jnp.where(finite, v, 0.0) for k, v in terms.items()}
        metrics = {
            **terms,
            "distance": new_info.max_progress,
            "distance_frac": jnp.clip(new_info.max_progress / info.path_length, 0.0, 1.0),
            "success": success.astype(jnp.float32),
            "fall": fall.astype(jnp.float32),
            "fall_pit": (fall & in_pit).astype(jnp.float32),
            "fall_leg": (fall & leg_in).astype(jnp.float32),
            "timeout": (timeout & ~fall & ~success & finite).astype(jnp.float32),
            "nonfinite": nonfinite.astype(jnp.float32),
            "difficulty": info.levels.difficulty.astype(jnp.float32),
            "guide_level": info.levels.guide,
            "perturb_level": info.levels.perturb,
        }
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done.astype(jnp.float32),
            metrics=metrics,
            info={**state.info, "env": new_info, "truncation": truncation.astype(jnp.float32)})

    def _path_command(self, path: jax.Array, cum: jax.Array, progress: jax.Array,
                      base_xy: jax.Array, base_yaw: jax.Array) -> jax.Array | None:
        """The optional path command (EnvConfig.path_obs); None when it is off."""
        if not self.cfg.path_obs.lookahead:
            return None
        return sensing.path_ahead(path, cum, progress, base_xy, base_yaw, self._lookahead)

    def _observe(self, data: mjx.Data, info: EnvInfo, contact: jax.Array, height: jax.Array,
                 prev_contact: jax.Array | None = None, path_cmd: jax.Array | None = None
                 ) -> dict[str, jax.Array]:
        prev = contact if prev_contact is None else prev_contact
        rs = sensing.robot_state(data, self.robot, contact, prev, height,
                                 gait.swing_indicators(info.gait))
        if path_cmd is not None:  # after the 51 numbers, so STATE_SLICES still hold
            rs = jnp.concatenate([rs, path_cmd])
        obs = {OBS_STATE: rs}
        if self.cfg.critic_levels:  # last, so the critic's MLP finds them at the end
            obs[OBS_PRIVILEGED] = jnp.concatenate(
                [rs, curriculum.level_features(info.levels, self.cfg)])
        if self.cfg.depth.enabled:
            obs[OBS_DEPTH] = info.depth
        return obs

    def leg_in_terrain(self, data: mjx.Data) -> jax.Array:
        """True when a leg probe point (a thigh, shank or foot box axis) is more than
        `termination.leg_depth` below the ground.

        The terrain is a heightfield, so a point is inside it exactly when it lies below the
        surface at its own (x, y).
        """
        pts = sensing.probe_world(data, self._probe_geoms, self._probe_local)
        depth = self._ground(pts[:, :2]) - pts[:, 2]
        return jnp.any(depth > self.cfg.termination.leg_depth)

    def _row(self, difficulty: jax.Array) -> jax.Array:
        """Grid row holding `difficulty` (the nearest row if the grid lacks it)."""
        return jnp.argmin(jnp.abs(self.tables.levels - difficulty))

    def _corners_over_edge(self, data: mjx.Data, contact: jax.Array) -> jax.Array:
        """(2, 4) bool, the sole corners over an edge (the foothold term's input); not
        looked up while that term is off, so the paper's reward costs nothing for it."""
        if not self.cfg.rewards.foothold_w:
            return jnp.zeros((2, 4), bool)
        under = self._ground(data.geom_xpos[self.robot.sole_geoms][:, :2])
        return sensing.corners_over_edge(under.reshape(2, 4), contact.reshape(2, 4))

    def _ground(self, xy: jax.Array) -> jax.Array:
        """The heightfield's surface at xy (what the soles and rays meet)."""
        return paths.ground_height(self.tables.heights, self.tables.cell, self.tables.origin, xy)

    def _base_ground(self, xy: jax.Array) -> jax.Array:
        """What the base's height is measured from at xy (EnvConfig.height_from)."""
        return paths.ground_height(self.tables.base_ground, self.tables.cell,
                                   self.tables.origin, xy)

    @staticmethod
    def metric_names() -> tuple[str, ...]:
        """Keys of `State.metrics` (per step)."""
        return tuple(f"reward/{n}" for n in rewards.REWARD_TERMS) + (
            "distance", "distance_frac", "success", "fall", "fall_pit", "fall_leg", "timeout",
            "nonfinite",
            "difficulty", "guide_level", "perturb_level") + guide.EFFORT_METRICS

    # ---- inspection ----------------------------------------------------------------------
    def to_mujoco(self, state: State, i: int | None = None) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """A plain MuJoCo model/data pair for env `i` of a batched state (None: unbatched)."""
        data = state.pipeline_state
        pick = (lambda x: np.asarray(x)) if i is None else (lambda x: np.asarray(x[i]))
        d = mujoco.MjData(self.mj_model)
        d.qpos[:] = pick(data.qpos)
        d.qvel[:] = pick(data.qvel)
        d.ctrl[:] = pick(data.ctrl)
        d.qfrc_applied[:] = pick(data.qfrc_applied)
        d.xfrc_applied[:] = pick(data.xfrc_applied)
        d.time = float(pick(data.time))
        mujoco.mj_forward(self.mj_model, d)
        return self.mj_model, d


SOLE_SPHERES = (4, 6)  # SimConfig.sole_spheres: the corners, or a middle pair as well
_IMPLS = ("jax", "warp")  # mjx.put_model's implementations that run batched under jax.vmap
MAX_SPAWN_HEIGHT = 0.5  # m: a drop from higher is a fall before the first step
HEIGHT_FROM = ("walkway", "terrain")  # EnvConfig.height_from


def check_sim(cfg: SimConfig) -> None:
    """Raise ValueError, naming the keys and what is valid, for physics settings out of range."""
    problems = []
    if not (math.isfinite(cfg.control_hz) and cfg.control_hz > 0):
        problems.append(f"sim.control_hz must be > 0 Hz, got {cfg.control_hz}")
    for key in ("substeps", "solver_iterations", "ls_iterations"):
        if getattr(cfg, key) < 1:
            problems.append(f"sim.{key} must be >= 1, got {getattr(cfg, key)}")
    if cfg.impl not in _IMPLS:
        problems.append(f"sim.impl must be one of {', '.join(_IMPLS)}, got {cfg.impl!r}")
    if cfg.sole_spheres not in SOLE_SPHERES:
        problems.append(f"sim.sole_spheres must be one of {', '.join(map(str, SOLE_SPHERES))}, "
                        f"got {cfg.sole_spheres}")
    if problems:
        raise ValueError("; ".join(problems))


def check_termination(cfg: TerminationConfig, control_hz: float) -> None:
    """Raise ValueError, naming the keys and what is valid, for episode-ending rules that
    would end every episode at once or never."""
    problems = []
    for key in ("min_height", "max_lateral", "end_margin", "leg_depth"):
        value = getattr(cfg, key)
        if not (math.isfinite(value) and value >= 0):
            problems.append(f"termination.{key} must be >= 0 m, got {value}")
    if not 0 < cfg.max_tilt <= math.pi:  # also rejects NaN
        problems.append(f"termination.max_tilt must be in (0, pi] rad, got {cfg.max_tilt}")
    ok_hz = math.isfinite(control_hz) and control_hz > 0
    if not (math.isfinite(cfg.time_limit) and cfg.time_limit > 0
            and (not ok_hz or round(cfg.time_limit * control_hz) >= 1)):
        problems.append(f"termination.time_limit must be > 0 s (one control step at least), "
                        f"got {cfg.time_limit}")
    if problems:
        raise ValueError("; ".join(problems))


def check_robot(cfg: EnvConfig) -> None:
    """Raise ValueError unless sim.model_dir's scene.xml loads and resolves the robot's names
    and the target walk is within its legs' reach (gait.* against the leg lengths); a
    plain-MuJoCo load of a few milliseconds, before the grid is generated."""
    path = model_dir(cfg.sim.model_dir) / "scene.xml"
    if not path.is_file():
        raise ValueError(f"sim.model_dir must be a folder holding scene.xml, got "
                         f"{str(path.parent)!r}")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:  # MuJoCo's XML errors are ValueErrors of several lines
        raise ValueError(f"sim.model_dir: {path} does not load: "
                         f"{' '.join(str(e).split())}") from None
    gait.make_trajectory(cfg.gait, resolve(model), cfg.sim.control_hz)


def check_config(cfg: EnvConfig) -> None:
    """Raise one ValueError naming every EnvConfig setting out of range, and what is valid.

    Each module judges its own section; this runs them all, before any heightfield or model
    is built, so that make_env, train.py and eval.py refuse the same settings alike.
    """
    hz = cfg.sim.control_hz
    checks: tuple[Callable[[], None], ...] = (
        lambda: check_sim(cfg.sim),
        lambda: terrain.check_config(cfg.terrain),
        lambda: curriculum.validate(cfg),
        lambda: gait.check_gait(cfg.gait, hz),
        lambda: guide.check_guide(cfg.guide, cfg.perturb, hz),
        lambda: rewards.check_weights(cfg.rewards),
        lambda: check_termination(cfg.termination, hz),
        lambda: sensing.check_depth(cfg.depth),
        lambda: sensing.check_path_obs(cfg.path_obs),
        lambda: paths.check_spawn_jitter(cfg.spawn_lateral, cfg.spawn_yaw),
    )
    problems = []
    for check in checks:
        try:
            check()
        except ValueError as e:
            problems.append(str(e))
    if not (math.isfinite(cfg.goal_speed) and cfg.goal_speed >= 0):  # 0: stand in place
        problems.append(f"goal_speed must be >= 0 m/s, got {cfg.goal_speed}")
    if cfg.height_from not in HEIGHT_FROM:
        problems.append(f"height_from must be one of {', '.join(HEIGHT_FROM)}, got "
                        f"{cfg.height_from!r}")
    if not 0 <= cfg.spawn_height <= MAX_SPAWN_HEIGHT:  # also rejects NaN
        problems.append(f"spawn_height must be in 0..{MAX_SPAWN_HEIGHT:g} m, got "
                        f"{cfg.spawn_height}")
    if not problems:  # the walk's reach needs a valid gait and control rate
        try:
            check_robot(cfg)
        except ValueError as e:
            problems.append(str(e))
    if problems:
        raise ValueError("; ".join(problems))


def make_env(terrain_kind: str = "flat", config: EnvConfig | None = None, **terrain_overrides: Any
             ) -> BipedEnv:
    """Build the environment for one terrain type (flat, gaps, hurdles, stairs, steps)."""
    cfg = config or EnvConfig()
    tcfg = dataclasses.replace(cfg.terrain, kind=terrain_kind, **terrain_overrides)
    cfg = dataclasses.replace(cfg, terrain=tcfg)
    check_config(cfg)  # the terrain's name and every other setting, before the grid is built
    grid = terrain.build_grid(tcfg.kind, tcfg.n_levels, tcfg.n_variants, tcfg.seed,
                              layout=tcfg.layout, levels=tcfg.levels or None)
    return BipedEnv(cfg, grid)
