"""Pictures with MuJoCo's own renderer: rollout videos and terrain previews.

    python -m mjx_biped.render video RUN_DIR_OR_CHECKPOINT --out walk.mp4 [--difficulty 10]
    python -m mjx_biped.render terrain --terrain stairs --difficulty 10 -o stairs.png
    python -m mjx_biped.render terrains -o docs/terrains.png   # all five at d1 and d10
    python -m mjx_biped.render depth --terrain stairs --difficulty 10 -o docs/depth.png

Rendering needs an OpenGL context. With MUJOCO_GL naming a backend (egl, osmesa, glfw)
MuJoCo's choice is used. Otherwise (unset on a machine without a display, or "disable") a
headless context is made here: EGL if libEGL is installed (Mesa's software EGL works without
a GPU), else OSMesa.

The env's own model holds the whole terrain grid in one heightfield (tens of millions of
cells), far too much to draw; each rollout is drawn in a model with only the tile its
episode ran on, placed where that tile lies in the world, so the recorded poses apply as is
(sampled every HFIELD_STRIDE cells, and without shadows: a software renderer draws a frame
in about 0.1 s that way).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes.util
import dataclasses
import functools
import os
import pathlib
import sys
import warnings
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from mjx_biped import curriculum, evaluation, sensing, terrain
from mjx_biped import robot as robot_lib
from mjx_biped.config import CurriculumStage
from mjx_biped.env import BipedEnv, build_model

VIDEO_FPS = 120 // evaluation.RECORD_STRIDE  # frames are recorded every RECORD_STRIDE steps
WIDTH, HEIGHT = 640, 360
HFIELD_STRIDE = 2  # draw every 2nd heightfield sample (4 cm): 4x fewer cells to rasterise
CLIP_SECONDS = 10.0  # at most this much of each rollout goes into a video
DEPTH_MOMENTS = 4  # moments of the guided walk in the depth picture
DEPTH_VIEW = (440, 400)  # width, height of its 3D views
RAY_RGBA = (1.0, 0.55, 0.1, 1.0)  # the depth camera's corner rays drawn in the 3D view
PIT_GEOM = "pit_floor"  # render-only slab over the pit floor (tile_model)
PIT_RGBA = (0.16, 0.12, 0.11, 1.0)  # dark brown: reads as "nothing to stand on" beside the green
PIT_FLOOR_LIFT = 0.02  # m above PIT_DEPTH: clear of the hfield's pit surface (no z-fighting)
_NAMED_BACKENDS = ("egl", "osmesa", "glx", "glfw", "enable", "enabled", "on", "true", "1")


class RenderError(RuntimeError):
    """No OpenGL context could be made, or a video could not be written."""


# --------------------------------------------------------------------------------------
# OpenGL.


def _headless_context_class() -> Any:
    """MuJoCo's EGL or OSMesa context class, whichever this machine has."""
    if ctypes.util.find_library("EGL"):
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        from mujoco.egl import GLContext
        return GLContext
    if ctypes.util.find_library("OSMesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
        from mujoco.osmesa import GLContext
        return GLContext
    raise RenderError("no headless OpenGL found: install libegl1 and libegl-mesa0 (EGL) or "
                      "libosmesa6 (OSMesa), or set MUJOCO_GL")


@contextlib.contextmanager
def _mujoco_gl_context(cls: Any) -> Iterator[None]:
    """Let mujoco.Renderer create (and later free) a context of class `cls`."""
    from mujoco.rendering.classic import gl_context

    missing = object()
    saved = getattr(gl_context, "GLContext", missing)
    gl_context.GLContext = cls
    try:
        yield
    finally:
        if saved is missing:
            delattr(gl_context, "GLContext")
        else:
            gl_context.GLContext = saved


def make_renderer(model: mujoco.MjModel, width: int = WIDTH, height: int = HEIGHT
                  ) -> mujoco.Renderer:
    """A mujoco.Renderer with a working OpenGL context (see the module docstring)."""
    choice = os.environ.get("MUJOCO_GL", "").strip().lower()
    has_display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    try:
        if choice in _NAMED_BACKENDS or (choice == "" and has_display):
            return mujoco.Renderer(model, height, width)
        with _mujoco_gl_context(_headless_context_class()):
            return mujoco.Renderer(model, height, width)
    except RenderError:
        raise
    except Exception as e:  # noqa: BLE001 - GL libraries fail in many ways
        raise RenderError(f"cannot create an OpenGL context ({type(e).__name__}: {e}); set "
                          "MUJOCO_GL=egl or osmesa and install its library") from None


def check_gl() -> None:
    """Raise RenderError unless an OpenGL context can be made here."""
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>')
    make_renderer(model, 16, 16).close()


# --------------------------------------------------------------------------------------
# Models and frames.


def _add_pit_floor(spec: mujoco.MjSpec, size_xy: tuple[float, float]) -> None:
    """A dark, non-colliding slab just above the pit depth under a tile `size_xy` (m) large.

    A heightfield has one material, so the pit floor would be drawn in the walkway's green;
    the slab covers it (and the lowest PIT_FLOOR_LIFT of the walls) in its own colour.
    """
    spec.add_material(name=PIT_GEOM, rgba=PIT_RGBA, reflectance=0.0)
    half = (size_xy[0] / 2, size_xy[1] / 2)
    spec.worldbody.add_geom(
        name=PIT_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, material=PIT_GEOM,
        size=[half[0], half[1], 0.005],
        pos=[half[0], half[1], terrain.PIT_DEPTH + PIT_FLOOR_LIFT - 0.005],
        contype=0, conaffinity=0)


def tile_model(env: BipedEnv, variant: int, row: int = 0, stride: int = HFIELD_STRIDE
               ) -> mujoco.MjModel:
    """A plain MuJoCo model of the env with only terrain tile (row, variant) in its hfield.

    For drawing only: it also holds a dark pit floor (`_add_pit_floor`), which the
    simulated model lacks.
    """
    grid = env.grid
    nx, ny = grid.tile_shape
    heights = grid.heights[row * nx:(row + 1) * nx, variant * ny:(variant + 1) * ny]
    one = dataclasses.replace(grid, heights=np.ascontiguousarray(heights[::stride, ::stride]),
                              cell=grid.cell * stride)
    size = ((one.heights.shape[0] - 1) * one.cell, (one.heights.shape[1] - 1) * one.cell)
    model = build_model(env.cfg, one, edit=lambda spec: _add_pit_floor(spec, size))
    for name in ("terrain", PIT_GEOM):
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        model.geom_pos[geom, :2] += np.asarray(grid.tile_origin[row, variant], np.float64)
    return model


def tracking_camera(env: BipedEnv, distance: float = 3.5, azimuth: float = 135.0,
                    elevation: float = -20.0) -> mujoco.MjvCamera:
    """A camera that follows the base from behind and to the side."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = env.robot.base_body
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def render_poses(env: BipedEnv, poses: np.ndarray, variant: int, row: int = 0,
                 width: int = WIDTH, height: int = HEIGHT, shadows: bool = False
                 ) -> list[np.ndarray]:
    """RGB frames (height, width, 3) of a sequence of qpos on its terrain tile."""
    model = tile_model(env, variant, row)
    data = mujoco.MjData(model)
    cam = tracking_camera(env)
    renderer = make_renderer(model, width, height)
    frames = []
    try:
        for qpos in poses:
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)  # the tracking camera looks at the subtree COM
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera=cam)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def trial_frames(env: BipedEnv, trials: evaluation.Trials, count: int | None = None,
                 seconds: float = CLIP_SECONDS, width: int = WIDTH, height: int = HEIGHT
                 ) -> list[np.ndarray]:
    """Frames of the recorded trials of an evaluation, one after another (each clipped)."""
    n = trials.poses.shape[0] if count is None else min(count, trials.poses.shape[0])
    frames: list[np.ndarray] = []
    for i in range(n):
        poses = trials.poses[i, :min(int(trials.frames[i]), int(seconds * VIDEO_FPS) + 1)]
        frames += render_poses(env, poses, int(trials.variant[i]), 0, width, height)
        frames += [np.zeros_like(frames[-1])] * (VIDEO_FPS // 3)  # a short black gap
    return frames


def write_video(frames: list[np.ndarray], path: str | pathlib.Path, fps: int = VIDEO_FPS
                ) -> pathlib.Path:
    """Write an MP4 (H.264 via imageio-ffmpeg) atomically: to a temporary file, then renamed."""
    import imageio.v2 as imageio

    if not frames:
        raise RenderError("no frames to write")
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix or '.mp4'}")
    try:
        with warnings.catch_warnings():
            # imageio-ffmpeg starts the ffmpeg binary (fork + exec at once: safe with JAX's
            # threads, which Python warns about anyway).
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=8,
                                    ffmpeg_log_level="error") as writer:
                for frame in frames:
                    writer.append_data(frame)
        os.replace(tmp, path)
    except Exception as e:  # noqa: BLE001
        tmp.unlink(missing_ok=True)
        raise RenderError(f"cannot write {path}: {e}") from None
    return path


def trial_strip(env: BipedEnv, trials: evaluation.Trials, out: str | pathlib.Path,
                 trial: int = 0, moments: int = 4, title: str = "") -> pathlib.Path:
    """A PNG of one recorded trial at `moments` evenly spaced times (the README's frames)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not 0 <= trial < trials.poses.shape[0]:
        raise RenderError(f"trial {trial} was not recorded (0..{trials.poses.shape[0] - 1})")
    n_frames = max(int(trials.frames[trial]), 1)
    picks = np.unique(np.linspace(0, n_frames - 1, moments).round().astype(int))
    frames = render_poses(env, trials.poses[trial, picks], int(trials.variant[trial]))
    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 2.1), squeeze=False)
    for ax, frame, k in zip(axes[0], frames, picks):
        ax.imshow(frame)
        ax.set_title(f"t = {k * evaluation.RECORD_STRIDE / env.cfg.sim.control_hz:.1f} s",
                     fontsize=9)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = pathlib.Path(out)
    _save_figure(fig, out)
    return out


