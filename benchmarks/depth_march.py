"""The heightfield ray march's sample count: accuracy against mj_ray, and the cost of an image.

For each `--samples` count and terrain type (d10 unless --difficulty), the depth image of
`--poses` random base poses along the path (random yaw, small roll and pitch, random legs:
the poses tests/test_depth.py checks) is compared pixel by pixel with the same rays cast by
plain MuJoCo's `mj_ray` on `env.to_mujoco(state)` (which intersects heightfields), and the
fractions of pixels within 1 cm and 5 cm, and the worst error, are reported. The camera needs
>= 99% within 1 cm (the test's bar). With `--batch N` it also times one image for N envs
(jitted, vmapped over envs; median of `--repeats` after a warm-up).

    python benchmarks/depth_march.py --samples 24 32 40 48 64 80 --json march.json
    python benchmarks/depth_march.py --samples 40 80 --batch 8192 --terrain stairs  # GPU
    python benchmarks/depth_march.py --samples 16 24 48 --band both   # the height band's effect
    python benchmarks/depth_march.py --samples 16 24 40 --segments 0 8   # the crossing window's
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import statistics
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import sensing, terrain  # noqa: E402
from mjx_biped.config import EnvConfig  # noqa: E402
from mjx_biped.env import BipedEnv, check_config, make_env  # noqa: E402


def posed_state(env: BipedEnv, rng: np.random.Generator) -> Any:
    """A reset state moved to a random point along the path with a random yaw and legs."""
    state = env.reset(jax.random.PRNGKey(int(rng.integers(1 << 30))))
    grid = env.grid
    k = int(rng.integers(0, int(grid.path_n[0, 0])))
    x, y = grid.path[0, 0, k]
    r = env.robot
    qpos = np.array(state.pipeline_state.qpos)
    ground = float(grid.height_at(np.array([x]), np.array([y]))[0])
    qpos[r.root_qpos: r.root_qpos + 3] = [x, y, max(ground, 0.0) + 0.9 + rng.uniform(-0.05, 0.1)]
    yaw = rng.uniform(-np.pi, np.pi)
    roll, pitch = rng.uniform(-0.15, 0.15, 2)
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.array([roll, pitch, yaw]), "xyz")
    qpos[r.root_qpos + 3: r.root_qpos + 7] = quat
    lo, hi = r.joint_range[:, 0], r.joint_range[:, 1]
    qpos[r.joint_qpos] = rng.uniform(lo * 0.5, hi * 0.5)
    data = mjx.kinematics(env.mjx_model, state.pipeline_state.replace(qpos=jnp.asarray(qpos)))
    return state.replace(pipeline_state=data)


def mj_ray_depth(env: BipedEnv, state: Any) -> np.ndarray:
    """The camera's rays cast by plain MuJoCo (terrain and robot), in metres, clipped."""
    model, data = env.to_mujoco(state)
    origin, dirs = (np.asarray(a, np.float64) for a in env.depth_rays(state))
    gid = np.zeros(1, np.int32)
    groups = sensing.mj_ray_geomgroup(model, env.cfg.depth.robot_groups)
    out = np.empty(len(dirs))
    for i, d in enumerate(dirs):
        dist = mujoco.mj_ray(model, data, origin, d, groups, 1, -1, gid)
        out[i] = dist if dist >= 0 else np.inf
    cfg = env.cfg.depth
    return np.clip(out, cfg.near, cfg.far)


def image_metres(env: BipedEnv, render: Any, state: Any) -> np.ndarray:
    """Our depth image of `state` in metres (flattened)."""
    cfg = env.cfg.depth
    return np.asarray(render(state.pipeline_state)).ravel() * (cfg.far - cfg.near) + cfg.near


def accuracy(env: BipedEnv, poses: int, seed: int = 7) -> dict:
    """Pixels within 1 cm / 5 cm of mj_ray over `poses` random poses, and the worst error."""
    render = jax.jit(env.render)
    rng = np.random.default_rng(seed)
    errors = []
    for _ in range(poses):
        state = posed_state(env, rng)
        errors.append(np.abs(image_metres(env, render, state) - mj_ray_depth(env, state)))
    err = np.concatenate(errors)
    return {"within_1cm": float(np.mean(err < 0.01)), "within_5cm": float(np.mean(err < 0.05)),
            "max_error_m": float(err.max()), "pixels": int(err.size)}


