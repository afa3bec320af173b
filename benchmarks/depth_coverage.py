"""What the depth camera covers on a guided walk: are both feet in view, how far ahead it sees.

The guide, held fully on, carries the robot along the first tile's path under a zero action
(`render.guided_states`, the walk `render depth` pictures). At every image tick (20 Hz) from
`--skip` s until the path's walk time at the goal speed (or the episode's end) the camera's
rays are cast from the base pose, and for each moment it reports:

  feet    whether each foot (every geom of the `right_foot` / `left_foot` bodies the camera
          sees: the foot box; the sole spheres are collision-only, outside
          depth.robot_groups) is the nearest hit of at least one ray within the far range,
          i.e. shows in the image
  reach   the farthest terrain hit along the heading, in m ahead of the base origin, among
          rays whose nearest hit is the terrain within the far range

A pixel's hits are the sensor's own: the terrain distance from `sensing.march_heightfield`
(the camera's ray march; tests/test_depth.py checks it against mj_ray) and the robot's
geoms from plain MuJoCo's mj_multiRay on `env.to_mujoco(state)` (which also names the geom
hit), the nearer of the two as in `sensing.depth_image`. `--reference` casts every ray with
mj_multiRay instead (terrain included; slower) to check that.

The walk's physics does not depend on the camera, so one walk serves every camera tried:
`--pitch`, `--vfov`, `--hfov`, `--offset-x` and `--offset-z` take several values each, and
every combination is measured.

    python benchmarks/depth_coverage.py --terrain flat --difficulty 1
    python benchmarks/depth_coverage.py --terrain stairs --difficulty 10 --pitch 65 80 --vfov 100 110
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import os
import sys
import time
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from mjx_biped import render, sensing, terrain  # noqa: E402
from mjx_biped.config import DepthConfig  # noqa: E402
from mjx_biped.env import BipedEnv  # noqa: E402
from mjx_biped.robot import SIDES, foot_geoms  # noqa: E402

SKIP_SECONDS = 0.5  # the first moments (the guide lifting the robot into its walk) are left out
AHEAD = 1.0  # m: the terrain two 0.5 m steps ahead of the base should be in view
DRAGGED = -0.4  # m: both ankles farther behind the base than this: the guide drags the robot


@dataclasses.dataclass(frozen=True)
class Coverage:
    """One camera's view over the moments of one walk."""

    cfg: DepthConfig
    times: np.ndarray  # (n,) s since the episode start
    feet: np.ndarray  # (n, 2) bool: each foot (SIDES order) is the nearest hit of some ray
    foot_pixels: np.ndarray  # (n, 2) int: how many
    reach: np.ndarray  # (n,) m: farthest terrain hit ahead of the base along the heading
    foot_ahead: np.ndarray  # (n, 2) m: each foot body's origin (the ankle) ahead of the base

    @property
    def both_feet(self) -> float:
        """Fraction of moments with both feet in view."""
        return float(np.mean(np.all(self.feet, axis=1)))

    @property
    def dragged(self) -> np.ndarray:
        """(n,) bool: both ankles more than -DRAGGED m behind the base. In a walk one foot is
        near under the body; a zero-action robot that the guide pulls down stairs leans
        forward with both feet left behind (and hidden behind its own torso)."""
        return np.all(self.foot_ahead < DRAGGED, axis=1)

    def summary(self) -> dict[str, Any]:
        both = np.all(self.feet, axis=1)
        return {"moments": len(self.times), "both_feet": self.both_feet,
                "both_feet_n": int(both.sum()),
                "both_feet_dragged_n": int(both[self.dragged].sum()),
                **{f"{s}_foot": float(np.mean(self.feet[:, i])) for i, s in enumerate(SIDES)},
                "reach_min": float(self.reach.min()), "reach_median": float(np.median(self.reach)),
                "reach_ahead": float(np.mean(self.reach >= AHEAD)),
                "dragged": int(self.dragged.sum()),
                "both_feet_walking": float(np.mean(np.all(self.feet[~self.dragged], axis=1))),
                "foot_ahead_min": float(self.foot_ahead.min()),
                "foot_ahead_max": float(self.foot_ahead.max())}


