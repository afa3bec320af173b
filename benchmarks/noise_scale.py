"""What a smaller exploration std would do to a checkpoint's walk as training acts.

The curriculum counts the successes of the policy's drawn actions, not of its mode. This
evaluates a checkpoint with its actions drawn from its distribution, the std multiplied by
each of --scales (ppo.action_std_scale, as a run started from the checkpoint with
`--init-from ... ppo.action_std_scale=S` would draw them at its first step), at a guide
level, and with its mode for reference.

    python benchmarks/noise_scale.py results/runs/steps/full-s0 --scales 1 0.5 \
        --guide 0.275 --trials 64 --json out.json
"""

from __future__ import annotations

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_json

from mjx_biped import evaluation, training  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    parser = evaluation.argument_parser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", metavar="RUN_DIR_OR_CHECKPOINT")
    parser.add_argument("--scales", nargs="+", type=float, default=[1.0, 0.5],
                        help="std multipliers to draw with (default 1 0.5)")
    parser.add_argument("--no-mode", action="store_true", help="skip the mode's row")
    parser.add_argument("--guide", type=float, default=0.0, help="guide level f (default 0)")
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, metavar="OUT.json")
    return parser


def main(argv: list[str] | None = None) -> int:
    import throughput

    args = build_parser().parse_args(argv)
    try:
        if not 0.0 <= args.guide <= 1.0:
            raise ValueError(f"--guide must be in 0..1, got {args.guide}")
        policies = [] if args.no_mode else [("mode", *training.load_checkpoint_policy(args.run))]
        policies += [(f"drawn, std x {s:g}", *training.load_checkpoint_policy(
            args.run, deterministic=False, action_std_scale=s)) for s in args.scales]
    except (ValueError, evaluation.CheckpointError) as e:
        build_parser().error(str(e))
    rows = []
    for name, policy, cfg in policies:
        env = evaluation.eval_env_for(cfg, args.difficulty)
        result = evaluation.evaluate(policy, env, trials=args.trials, difficulty=args.difficulty,
                                     seed=args.seed, guide=args.guide)
        row = {"actions": name, "action_std_scale": cfg.ppo.action_std_scale,
               **{k: v for k, v in result.items() if not k.startswith("_")}}
        rows.append(row)
        print(f"{name}: {row['distance_pct']:.1f}% ({row['distance_pct_ci95'][0]:.1f}-"
              f"{row['distance_pct_ci95'][1]:.1f}), {100 * row['success_rate']:.1f}% to the end",
              flush=True)
        if args.json:  # after every row, so a run cut short keeps what it measured
            throughput.write_json(args.json, {"meta": {**throughput.run_meta(),
                                                       "run": args.run, "guide": args.guide},
                                              "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
