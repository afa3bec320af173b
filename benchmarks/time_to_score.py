"""Time to score: wall-clock and env steps until a policy reaches a distance percentage.

Trains one run (train.py's configuration, any KEY=VALUE overrides) with the periodic
evaluation of every report (guide off, `eval_difficulty`, `eval_trials` trials) and stops at
the first report whose evaluation reaches `--target` (TrainConfig.stop_at_pct) or when the
wall-clock `--budget` would be overrun. With `--keep-training` it goes on to the budget and
still records the first report that reached the target (the last checkpoint is then the
better policy). The periodic evaluation uses fewer trials than the paper's 500, so the
checkpoint the run ended at is evaluated again with `--trials` (500); both are recorded:

    python benchmarks/time_to_score.py --terrain stairs --target 57.6 --budget 540 \
        --run-dir /tmp/tts-stairs --json tts.json num_evals=40
    python benchmarks/time_to_score.py --terrain stairs --results results --json tts.json
        # into results/runs/stairs/full-s0, the run `experiments main --no-train` evaluates

Wall-clock counts from the start of training (compile included; Python start-up and the
confirming evaluation not). `compile_s_estimate` is the first epoch's time minus the median
of the later ones. Numbers go to benchmarks/RESULTS.md with the card, date, commit and
command the JSON records.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import evaluation, experiments, terrain, training  # noqa: E402


def first_hit(rows: list[dict], target: float) -> dict | None:
    """The first report (after step 0) whose periodic evaluation reached `target` percent."""
    for row in rows:
        if row["step"] > 0 and row.get("eval/distance_pct", -1.0) >= target:
            return row
    return None


def epoch_seconds(rows: list[dict]) -> list[float]:
    """Wall-clock of each training epoch (its evaluation included), the first counted from
    the start of training. (Older runs wrote the step-0 line's wall_s when the first
    epoch ended, so it is not used as the start mark.)"""
    walls = [0.0] + [r["wall_s"] for r in rows if r["step"] > 0]
    return [b - a for a, b in zip(walls, walls[1:])]


def compile_estimate(rows: list[dict]) -> float | None:
    """First epoch minus the median later epoch: the training program's compile time (and
    the env's set-up before it)."""
    epochs = epoch_seconds(rows)
    if len(epochs) < 2:
        return None
    return max(epochs[0] - statistics.median(epochs[1:]), 0.0)


def summarize_run(rows: list[dict], target: float) -> dict:
    """What the benchmark reports of a run's metrics lines."""
    hit = first_hit(rows, target)
    trained = [r for r in rows if r["step"] > 0]
    best = max(trained, key=lambda r: r.get("eval/distance_pct", -1.0), default=None)
    later = [r["sps"] for r in trained[1:]]  # the first epoch includes the compile
    return {
        "target_pct": target, "reached": hit is not None,
        "steps_to_target": hit["step"] if hit else None,
        "wall_s_to_target": hit["wall_s"] if hit else None,
        "periodic_eval_pct": hit["eval/distance_pct"] if hit else None,
        "periodic_eval_trials": hit.get("eval/trials") if hit else None,
        "best_periodic_pct": best.get("eval/distance_pct") if best else None,
        "best_step": best["step"] if best else None,
        "last_step": rows[-1]["step"] if rows else 0,
        "last_wall_s": rows[-1]["wall_s"] if rows else 0.0,
        "train_steps_per_s_median": statistics.median(later) if later else None,
        "compile_s_estimate": compile_estimate(rows),
        "curve": [{k: r.get(k) for k in ("step", "wall_s", "eval/distance_pct",
                                         "levels/difficulty", "levels/guide", "levels/perturb")}
                  for r in rows],
    }


def run_dir_of(args: argparse.Namespace, cfg: training.TrainConfig) -> pathlib.Path:
    """`--run-dir` as given, or the run folder the experiments layout of `--results` names
    for this config (its camera read off the config itself, so any spelling of
    env.depth.enabled names the same folder)."""
    if args.run_dir is not None:
        return pathlib.Path(args.run_dir)
    layout = experiments.Layout(pathlib.Path(args.results))
    return layout.run(args.terrain, args.ablation, cfg.seed, experiments.camera_of(cfg))