def video_of_trials(env: BipedEnv, trials: evaluation.Trials, path: str | pathlib.Path,
                    count: int | None = None, seconds: float = CLIP_SECONDS) -> pathlib.Path:
    """Render the recorded trials of an evaluation into an MP4."""
    return write_video(trial_frames(env, trials, count, seconds), path)


# --------------------------------------------------------------------------------------
# Terrain previews.


def _overview_camera(spawn: np.ndarray, ahead: float) -> mujoco.MjvCamera:
    """A free camera behind and above the spawn, looking `ahead` m down the path."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    yaw = float(spawn[2])
    cam.lookat[:] = [spawn[0] + ahead * np.cos(yaw), spawn[1] + ahead * np.sin(yaw), 0.0]
    # MuJoCo's azimuth is the direction the camera looks: along the path, a little from the side.
    cam.distance, cam.azimuth, cam.elevation = 2.0 * ahead, np.degrees(yaw) + 25.0, -35.0
    return cam


def terrain_view(kind: str, difficulty: int, seed: int = 0, layout: str = "train",
                 width: int = WIDTH, height: int = HEIGHT) -> tuple[np.ndarray, Any]:
    """An RGB view of one terrain sample with the robot standing at its start, and the grid."""
    import jax

    from mjx_biped import config as config_lib
    from mjx_biped.env import make_env

    cfg = config_lib.with_overrides(config_lib.EnvConfig(), ["depth.enabled=false"])
    env = make_env(kind, cfg, n_levels=1, n_variants=1, levels=(difficulty,), seed=seed,
                   layout=layout)
    qpos = np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(seed)).pipeline_state.qpos)
    model = tile_model(env, 0, 0)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    spawn = np.asarray(env.grid.spawn[0, 0])
    cam = _overview_camera(spawn, ahead=3.0)
    renderer = make_renderer(model, width, height)
    try:
        renderer.update_scene(data, camera=cam)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        frame = renderer.render().copy()
    finally:
        renderer.close()
    return frame, env.grid


def _heightmap(ax: Any, grid: Any) -> None:
    """Top-down heights of a one-tile grid with its path centreline."""
    nx, ny = grid.heights.shape
    ext = (0, (nx - 1) * grid.cell, 0, (ny - 1) * grid.cell)
    im = ax.imshow(grid.heights.T, origin="lower", extent=ext, cmap="terrain", vmin=-1.0,
                   vmax=max(0.5, float(grid.heights.max())))
    n = int(grid.path_n[0, 0])
    ax.plot(grid.path[0, 0, :n, 0], grid.path[0, 0, :n, 1], "r-", linewidth=0.8)
    ix, iy = np.nonzero(grid.heights > terrain.PIT_DEPTH)  # crop to where there is surface
    ax.set_xlim(max(ix.min() - 10, 0) * grid.cell, min(ix.max() + 10, nx - 1) * grid.cell)
    ax.set_ylim(max(iy.min() - 10, 0) * grid.cell, min(iy.max() + 10, ny - 1) * grid.cell)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return im


def _save_figure(fig: Any, out: pathlib.Path) -> None:
    import matplotlib.pyplot as plt

    tmp = out.with_name(f".{out.stem}.tmp-{os.getpid()}{out.suffix}")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, out)


def terrain_picture(kind: str, difficulty: int, out: str | pathlib.Path, seed: int = 0,
                    layout: str = "train") -> pathlib.Path:
    """A PNG: the rendered view (robot at the start) beside the top-down heightmap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame, grid = terrain_view(kind, difficulty, seed, layout)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 3.6), gridspec_kw={"width_ratios": [1, 1.3]})
    a.imshow(frame)
    a.axis("off")
    im = _heightmap(b, grid)
    fig.colorbar(im, ax=b, label="height (m)", fraction=0.03)
    fig.suptitle(f"{kind}, d{difficulty} ({layout} layout, seed {seed}): "
                 f"path {float(grid.path_length[0, 0]):.1f} m")
    fig.tight_layout()
    out = pathlib.Path(out)
    _save_figure(fig, out)
    return out