@dataclasses.dataclass(frozen=True)
class Moment:
    """One moment of the walk in plain MuJoCo, with the base pose the camera follows."""

    time: float
    model: mujoco.MjModel
    data: mujoco.MjData
    pos: np.ndarray  # (3,) base origin
    yaw: float  # rad


def walk_moments(env: BipedEnv, times: Any = None, seed: int = 0,
                 skip: float = SKIP_SECONDS) -> list[Moment]:
    """The guided walk at `times` (default: every image tick from `skip` s to the path's walk
    time at the goal speed), stopping at the first moment whose episode has ended."""
    if times is None:
        walk = float(env.grid.path_length[0, 0]) / env.cfg.goal_speed
        times = np.arange(skip, walk, 1.0 / env.cfg.depth.rate_hz)
    out = []
    for t, (state, ended) in zip(np.asarray(times, np.float64),
                                 render.guided_states(env, times, seed)):
        if ended:
            break
        model, data = env.to_mujoco(state)
        pos, _, rpy = sensing.base_pose(state.pipeline_state, env.robot)
        out.append(Moment(float(t), model, data, np.asarray(pos, np.float64),
                          float(np.asarray(rpy)[2])))
    return out


@functools.lru_cache(maxsize=4)
def _march(env: BipedEnv, near: float, far: float, samples: int) -> Any:
    tables = env.tables
    return jax.jit(lambda origin, dirs: sensing.march_heightfield(
        tables.heights, tables.cell, tables.origin, origin, dirs, near, far, samples))


def _cast(model: mujoco.MjModel, data: mujoco.MjData, origin: np.ndarray, dirs: np.ndarray,
          static: bool, groups: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Nearest geom id (-1: none) and distance (inf: none) of each ray, plain MuJoCo, seeing
    the robot's geoms in `groups` (the camera's depth.robot_groups) and the terrain."""
    n = len(dirs)
    geom, dist = np.zeros(n, np.int32), np.zeros(n)
    mujoco.mj_multiRay(model, data, origin, np.ascontiguousarray(dirs, np.float64).ravel(),
                       sensing.mj_ray_geomgroup(model, groups), int(static), -1, geom, dist,
                       None, n, 1e6)
    return geom, np.where(geom < 0, np.inf, dist)


def moment_hits(env: BipedEnv, moment: Moment, cfg: DepthConfig, reference: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World ray origin (3,), directions (P, 3), nearest geom id (P,) and distance (P,), where
    the terrain geom stands for the ray march's hit (inf: nothing within far)."""
    origin, dirs = sensing.depth_rays(cfg, jnp.asarray(sensing.camera_directions(cfg)),
                                      jnp.asarray(moment.pos, jnp.float32),
                                      jnp.float32(moment.yaw))
    origin, dirs = np.asarray(origin, np.float64), np.asarray(dirs, np.float64)
    if reference:
        geom, dist = _cast(moment.model, moment.data, origin, dirs, True, cfg.robot_groups)
    else:
        geom, dist = _cast(moment.model, moment.data, origin, dirs, False, cfg.robot_groups)
        t = np.asarray(_march(env, cfg.near, cfg.far, cfg.march_samples)(
            jnp.asarray(origin, jnp.float32), jnp.asarray(dirs, jnp.float32)), np.float64)
        t = np.where(t < cfg.far, t, np.inf)
        ground = t < dist
        geom, dist = np.where(ground, env.robot.terrain_geom, geom), np.minimum(t, dist)
    within = dist < cfg.far
    return origin, dirs, np.where(within, geom, -1), np.where(within, dist, np.inf)