def image_seconds(env: BipedEnv, batch: int, repeats: int) -> tuple[float, float]:
    """(median s per batched image, compile s) for `batch` envs at their reset poses."""
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    render = jax.jit(jax.vmap(env.render))
    t0 = time.perf_counter()
    jax.block_until_ready(render(states.pipeline_state))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(render(states.pipeline_state))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), compile_s


def build_parser() -> argparse.ArgumentParser:
    """The command line (the GPU scripts' calls are checked against it in the tests)."""
    from mjx_biped import evaluation

    parser = evaluation.argument_parser(prog="depth_march.py", description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=evaluation.arg_positive_int, nargs="+",
                        default=[24, 32, 40, 48, 64, 80], help="march sample counts to try")
    parser.add_argument("--terrain", choices=terrain.TERRAINS, nargs="+",
                        default=list(terrain.TERRAINS))
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    parser.add_argument("--poses", type=evaluation.arg_positive_int, default=6,
                        help="random poses per terrain (48x48 pixels each)")
    parser.add_argument("--batch", type=int, default=0,
                        help="also time one image for this many envs (0: accuracy only)")
    parser.add_argument("--repeats", type=evaluation.arg_positive_int, default=5)
    parser.add_argument("--band", choices=["on", "off", "both"], default="on",
                        help="march only inside the terrain's height band in range "
                             "(depth.march_band; default on), over all of near..far (off), "
                             "or each count both ways")
    parser.add_argument("--segments", type=int, nargs="+", default=None,
                        help="crossing-window segments to try (depth.march_segments; 0 = "
                             "off; default: the config's)")
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    return parser


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = build_parser()
    args = parser.parse_args(argv)
    bands = {"on": [True], "off": [False], "both": [False, True]}[args.band]
    if any(s < 2 for s in args.samples):
        parser.error(f"--samples must each be >= 2 (near and far), got {args.samples}")
    segment_counts = args.segments or [EnvConfig().depth.march_segments]
    for k in segment_counts:  # before anything is built: the env's own rule for the count
        base = EnvConfig()
        try:
            check_config(dataclasses.replace(base, depth=dataclasses.replace(
                base.depth, march_segments=k)))
        except ValueError as err:
            parser.error(f"--segments {k}: {err}")
    if args.batch < 0:
        parser.error(f"--batch must be >= 0, got {args.batch}")
    meta, rows = run_meta(), []
    print(f"{'terrain':8} {'samples':>7} {'band':>4} {'seg':>3} {'<1cm':>7} {'<5cm':>7} {'max err':>8}"
          + (f" {'ms/image':>9}" if args.batch else ""))
    for kind in args.terrain:
        for samples, band, segments in [(s, b, k) for s in args.samples for b in bands
                                        for k in segment_counts]:
            base = EnvConfig()
            cfg = dataclasses.replace(base, depth=dataclasses.replace(
                base.depth, march_samples=samples, march_band=band, march_segments=segments))
            env = make_env(kind, cfg, n_levels=1, n_variants=1, levels=(args.difficulty,))
            row = {"terrain": kind, "difficulty": args.difficulty, "samples": samples,
                   "band": band, "segments": segments, **accuracy(env, args.poses)}
            if args.batch:
                sec, compile_s = image_seconds(env, args.batch, args.repeats)
                row.update(batch=args.batch, ms_per_image=sec * 1e3, compile_s=compile_s)
            rows.append(row)
            print(f"{kind:8} {samples:7d} {'on' if band else 'off':>4} {segments:3d} "
                  f"{row['within_1cm']:7.2%} {row['within_5cm']:7.2%} "
                  f"{row['max_error_m']:8.3f}"
                  + (f" {row['ms_per_image']:9.2f}" if args.batch else ""), flush=True)
            if args.json:
                write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