def terrains_grid(out: str | pathlib.Path, difficulties: tuple[int, int] = (1, 10),
                  seed: int = 0) -> pathlib.Path:
    """A PNG like the paper's terrain figure: every type at two difficulties."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = terrain.TERRAINS
    size = (3.2 * len(kinds), 2.2 * len(difficulties) + 0.4)
    fig, axes = plt.subplots(len(difficulties), len(kinds), figsize=size)
    for j, kind in enumerate(kinds):
        for i, d in enumerate(difficulties):
            frame, _ = terrain_view(kind, d, seed, width=480, height=300)
            ax = axes[i, j]
            ax.imshow(frame)
            ax.set_title(f"{kind} d{d}: {_size_label(kind, d)}", fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    out = pathlib.Path(out)
    _save_figure(fig, out)
    return out


def _size_label(kind: str, d: int) -> str:
    if kind == "flat":
        return f"{terrain.flat_curve_deg(d):.0f} deg, {terrain.flat_path_width(d):.2f} m wide"
    unit = {"gaps": "gap", "hurdles": "high", "stairs": "risers", "steps": "apart"}[kind]
    return f"{100 * terrain.artifact_size(kind, d):.1f} cm {unit}"


def _terrain(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = pathlib.Path(args.out)
    if not out.parent.is_dir():
        parser.error(f"output folder {out.parent} does not exist")
    try:
        if args.command == "terrains":
            terrains_grid(out, seed=args.seed)
        else:
            terrain_picture(args.terrain, args.difficulty, out, args.seed, args.layout)
    except RenderError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    print(f"picture: {out}")
    return 0


# --------------------------------------------------------------------------------------
# Depth camera pictures: what the robot sees while the guide walks it along the path.


@dataclasses.dataclass(frozen=True)
class DepthMoments:
    """A guided walk seen at a few moments: 3D views and the depth camera's images."""

    times: np.ndarray  # (n,) s since the episode start
    depth: np.ndarray  # (n, H, W) depth images in [0, 1] (near..far)
    frames: np.ndarray  # (n, height, width, 3) uint8 views of the robot on its tile
    poses: np.ndarray  # (n, nq) qpos at each moment
    ended: np.ndarray  # (n,) bool: the episode had ended (fall or path end) by then
    progress: np.ndarray  # (n,) m along the path
    feet: np.ndarray  # (n, H, W) bool: pixels whose nearest hit is a foot