def measure(env: BipedEnv, moments: Sequence[Moment], cfg: DepthConfig | None = None,
            reference: bool = False) -> Coverage:
    """Feet in view and terrain reach of camera `cfg` (default: the env's) at each moment."""
    cfg = cfg or env.cfg.depth
    feet_ids = foot_geoms(env.mj_model)
    foot_bodies = [int(env.mj_model.geom_bodyid[ids[0]]) for ids in feet_ids]
    pixels, reach, ahead = [], [], []
    for m in moments:
        origin, dirs, geom, dist = moment_hits(env, m, cfg, reference)
        heading = np.array([np.cos(m.yaw), np.sin(m.yaw)])
        pixels.append([int(np.isin(geom, ids).sum()) for ids in feet_ids])
        on_ground = geom == env.robot.terrain_geom
        hit_xy = origin[:2] + dist[on_ground, None] * dirs[on_ground, :2]
        reach.append(float(((hit_xy - m.pos[:2]) @ heading).max()) if on_ground.any()
                     else -np.inf)
        ahead.append([float((m.data.xpos[b, :2] - m.pos[:2]) @ heading) for b in foot_bodies])
    pixels = np.asarray(pixels, np.int64).reshape(-1, 2)
    return Coverage(cfg=cfg, times=np.array([m.time for m in moments]), feet=pixels > 0,
                    foot_pixels=pixels, reach=np.asarray(reach),
                    foot_ahead=np.asarray(ahead).reshape(-1, 2))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--terrain", choices=terrain.TERRAINS, default="flat")
    p.add_argument("--difficulty", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--skip", type=float, default=SKIP_SECONDS,
                   help=f"seconds left out at the start (default {SKIP_SECONDS})")
    d = DepthConfig()
    p.add_argument("--pitch", type=float, nargs="+", default=[d.pitch_deg])
    p.add_argument("--vfov", type=float, nargs="+", default=[d.vfov_deg])
    p.add_argument("--hfov", type=float, nargs="+", default=[d.hfov_deg])
    p.add_argument("--offset-x", type=float, nargs="+", default=[d.offset[0]],
                   help="m ahead of the base origin (heading frame)")
    p.add_argument("--offset-z", type=float, nargs="+", default=[d.offset[2]],
                   help="m above the base origin")
    p.add_argument("--reference", action="store_true",
                   help="cast every ray with mj_multiRay (terrain too) instead of the ray march")
    p.add_argument("--per-moment", action="store_true", help="print every moment")
    args = p.parse_args(argv)
    env = render.depth_env(args.terrain, args.difficulty, args.seed)
    t0 = time.time()
    moments = walk_moments(env, seed=args.seed, skip=args.skip)
    print(f"{args.terrain} d{args.difficulty} seed {args.seed}: {len(moments)} moments, "
          f"{moments[0].time:.2f}..{moments[-1].time:.2f} s (walk {time.time() - t0:.0f} s)")
    print(f"pitch  vfov  hfov  off x  off z | both feet  right  left | reach min  median (m) "
          f">={AHEAD:g} m | ankles ahead of base (m) | dragged: n, both feet otherwise")
    for pitch, vfov, hfov, ox, oz in itertools.product(args.pitch, args.vfov, args.hfov,
                                                       args.offset_x, args.offset_z):
        cfg = dataclasses.replace(env.cfg.depth, pitch_deg=pitch, vfov_deg=vfov, hfov_deg=hfov,
                                  offset=(ox, env.cfg.depth.offset[1], oz))
        cov = measure(env, moments, cfg, args.reference)
        s = cov.summary()
        print(f"{pitch:5.1f} {vfov:5.1f} {hfov:5.1f} {ox:+6.2f} {oz:+6.2f} | {s['both_feet']:9.1%} "
              f"{s['right_foot']:6.1%} {s['left_foot']:5.1%} | {s['reach_min']:9.2f} "
              f"{s['reach_median']:7.2f} {s['reach_ahead']:6.1%} | "
              f"{s['foot_ahead_min']:+.2f}..{s['foot_ahead_max']:+.2f}                 | "
              f"{s['dragged']:3d} {s['both_feet_walking']:6.1%} | both feet in {s['both_feet_n']}/"
              f"{s['moments']}, {s['both_feet_dragged_n']}/{s['dragged']} of the dragged",
              flush=True)
        if args.per_moment:
            for k, t in enumerate(cov.times):
                print(f"    t={t:5.2f}  feet {cov.foot_pixels[k].tolist()} px  reach "
                      f"{cov.reach[k]:.2f}  ankles {np.round(cov.foot_ahead[k], 2).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
