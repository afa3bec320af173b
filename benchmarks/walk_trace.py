"""Where a policy's walk goes: the base's path of the first recorded trials of an evaluation.

eval.py says how far along the path a policy gets and how its trials end; this says how
they got there: for each trial the evaluation records (its first three), the base's
position along the spawn's heading and sideways of it, its height, roll, pitch and yaw, at
--points evenly spaced moments from the start to the trial's end. A walk that sidesteps
off its line, turns off it, sinks or tips shows as such. --terrain-constant sets a module
constant of mjx_biped.terrain before the terrain is built (the layout studies of
RESULTS.md, e.g. STONE_WIDTH=1.5 STONE_FLOOR=0 for a solid corridor where the stones were).

    python benchmarks/walk_trace.py benchmarks/policies/steps_43M --difficulty 1 \
        --terrain-constant STONE_WIDTH=1.5 STONE_FLOOR=0 --json out.json
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_json

from mjx_biped import evaluation, terrain  # noqa: E402


def quat_to_rpy(quat: np.ndarray) -> np.ndarray:
    """(..., 4) MuJoCo quaternions (w, x, y, z) -> (..., 3) roll, pitch, yaw in degrees.

    The host-side, float64 twin of `sensing.quat_to_rpy` (the same ZYX angles), for recorded
    poses: that one runs in float32 on single quaternions inside the jitted step."""
    w, x, y, z = np.moveaxis(np.asarray(quat, np.float64), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.stack([roll, pitch, yaw], axis=-1))


def trace(qpos: np.ndarray, points: int) -> dict[str, list[float]]:
    """One trial's recorded qpos (frames, nq) at `points` evenly spaced frames: the base's
    distance ahead along its starting heading and offset to the left of it (m, from the
    start), height (m) and roll, pitch and yaw (deg; yaw relative to the start)."""
    if len(qpos) < 1 or points < 2:
        raise ValueError(f"need at least one frame and two points, got {len(qpos)} and {points}")
    idx = np.linspace(0, len(qpos) - 1, points).round().astype(int)
    rpy = quat_to_rpy(qpos[idx, 3:7])
    heading = np.radians(quat_to_rpy(qpos[0, 3:7])[2])
    d = qpos[idx, :2] - qpos[0, :2]
    ahead = d[:, 0] * np.cos(heading) + d[:, 1] * np.sin(heading)
    left = -d[:, 0] * np.sin(heading) + d[:, 1] * np.cos(heading)
    yaw = (rpy[:, 2] - np.degrees(heading) + 180.0) % 360.0 - 180.0
    r = lambda a: [round(float(v), 3) for v in a]  # noqa: E731
    return {"ahead_m": r(ahead), "left_m": r(left), "z_m": r(qpos[idx, 2]),
            "roll_deg": r(rpy[:, 0]), "pitch_deg": r(rpy[:, 1]), "yaw_deg": r(yaw)}


def terrain_constant(text: str) -> tuple[str, float]:
    """NAME=VALUE for a float constant of mjx_biped.terrain (argparse type)."""
    name, _, value = text.partition("=")
    valid = sorted(k for k, v in vars(terrain).items()
                   if k.isupper() and isinstance(v, float))
    if name not in valid:
        raise argparse.ArgumentTypeError(
            f"{name!r} is not a float constant of mjx_biped.terrain (valid: {', '.join(valid)})")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: the value must be a number") from None


def build_parser() -> argparse.ArgumentParser:
    parser = evaluation.argument_parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", metavar="RUN_DIR_OR_CHECKPOINT")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                        help="evaluation-world settings, as eval.py takes them")
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    parser.add_argument("--guide", type=evaluation.arg_guide_level, default=0.0)
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=8,
                        help="trials run (the first three are recorded; default 8)")
    parser.add_argument("--seed", type=evaluation.arg_seed, default=0)
    parser.add_argument("--points", type=evaluation.arg_positive_int, default=8,
                        help="moments per trial, start and end included (default 8)")
    parser.add_argument("--terrain-constant", type=terrain_constant, nargs="+", default=[],
                        metavar="NAME=VALUE", help="mjx_biped.terrain constants to set first")
    parser.add_argument("--json", default=None, metavar="OUT.json")
    return parser


def main(argv: list[str] | None = None) -> int:
    import throughput

    parser = build_parser()
    args = parser.parse_intermixed_args(argv)
    if args.points < 2:
        parser.error(f"--points must be >= 2, got {args.points}")
    if args.json and not pathlib.Path(args.json).absolute().parent.is_dir():
        parser.error(f"--json: folder {pathlib.Path(args.json).absolute().parent} does not exist")
    for name, value in args.terrain_constant:
        setattr(terrain, name, value)
    try:
        evaluation.check_env_overrides(args.overrides)
        policy, cfg = evaluation.load_policy(args.run)
        cfg = evaluation.with_env_overrides(cfg, args.overrides)
    except (ValueError, evaluation.CheckpointError) as e:
        parser.error(str(e))
    env = evaluation.eval_env_for(cfg, args.difficulty)
    trials = evaluation.Evaluator(env, args.trials).run(
        policy, seed=args.seed, guide=args.guide, difficulty=args.difficulty)
    print(f"{args.trials} trials: distance {np.round(trials.distance, 2).tolist()} m "
          f"({np.round(100 * trials.distance_frac, 1).tolist()}% of the path), "
          f"success {trials.success.astype(int).tolist()}, "
          f"fall {trials.fall.astype(int).tolist()}, into a pit or off the path "
          f"{trials.fall_pit.astype(int).tolist()}")
    rows = []
    for i in range(trials.poses.shape[0]):
        row = {"trial": i, "distance_m": float(trials.distance[i]),
               "success": bool(trials.success[i]), "fall": bool(trials.fall[i]),
               "fall_pit": bool(trials.fall_pit[i]), "steps": int(trials.steps[i]),
               **trace(trials.poses[i][: trials.frames[i]], args.points)}
        rows.append(row)
        print(f"trial {i} ({row['steps']} steps, {row['distance_m']:.2f} m):")
        for key in ("ahead_m", "left_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"):
            print(f"  {key:9s} " + " ".join(f"{v:7.2f}" for v in row[key]))
    if args.json:
        throughput.write_json(args.json, {
            "meta": {**throughput.run_meta(), "run": args.run, "difficulty": args.difficulty,
                     "guide": args.guide, "overrides": args.overrides,
                     "terrain_constants": dict(args.terrain_constant)},
            "distance_m": np.round(trials.distance, 3).tolist(),
            # How each trial ended: the distances alone cannot tell a walk to the path's
            # end from a fall near it (paths differ in length between terrain samples).
            "distance_pct": np.round(100 * trials.distance_frac, 2).tolist(),
            "success": trials.success.tolist(), "fall": trials.fall.tolist(),
            "timeout": trials.timeout.tolist(),
            "fall_pit": trials.fall_pit.tolist(), "traces": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