def build_parser() -> argparse.ArgumentParser:
    parser = evaluation.argument_parser(prog="time_to_score.py", description=__doc__.split(
        "\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--terrain", choices=terrain.TERRAINS, default="stairs")
    parser.add_argument("--target", type=float, default=57.6,
                        help="distance percentage to reach (default 57.6, the paper's stairs)")
    parser.add_argument("--budget", type=float, default=540.0, metavar="SECONDS",
                        help="wall-clock limit of the training, compile included (default 540)")
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=500,
                        help="trials of the confirming evaluation (default 500)")
    parser.add_argument("--ablation", default="full", metavar="NAME",
                        help=f"curriculum preset: {', '.join(training.ABLATIONS)}")
    parser.add_argument("--keep-training", action="store_true",
                        help="do not stop at the target: train to the budget (or the run's "
                             "timesteps) and report the first report that reached it")
    parser.add_argument("--no-confirm", action="store_true",
                        help="skip the confirming evaluation (e.g. when the experiments "
                             "command evaluates the same checkpoint next)")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--run-dir", help="a new run directory")
    where.add_argument("--results", metavar="DIR",
                       help="an experiments results folder: train into the run folder its "
                            "layout names for the terrain, ablation, seed and camera "
                            "(runs/<terrain>/<ablation>[-blind]-s<seed>), so that "
                            "`python -m mjx_biped.experiments main --no-train` evaluates it")
    parser.add_argument("--json", required=True, help="where to write the result")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="TrainConfig overrides, as train.py takes them")
    return parser


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = build_parser()
    args = parser.parse_args(argv)
    if not 0 < args.target <= 100:
        parser.error(f"--target must be a distance percentage in (0, 100], got {args.target}")
    if not args.budget > 0:
        parser.error(f"--budget must be a number of seconds > 0, got {args.budget}")
    for item in args.overrides:
        if "=" not in item:
            parser.error(f"{item!r} is not a KEY=VALUE override (e.g. ppo.num_envs=2048)")
    try:
        cfg = training.resolve_config(args.terrain, args.overrides, ablation=args.ablation)
        cfg = dataclasses.replace(cfg, time_budget_s=args.budget,
                                  stop_at_pct=0.0 if args.keep_training else args.target)
        training.validate(cfg)
        run_dir = run_dir_of(args, cfg)
        training.prepare_run(run_dir, cfg, resume=False)
    except training.UsageError as e:
        parser.error(str(e))
    meta = run_meta()
    summary = training.train(cfg, run_dir, show_progress=False)
    result = summarize_run(training.read_metrics(run_dir / "metrics.jsonl"), args.target)
    result.update(terrain=args.terrain, ablation=args.ablation, num_envs=cfg.ppo.num_envs,
                  depth=cfg.env.depth.enabled, eval_difficulty=cfg.eval_difficulty,
                  budget_s=args.budget, overrides=list(args.overrides),
                  stopped_at_target=summary["stopped_at_target"])
    # The checkpoint the run ended at (the hit, if it stopped there) at the paper's trial count.
    if not args.no_confirm:
        start = time.perf_counter()
        policy, run_cfg = evaluation.load_policy(str(run_dir))
        confirm = evaluation.evaluate(policy, evaluation.eval_env_for(run_cfg),
                                      trials=args.trials, difficulty=cfg.eval_difficulty,
                                      seed=cfg.seed)
        result["confirm"] = {**evaluation.public(confirm), "step": summary["steps"],
                             "seconds": time.perf_counter() - start}
    write_rows(args.json, meta, [result])
    line = (f"{args.terrain}: target {args.target:g}% "
            + (f"reached at {result['steps_to_target']:,} env steps, "
               f"{result['wall_s_to_target']:.0f} s (periodic eval "
               f"{result['periodic_eval_pct']:.1f}%)" if result["reached"]
               else f"not reached in {result['last_wall_s']:.0f} s / {result['last_step']:,} "
                    f"steps (best periodic {result['best_periodic_pct']}%)"))
    if "confirm" in result:
        c = result["confirm"]
        line += (f"; {args.trials}-trial eval of step {c['step']:,}: {c['distance_pct']:.1f}% "
                 f"(95% CI {c['distance_pct_ci95'][0]:.1f}-{c['distance_pct_ci95'][1]:.1f})")
    print(line + f"; train {result['train_steps_per_s_median'] or 0:,.0f} steps/s, compile "
          f"~{result['compile_s_estimate'] or 0:.0f} s; {meta['device']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