def depth_env(kind: str, difficulty: int, seed: int = 0, layout: str = "train") -> BipedEnv:
    """One sample of `kind` at `difficulty` with the default config (depth camera on).

    Built once per arguments, so that repeated pictures share the env's compiled walk.
    """
    return _depth_env(kind, int(difficulty), int(seed), layout)


@functools.lru_cache(maxsize=4)
def _depth_env(kind: str, difficulty: int, seed: int, layout: str) -> BipedEnv:
    from mjx_biped.env import make_env

    return make_env(kind, n_levels=1, n_variants=1, levels=(difficulty,), seed=seed,
                    layout=layout)


@functools.lru_cache(maxsize=4)
def _guided_walk(env: BipedEnv) -> tuple[Any, Any, Any]:
    """jit(reset_at), jit(advance(state, n, ended)) with zero action, jit(render), per env."""
    import jax
    import jax.numpy as jnp

    zero = jnp.zeros(env.action_size)

    def advance(state: Any, n: Any, ended: Any) -> tuple[Any, Any]:
        def body(_: Any, carry: tuple[Any, Any]) -> tuple[Any, Any]:
            s, e = carry
            s = env.step(s, zero, render=False)  # images only at the moments, below
            return s, e | (s.done > 0)
        return jax.lax.fori_loop(0, n, body, (state, ended))

    return jax.jit(env.reset_at), jax.jit(advance), jax.jit(env.render)


