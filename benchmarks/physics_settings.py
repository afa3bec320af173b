"""Physics settings: what each one costs in speed and in fidelity, one row per setting.

A setting is a list of EnvConfig overrides (`sim.solver_iterations=2 sim.ls_iterations=4`;
"" is the defaults). For each one, on the same terrain and the same reset keys:

  steps/s      control steps per second through the training wrapper, depth off, zero
               actions with the full guide (throughput.bench_ours), and its compile time
  guide alone  `--batch` zero-action episodes at `--difficulty` with the guide at `--guide`
               (the robot walks on the guide's forces alone), each up to the training time
               limit: success rate, mean % of the path, fall rate. A setting that makes the
               guide's walk fail changes what stage 1 and 2 of the curriculum can do.
  penetration  how far contacts go into the ground (m, -min contact distance), over those
               episodes: the mean over envs and steps of each step's deepest contact (the
               soles' sinking while they carry the robot) and the maximum over everything
               (impacts: on stairs a toe stubbing a riser). Soles that sink are what too few
               solver iterations, contact slots or too soft a contact look like.
  drift        base position after `--drift-steps` control steps against the reference
               setting's (mean over envs, m): how far the trajectory moves off the better
               solved one before chaos and falls dominate.

    python benchmarks/physics_settings.py --terrain stairs --batch 16        # CPU
    python benchmarks/physics_settings.py --batch 1024 --json out.json       # GPU
    python benchmarks/physics_settings.py --setting "" --setting "sim.solver_iterations=2"
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput's bench_ours, run_meta, write_rows

from mjx_biped import config as C  # noqa: E402
from mjx_biped import evaluation, terrain  # noqa: E402

# The Newton solver's two knobs around the defaults (iterations 4, line search 8), and the
# physics rate (3 substeps = 360 Hz). The reference is solved far more carefully.
DEFAULT_SETTINGS = (
    "",
    "sim.solver_iterations=2",
    "sim.solver_iterations=1",
    "sim.ls_iterations=4",
    "sim.solver_iterations=2 sim.ls_iterations=4",
    "sim.solver_iterations=8",
    "sim.substeps=3",
)
DEFAULT_REFERENCE = "sim.solver_iterations=16 sim.ls_iterations=16"


def parse_setting(text: str) -> list[str]:
    """'a.b=1 c.d=2' -> ['a.b=1', 'c.d=2'], checked against EnvConfig (ValueError names the
    bad key or value); '' -> [] (the defaults)."""
    overrides = text.split()
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"setting item {item!r} is not KEY=VALUE (e.g. sim.solver_iterations=2)")
    C.with_overrides(C.EnvConfig(), overrides)  # raises on an unknown key or a bad value
    return overrides


def label(overrides: Sequence[str]) -> str:
    return " ".join(overrides) if overrides else "defaults"


def episode_summary(success: np.ndarray, fall: np.ndarray, frac: np.ndarray,
                    depth_sum: np.ndarray, depth_steps: np.ndarray, depth_max: np.ndarray) -> dict:
    """Per-env episode outcomes -> the row's guide-alone and penetration figures.

    `depth_sum` / `depth_steps`: per env, the sum over its episode's steps of that step's
    deepest penetration (m, >= 0) and the number of steps; `depth_max`: its deepest.
    """
    return {
        "success_rate": float(np.mean(success)),
        "fall_rate": float(np.mean(fall)),
        "distance_pct": float(100.0 * np.mean(frac)),
        "penetration_mean_m": float(np.sum(depth_sum) / max(float(np.sum(depth_steps)), 1.0)),
        "penetration_max_m": float(np.max(depth_max)),
    }


def drift(pos: np.ndarray, ref: np.ndarray) -> float:
    """Mean over envs of the distance between two (envs, 3) base positions (m)."""
    return float(np.mean(np.linalg.norm(np.asarray(pos) - np.asarray(ref), axis=-1)))


def guided_episodes(kind: str, overrides: Sequence[str], batch: int, difficulty: int,
                    guide_level: float, drift_steps: int, seed: int) -> dict:
    """Zero-action episodes with the guide at `guide_level`; each env frozen once done."""
    cfg = C.with_overrides(C.EnvConfig(), list(overrides) + ["depth.enabled=false"])
    env = evaluation.make_eval_env(kind, difficulty, cfg, n_variants=4,
                                   time_limit=cfg.termination.time_limit, layout="train")
    n_steps = env.cfg.episode_steps
    if not 0 < drift_steps <= n_steps:
        raise ValueError(f"--drift-steps must be in 1..{n_steps} (the episode), got {drift_steps}")
    levels = evaluation.fixed_levels(batch, difficulty, guide_level, perturb=0.0)
    root = env.robot.root_qpos
    step = jax.vmap(env.step)
    zero = jnp.zeros((batch, env.action_size))

    def body(carry, t):
        state, done, out = carry
        nxt = step(state, zero)
        keep = lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        state = jax.tree_util.tree_map(keep, state, nxt)
        depth = jnp.maximum(-jnp.min(nxt.pipeline_state._impl.contact.dist, axis=-1), 0.0)
        run = ~done
        out = {
            "depth_sum": out["depth_sum"] + jnp.where(run, depth, 0.0),
            "depth_steps": out["depth_steps"] + run,
            "depth_max": jnp.where(run, jnp.maximum(out["depth_max"], depth), out["depth_max"]),
            "success": jnp.where(done, out["success"], nxt.metrics["success"]),
            "fall": jnp.where(done, out["fall"], nxt.metrics["fall"]),
            "frac": jnp.where(done, out["frac"], nxt.metrics["distance_frac"]),
            "drift_pos": jnp.where(t + 1 == drift_steps,
                                   state.pipeline_state.qpos[:, root: root + 3], out["drift_pos"]),
        }
        return (state, done | (nxt.done > 0), out), ()

    @jax.jit
    def run(key):
        state = jax.vmap(env.reset_at)(jax.random.split(key, batch), levels)
        out = {"depth_sum": jnp.zeros(batch), "depth_steps": jnp.zeros(batch),
               "depth_max": jnp.zeros(batch), "success": jnp.zeros(batch),
               "fall": jnp.zeros(batch), "frac": jnp.zeros(batch),
               "drift_pos": jnp.zeros((batch, 3))}
        (_, _, out), _ = jax.lax.scan(body, (state, jnp.zeros(batch, bool), out),
                                      jnp.arange(n_steps))
        return out

    t0 = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, run(jax.random.PRNGKey(seed)))
    return {**episode_summary(out["success"], out["fall"], out["frac"], out["depth_sum"],
                              out["depth_steps"], out["depth_max"]),
            "episode_steps": n_steps, "rollout_s_with_compile": time.perf_counter() - t0,
            "drift_pos": out["drift_pos"]}


def build_parser() -> argparse.ArgumentParser:
    """The command line (one-line errors, exit code 2); GPU-sized defaults on a GPU."""
    on_gpu = jax.default_backend() != "cpu"
    p = evaluation.argument_parser(prog="physics_settings.py", description=__doc__.split("\n")[0],
                                   epilog=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--terrain", choices=terrain.TERRAINS, default="stairs")
    p.add_argument("--setting", action="append", default=None,
                   help="overrides for one row, space-separated; repeat for more rows "
                        "(default: the solver sweep in DEFAULT_SETTINGS)")
    p.add_argument("--reference", default=DEFAULT_REFERENCE,
                   help=f"the setting drift is measured against (default: {DEFAULT_REFERENCE})")
    p.add_argument("--batch", type=evaluation.arg_positive_int, default=1024 if on_gpu else 16)
    p.add_argument("--throughput-batch", type=evaluation.arg_positive_int,
                   default=8192 if on_gpu else 64)
    p.add_argument("--steps", type=evaluation.arg_positive_int, default=120,
                   help="control steps per timed throughput rollout")
    p.add_argument("--repeats", type=evaluation.arg_positive_int, default=3)
    p.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    p.add_argument("--guide", type=evaluation.arg_guide_level, default=1.0)
    p.add_argument("--drift-steps", type=evaluation.arg_positive_int, default=60,
                   help="control steps after which drift is measured (60 = 0.5 s)")
    p.add_argument("--seed", type=evaluation.arg_seed, default=0)
    p.add_argument("--json", default=None, help="write the rows here (atomically, after each)")
    return p


def main(argv: list[str] | None = None) -> int:
    from throughput import bench_ours, run_meta, write_rows

    p = build_parser()
    args = p.parse_args(argv)
    try:
        settings = [parse_setting(s) for s in (args.setting if args.setting is not None
                                               else DEFAULT_SETTINGS)]
        reference = parse_setting(args.reference)
    except ValueError as e:
        p.error(str(e))
    episode = C.with_overrides(C.EnvConfig(), reference).episode_steps
    if args.drift_steps > episode:
        p.error(f"--drift-steps must be in 1..{episode} (the episode), got {args.drift_steps}")

    meta = {**run_meta(), "terrain": args.terrain, "difficulty": args.difficulty,
            "guide": args.guide, "batch": args.batch, "reference": label(reference)}
    print(meta)
    ref = guided_episodes(args.terrain, reference, args.batch, args.difficulty, args.guide,
                          args.drift_steps, args.seed)
    rows = []
    print(f"{'setting':46} {'steps/s':>9} {'compile':>7} {'success':>7} {'path %':>6} "
          f"{'falls':>5} {'pen. mm':>7} {'max mm':>6} {'drift mm':>8}")
    for overrides in [reference] + settings:
        ep = ref if overrides is reference else guided_episodes(
            args.terrain, overrides, args.batch, args.difficulty, args.guide, args.drift_steps,
            args.seed)
        tp = bench_ours(args.terrain, args.throughput_batch, args.steps, args.repeats, False,
                        True, list(overrides), depth=False)
        row = {"setting": label(overrides), "reference": overrides is reference,
               "steps_per_s": tp["steps_per_s"], "compile_s": tp["compile_s"],
               "throughput_batch": args.throughput_batch,
               **{k: v for k, v in ep.items() if k != "drift_pos"},
               "drift_m": drift(ep["drift_pos"], ref["drift_pos"]),
               "drift_steps": args.drift_steps}
        rows.append(row)
        print(f"{row['setting']:46} {row['steps_per_s']:9,.0f} {row['compile_s']:7.1f} "
              f"{row['success_rate']:7.2f} {row['distance_pct']:6.1f} {row['fall_rate']:5.2f} "
              f"{1e3 * row['penetration_mean_m']:7.1f} {1e3 * row['penetration_max_m']:6.1f} "
              f"{1e3 * row['drift_m']:8.1f}", flush=True)
        if args.json:
            write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
