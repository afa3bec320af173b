"""How many env steps a per-env curriculum needs before every env has finished it.

Each env climbs the paper's curriculum itself: 26 advances for the defaults (d1 -> d10,
seven guide decays to 0, ten push steps to 1000 N), each earned by three path ends in a
row. So the env steps (summed over envs) that a run needs grow with the number of envs, at
any throughput: `curriculum.curriculum_floor_steps`. This script prints that floor for a
range of batch sizes and training success rates, turns it into minutes at each batch
size's measured training rate, and, given runs' `metrics.jsonl`, how many episodes each
env of those runs has had so far. Arithmetic only (no simulation, no timing).

    python benchmarks/curriculum_floor.py --runs policies/stairs policies/gaps --json out.json
"""

from __future__ import annotations

import json
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import config as config_lib, curriculum, evaluation, presets  # noqa: E402

# Training env steps per second with the depth camera, default PPO settings, measured on an
# NVIDIA H100 80GB HBM3 (RESULTS.md: 256 envs, gaps, 2026-12-23; 4096 and 8192,
# train_throughput.py, 2026-12-15). Other batch sizes get no minutes column.
MEASURED_SPS = {256: 42_000.0, 4096: 106_864.0, 8192: 114_581.0}


def episodes_per_env(rows: list[dict], num_envs: int, share: str | None = None) -> float:
    """Episodes each env has run, summed over a run's reports: the steps between two
    reports over (envs x the mean training episode length the later one logged). With
    `share` (a metric such as "levels/stage_guide"), each report's count is weighted by the
    share of envs that metric gives at its end: the episodes per env spent in that stage."""
    total, last = 0.0, 0
    for r in rows:
        length = r.get("train/length")
        if length:
            weight = 1.0 if share is None else float(r.get(share, 0.0))
            total += (r["step"] - last) / (num_envs * float(length)) * weight
        last = r["step"]
    return total


def run_row(folder: pathlib.Path) -> dict:
    """What a run's metrics say: its envs, steps, episodes per env and training success."""
    from mjx_biped import training

    cfg = training.load_config(folder / "config.json")
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()
            if line.strip()]
    trained = [r for r in rows if "train/success" in r]
    n = cfg.ppo.num_envs
    return {"run": str(folder), "terrain": cfg.env.terrain.kind, "num_envs": n,
            "env_steps": rows[-1]["step"], "episodes_per_env": episodes_per_env(rows, n),
            "mean_train_success": (sum(r["train/success"] for r in trained) / len(trained)
                                   if trained else None),
            "mean_episode_steps": (sum(r["train/length"] for r in trained) / len(trained)
                                   if trained else None),
            "advances_to_finish": sum(curriculum.advances_per_stage(cfg.env).values())}


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = evaluation.argument_parser(prog="curriculum_floor.py",
                                        description=__doc__.split("\n")[0])
    parser.add_argument("--preset", choices=presets.ABLATIONS, default="full")
    parser.add_argument("--envs", type=evaluation.arg_positive_int, nargs="+",
                        default=[128, 256, 1024, 4096, 8192])
    parser.add_argument("--success", type=float, nargs="+", default=[1.0, 0.6, 0.4, 0.2],
                        help="training success rates (0 < s <= 1)")
    parser.add_argument("--episode-steps", type=float, default=600.0,
                        help="control steps per training episode (gaps and stairs: 500-700)")
    parser.add_argument("--runs", nargs="*", default=[], metavar="RUN",
                        help="run or policy folders whose metrics.jsonl to read")
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    args = parser.parse_args(argv)
    bad = [s for s in args.success if not 0.0 < s <= 1.0]
    if bad:
        parser.error(f"--success takes rates in (0, 1], got {bad[0]}")
    if not args.episode_steps > 0:
        parser.error(f"--episode-steps must be > 0, got {args.episode_steps}")
    missing = [r for r in args.runs if not (pathlib.Path(r) / "metrics.jsonl").is_file()
               or not (pathlib.Path(r) / "config.json").is_file()]
    if missing:
        parser.error(f"{missing[0]} is not a run folder (it needs metrics.jsonl and config.json)")

    env_cfg = presets.apply(args.preset, config_lib.EnvConfig())
    per_stage = curriculum.advances_per_stage(env_cfg)
    k = env_cfg.curriculum.successes_to_advance
    meta, rows = run_meta(), []
    print(f"preset {args.preset}: advances per stage {per_stage} ({sum(per_stage.values())}), "
          f"{k} successes in a row each, {args.episode_steps:.0f} steps per episode")
    print(f"{'envs':>6} {'success':>7} {'episodes/env':>12} {'env steps':>14} {'minutes':>8}")
    for n in args.envs:
        for s in args.success:
            steps = curriculum.curriculum_floor_steps(env_cfg, n, s, args.episode_steps)
            episodes = steps / (n * args.episode_steps)
            sps = MEASURED_SPS.get(n)
            minutes = steps / sps / 60.0 if sps else None
            rows.append({"kind": "floor", "preset": args.preset, "num_envs": n,
                         "success_rate": s, "episode_steps": args.episode_steps,
                         "episodes_per_env": episodes, "env_steps": steps,
                         "train_sps": sps, "minutes": minutes})
            shown = f"{minutes:8.1f}" if minutes is not None else f"{'-':>8}"
            print(f"{n:6d} {s:7.2f} {episodes:12.0f} {steps:14,.0f} {shown}")
    for run in args.runs:
        row = {"kind": "run", **run_row(pathlib.Path(run))}
        rows.append(row)
        trained = (f", mean training success {row['mean_train_success']:.2f}, mean episode "
                   f"{row['mean_episode_steps']:.0f} steps"
                   if row["mean_train_success"] is not None else ", no training report yet")
        print(f"{row['run']}: {row['terrain']}, {row['num_envs']} envs, "
              f"{row['env_steps']:,} steps, {row['episodes_per_env']:.0f} episodes per env"
              f"{trained}")
    if args.json:
        write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