def guided_levels(env: BipedEnv) -> curriculum.Levels:
    """The env's (first) difficulty, guide fully on, no perturbation."""
    import jax.numpy as jnp

    return curriculum.Levels(
        difficulty=jnp.int32(int(env.grid.levels[0])), guide=jnp.float32(1.0),
        perturb=jnp.float32(0.0), stage=jnp.int32(int(CurriculumStage.DONE)),
        streak=jnp.int32(0))


def moment_times(env: BipedEnv, count: int = DEPTH_MOMENTS) -> np.ndarray:
    """`count` times spread over the walk of the first tile's path at the goal speed."""
    walk = float(env.grid.path_length[0, 0]) / env.cfg.goal_speed
    return np.round(np.linspace(0.12 * walk, 0.9 * walk, count), 2)


def _base_xyz_yaw(env: BipedEnv, qpos: np.ndarray) -> tuple[np.ndarray, float]:
    """Base position and yaw (rad) of a qpos."""
    i = env.robot.root_qpos
    return qpos[i:i + 3], float(np.asarray(sensing.quat_to_rpy(qpos[i + 3:i + 7]))[2])


def _frustum_rays(env: BipedEnv, qpos: np.ndarray, image: np.ndarray
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Start and end points of the depth camera's four corner rays, as far as they reach."""
    d = env.cfg.depth
    dirs = sensing.camera_directions(d).reshape(d.height, d.width, 3)
    pos, yaw = _base_xyz_yaw(env, qpos)
    rot = np.asarray(sensing.yaw_rotation(yaw))
    origin = pos + rot @ np.asarray(d.offset)
    rays = []
    for i, j in ((0, 0), (0, d.width - 1), (d.height - 1, 0), (d.height - 1, d.width - 1)):
        t = d.near + float(image[i, j]) * (d.far - d.near)
        rays.append((origin, origin + t * (rot @ dirs[i, j])))
    return rays


def _foot_pixels(env: BipedEnv, state: Any, image: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels of `image` (the state's depth image) that show a foot.

    The camera's rays are cast against the robot's own geoms by plain MuJoCo (which names
    the geom hit); a pixel shows a foot (`robot.foot_geoms`) where that hit is a foot and
    no farther than the distance the image holds (so the terrain is not in front of it).
    """
    d = env.cfg.depth
    model, data = env.to_mujoco(state)
    origin, dirs = (np.asarray(a, np.float64) for a in env.depth_rays(state))
    n = len(dirs)
    geom, dist = np.zeros(n, np.int32), np.zeros(n)
    mujoco.mj_multiRay(model, data, origin, np.ascontiguousarray(dirs).ravel(), None, 0, -1,
                       geom, dist, None, n, 1e6)
    shown = d.near + np.asarray(image, np.float64).ravel() * (d.far - d.near)
    feet = np.isin(geom, np.concatenate(robot_lib.foot_geoms(model))) & (dist <= shown + 1e-3)
    return feet.reshape(d.height, d.width)


def _moment_camera(pos: np.ndarray, yaw: float) -> mujoco.MjvCamera:
    """A free camera behind and to the left of the base, looking a little ahead of it."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    ahead = 0.6  # m along the heading: keeps the terrain the camera sees in the frame
    cam.lookat[:] = [pos[0] + ahead * np.cos(yaw), pos[1] + ahead * np.sin(yaw), pos[2] - 0.4]
    cam.distance, cam.azimuth, cam.elevation = 4.0, np.degrees(yaw) - 50.0, -22.0
    return cam


def _moment_frames(env: BipedEnv, poses: np.ndarray, images: np.ndarray, variant: int,
                   row: int, width: int, height: int) -> np.ndarray:
    """RGB views of the robot at each pose, with the depth camera's corner rays drawn in."""
    model = tile_model(env, variant, row)
    data = mujoco.MjData(model)
    renderer = make_renderer(model, width, height)
    frames = []
    try:
        for qpos, image in zip(poses, images):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera=_moment_camera(*_base_xyz_yaw(env, qpos)))
            scene = renderer.scene
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            for start, end in _frustum_rays(env, qpos, image):
                if scene.ngeom >= scene.maxgeom:
                    break
                geom = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                                    np.zeros(9), np.asarray(RAY_RGBA, np.float32))
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 2.0, start, end)
                scene.ngeom += 1
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return np.stack(frames)


