"""End-to-end training throughput: environment steps per second while Brax PPO trains.

For each batch size, a short train.py run (stairs, depth camera on by default, the full
curriculum) through the project's own training code; the figure is the median over its
epochs after the first (the first pays the compile) of env steps / epoch wall-clock, PPO
updates included, periodic evaluation excluded. In the same process, for comparison, the
raw environment step rate (throughput.py's autoreset rollout, physics + depth) and Brax's MJX
humanoid at the same batch size.

    python benchmarks/train_throughput.py --batch 4096 8192 --json out.json   # GPU
    python benchmarks/train_throughput.py ppo.batch_size=32 ppo.num_minibatches=8 --batch 32 --epochs 3   # CPU

KEY=VALUE words are TrainConfig overrides (e.g. env.depth.enabled=false); put them before
--batch, whose list would take them.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import tempfile
import time


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import throughput  # noqa: E402  (the sibling benchmark: raw env and humanoid timings)


def bench_training(kind: str, batch: int, epochs: int, updates: int, overrides: list[str]
                   ) -> dict:
    """Train `epochs` epochs of `updates` PPO rounds at `batch` envs; steps/s per epoch."""
    from mjx_biped import training

    base = training.resolve_config(kind, overrides, num_envs=batch, on_cpu=False)
    per_update = training.make_plan(base).steps_per_training_step
    # epochs + 1 reports (the first before training), `updates` PPO rounds per epoch.
    cfg = training.resolve_config(
        kind, [*overrides, f"num_evals={epochs + 1}", "eval_trials=8", "eval_variants=2"],
        num_envs=batch, timesteps=per_update * updates * epochs, on_cpu=False)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = pathlib.Path(tmp) / "run"
        t0 = time.perf_counter()
        training.train(cfg, run_dir, show_progress=False, log=lambda line: None)
        wall = time.perf_counter() - t0
        rows = training.read_metrics(run_dir / "metrics.jsonl")
    sps = [r["sps"] for r in rows if r.get("step", 0) > 0 and r.get("sps")]
    return {
        "env": f"train-{kind}" + ("+depth" if cfg.env.depth.enabled else ""),
        "batch": batch, "env_steps": rows[-1]["step"] if rows else 0,
        "epochs": len(sps), "wall_s": wall,
        "first_epoch_steps_per_s": sps[0] if sps else None,
        "steps_per_s": statistics.median(sps[1:]) if len(sps) > 1 else None,
        "per_epoch_steps_per_s": sps,
        "unroll_length": cfg.ppo.unroll_length, "batch_size": cfg.ppo.batch_size,
        "num_minibatches": cfg.ppo.num_minibatches,
        "updates_per_batch": cfg.ppo.num_updates_per_batch,
    }


def build_parser() -> argparse.ArgumentParser:
    """The command line (one-line errors, exit code 2)."""
    from mjx_biped import evaluation, terrain

    p = evaluation.argument_parser(prog="train_throughput.py", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=evaluation.arg_positive_int, nargs="+", default=[4096, 8192])
    p.add_argument("--epochs", type=evaluation.arg_positive_int, default=4,
                   help="timed epochs per training run")
    p.add_argument("--updates", type=evaluation.arg_positive_int, default=5,
                   help="PPO update rounds per epoch")
    p.add_argument("--terrain", choices=terrain.TERRAINS, default="stairs")
    p.add_argument("--steps", type=evaluation.arg_positive_int, default=120,
                   help="control steps of the raw rollouts")
    p.add_argument("--no-compare", action="store_true", help="skip the raw env and humanoid")
    p.add_argument("--json", help="write the rows as JSON here (after every row)")
    p.add_argument("overrides", nargs="*", help="TrainConfig overrides")
    return p


def main(argv: list[str] | None = None) -> int:
    from mjx_biped import training

    p = build_parser()
    args = p.parse_args(argv)
    # Every batch size's config is checked before anything compiles (the PPO batch must
    # divide by the env count, and so on), with the training's own one-line messages.
    try:
        cfgs = [training.resolve_config(args.terrain, args.overrides, num_envs=b, on_cpu=False)
                for b in args.batch]
    except training.UsageError as e:
        p.error(str(e))
    meta = throughput.run_meta()
    print(json.dumps(meta), flush=True)

    # The raw-env comparison runs the same env config the training run resolves to.
    env_overrides = [o.removeprefix("env.") for o in args.overrides if o.startswith("env.")]
    depth = cfgs[0].env.depth.enabled
    rows = []

    def record(r: dict) -> None:  # printed and written as soon as measured: a call cut off
        rows.append(r)            # at its limit keeps every row it finished
        sps = r.get("steps_per_s")
        print(f"{r['env']:>28} batch {r['batch']:>6}: "
              + (f"{sps:>11,.0f} env steps/s" if sps else "n/a"), flush=True)
        if args.json:
            throughput.write_rows(args.json, meta, rows)

    for batch in args.batch:
        record(bench_training(args.terrain, batch, args.epochs, args.updates, args.overrides))
        if not args.no_compare:
            record(throughput.bench_ours(args.terrain, batch, args.steps, 3, False, True,
                                         env_overrides, depth=depth))
            record(throughput.bench_humanoid(batch, args.steps, 3, False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