def guided_states(env: BipedEnv, times: Any, seed: int = 0) -> Iterator[tuple[Any, bool]]:
    """Walk the env's path with zero action and the guide fully on (the guide carries the
    robot along): (state, ended by then) at each of `times` (s, ascending, rounded to
    control steps)."""
    import jax
    import jax.numpy as jnp

    times = np.asarray(times, np.float64).reshape(-1)
    if times.size == 0 or np.any(times < 0) or np.any(np.diff(times) < 0):
        raise ValueError(f"times must be ascending and >= 0, got {times.tolist()}")
    steps = np.round(times * env.cfg.sim.control_hz).astype(int)
    reset, advance, _ = _guided_walk(env)
    state = reset(jax.random.PRNGKey(seed), guided_levels(env))
    ended = jnp.bool_(False)
    done_steps = 0
    for n in steps:
        state, ended = advance(state, jnp.int32(n - done_steps), ended)
        done_steps = n
        yield state, bool(ended)


def depth_rollout(env: BipedEnv, times: Any, seed: int = 0, width: int = DEPTH_VIEW[0],
                  height: int = DEPTH_VIEW[1]) -> DepthMoments:
    """Walk the env's path with zero action and the guide fully on (the guide carries the
    robot along); the depth image and a 3D view at each of `times` (s, ascending)."""
    times = np.asarray(times, np.float64).reshape(-1)
    steps = np.round(times * env.cfg.sim.control_hz).astype(int)
    render = _guided_walk(env)[2]
    out: dict[str, list] = {"depth": [], "poses": [], "ended": [], "progress": [], "feet": []}
    for state, ended in guided_states(env, times, seed):
        out["depth"].append(np.asarray(render(state.pipeline_state))[..., 0])
        out["feet"].append(_foot_pixels(env, state, out["depth"][-1]))
        out["poses"].append(np.asarray(state.pipeline_state.qpos, np.float64))
        out["ended"].append(ended)
        out["progress"].append(float(state.info["env"].progress))
    info = state.info["env"]
    depth, poses = np.stack(out["depth"]), np.stack(out["poses"])
    frames = _moment_frames(env, poses, depth, int(info.variant), int(info.row), width, height)
    return DepthMoments(times=steps / env.cfg.sim.control_hz, depth=depth, frames=frames,
                        poses=poses, ended=np.asarray(out["ended"]),
                        progress=np.asarray(out["progress"]), feet=np.stack(out["feet"]))


def depth_picture(moments: DepthMoments, near: float, far: float, out: str | pathlib.Path,
                  title: str = "") -> pathlib.Path:
    """A PNG: one column per moment, the 3D view above the depth image (metres, the feet
    outlined in white)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(moments.times)
    fig, axes = plt.subplots(2, n, figsize=(2.9 * n + 0.9, 6.0), squeeze=False,
                             layout="constrained")
    im = None
    for k in range(n):
        top, bottom = axes[0, k], axes[1, k]
        top.imshow(moments.frames[k])
        top.axis("off")
        note = " (episode ended)" if moments.ended[k] else ""
        top.set_title(f"t = {moments.times[k]:.2f} s, {moments.progress[k]:.1f} m{note}",
                      fontsize=9)
        im = bottom.imshow(near + moments.depth[k] * (far - near), cmap="viridis", vmin=near,
                           vmax=far, interpolation="nearest")
        if moments.feet[k].any():
            bottom.contour(moments.feet[k].astype(float), levels=[0.5], colors="white",
                           linewidths=1.0)
        bottom.set_xticks([])
        bottom.set_yticks([])
        h, w = moments.depth[k].shape
        bottom.set_title(f"{w}x{h} depth at t = {moments.times[k]:.2f} s (feet: white)",
                         fontsize=9)
    fig.colorbar(im, ax=axes[1, :].tolist(), label="distance along the ray (m)",
                 fraction=0.03, pad=0.01, ticks=np.linspace(near, far, 8))
    if title:
        fig.suptitle(title)
    out = pathlib.Path(out)
    _save_figure(fig, out)
    return out


def _depth(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = pathlib.Path(args.out)
    if not out.parent.is_dir():
        parser.error(f"output folder {out.parent} does not exist")
    try:
        env = depth_env(args.terrain, args.difficulty, args.seed, args.layout)
    except ValueError as e:  # e.g. a negative seed
        parser.error(str(e))
    d = env.cfg.depth
    try:
        moments = depth_rollout(env, moment_times(env, args.moments), args.seed)
        depth_picture(moments, d.near, d.far, out,
                      f"{args.terrain} d{args.difficulty} ({args.layout} layout, seed "
                      f"{args.seed}): zero action, guide fully on; {d.width}x{d.height} depth, "
                      f"{d.near:g}..{d.far:g} m, camera {d.pitch_deg:g} deg down")
    except RenderError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    print(f"picture: {out}")
    return 0


# --------------------------------------------------------------------------------------
# Command line.


def _video(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = pathlib.Path(args.out)
    if not out.parent.is_dir():
        parser.error(f"output folder {out.parent} does not exist")
    try:
        policy, cfg = evaluation.load_policy(args.path)
    except evaluation.CheckpointError as e:
        parser.error(str(e))
    env = evaluation.eval_env_for(cfg, args.difficulty)
    result = evaluation.evaluate(policy, env, trials=args.trials, difficulty=args.difficulty,
                                 perturb=args.perturb, seed=args.seed)
    print(evaluation.format_summary(result))
    try:
        video_of_trials(env, result["_trials"], out)
    except RenderError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    print(f"video: {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """`python -m mjx_biped.render <picture> ...`."""
    parser = evaluation.argument_parser(prog="python -m mjx_biped.render",
                                        description="Pictures of the biped and its terrain.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    video = sub.add_parser("video", help="an MP4 of a few evaluation rollouts")
    video.add_argument("path", help="run directory or checkpoint")
    video.add_argument("--out", required=True, help="MP4 file to write")
    video.add_argument("--difficulty", type=evaluation.arg_difficulty,
                       default=evaluation.DEFAULT_DIFFICULTY,
                       help="terrain difficulty 1..12 (default 10)")
    video.add_argument("--trials", type=evaluation.arg_positive_int,
                       default=evaluation.RECORD_TRIALS,
                       help=f"rollouts (at most {evaluation.RECORD_TRIALS} are drawn)")
    video.add_argument("--perturb", type=evaluation.arg_newtons, default=0.0,
                       help="perturbation magnitude p in N (default 0)")
    video.add_argument("--seed", type=evaluation.arg_seed, default=0)
    video.set_defaults(run=_video, parser=video)
    one = sub.add_parser("terrain", help="one terrain sample: rendered view + heightmap")
    one.add_argument("--terrain", choices=terrain.TERRAINS, required=True)
    one.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10,
                     help="1..12 (default 10)")
    one.add_argument("--layout", choices=terrain.LAYOUTS, default="train")
    one.add_argument("--seed", type=evaluation.arg_seed, default=0)
    one.add_argument("-o", "--out", required=True, help="PNG file to write")
    one.set_defaults(run=_terrain, parser=one)
    every = sub.add_parser("terrains", help="all five types at d1 and d10 (docs/terrains.png)")
    every.add_argument("--seed", type=evaluation.arg_seed, default=0)
    every.add_argument("-o", "--out", required=True, help="PNG file to write")
    every.set_defaults(run=_terrain, parser=every)
    depth = sub.add_parser("depth", help="3D views and depth images along a guided walk "
                                         "(docs/depth.png)")
    depth.add_argument("--terrain", choices=terrain.TERRAINS, required=True)
    depth.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10,
                       help="1..12 (default 10)")
    depth.add_argument("--layout", choices=terrain.LAYOUTS, default="train")
    depth.add_argument("--seed", type=evaluation.arg_seed, default=0)
    depth.add_argument("--moments", type=evaluation.arg_positive_int, default=DEPTH_MOMENTS,
                       help=f"moments of the walk to show (default {DEPTH_MOMENTS})")
    depth.add_argument("-o", "--out", required=True, help="PNG file to write")
    depth.set_defaults(run=_depth, parser=depth)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m mjx_biped.render`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.run(args, args.parser)


if __name__ == "__main__":
    sys.exit(main())
