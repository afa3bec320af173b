"""How far the guide alone carries the robot: a zero-action policy at each guide level.

Stage 2 of the curriculum lowers an env's guide level f by x0.65 per success. While the guide
by itself still brings a zero-action robot to the path's end, those successes cost the policy
nothing: they say how many of stage 2's advances come free, and where the policy has to take
over. For each terrain and f, `--trials` episodes at `--difficulty`, zero actions, report
the success rate and the mean percentage of the path. `--layout train` (the default) is the
world stage 2 runs on: two artifacts, four samples, the training time limit, pushes of the
lowest perturbation level. `--layout eval` is eval.py's world (seven artifacts, the time
limit from the longest path, no pushes), so the guide alone can be set beside a
checkpoint's `eval.py --guide F` on the same paths: give `--variants` the run's
`eval_variants` (train.py's CPU configuration uses 4; the default here is 16, TrainConfig's).
A sample's terrain depends on its index, not on how many there are, so the first N are the
same paths in both.

    python benchmarks/guide_alone.py --terrain flat stairs --guide 1 0.65 0.42 0.27 0.18 0.12

EnvConfig overrides after the options change the world, e.g.
`termination.leg_in_terrain=false` for the rules before a leg inside the terrain was a fall.
"""

from __future__ import annotations

import pathlib
import sys

import jax.numpy as jnp

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import config as config_lib  # noqa: E402
from mjx_biped import evaluation, terrain  # noqa: E402
from mjx_biped.config import EnvConfig, TrainConfig  # noqa: E402
from mjx_biped.env import BipedEnv  # noqa: E402


def zero_policy(action_size: int):
    """No action: only the guide (and gravity) move the robot."""
    def policy(obs: dict, key: object) -> jnp.ndarray:
        return jnp.zeros((obs["state"].shape[0], action_size))
    return policy


def world(kind: str, difficulty: int, cfg: EnvConfig, layout: str,
          variants: int | None = None) -> BipedEnv:
    """The env the zero-action trials run in: stage 2's world or eval.py's (see the docstring).

    `variants`: terrain samples (default 4 on the training layout, as the curriculum's grid
    rows are few; TrainConfig's eval_variants on the evaluation layout)."""
    if layout == "train":
        return evaluation.make_eval_env(kind, difficulty, cfg, n_variants=variants or 4,
                                        time_limit=cfg.termination.time_limit, layout="train")
    defaults = TrainConfig()  # eval.py's own defaults for a run that sets none
    return evaluation.make_eval_env(kind, difficulty, cfg,
                                    n_variants=variants or defaults.eval_variants,
                                    time_limit=defaults.eval_time_limit, layout="eval")


def default_perturb(cfg: EnvConfig, layout: str) -> float:
    """Push magnitude when --perturb is not given: training's lowest level, or eval.py's 0."""
    return cfg.perturb.initial_magnitude if layout == "train" else 0.0


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = evaluation.argument_parser(prog="guide_alone.py", description=__doc__.split("\n")[0])
    parser.add_argument("--terrain", choices=terrain.TERRAINS, nargs="+",
                        default=list(terrain.TERRAINS))
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    parser.add_argument("--guide", type=evaluation.arg_guide_level, nargs="+",
                        default=[1.0, 0.65, 0.4225, 0.2746, 0.1785, 0.116, 0.0754])
    parser.add_argument("--perturb", type=evaluation.arg_newtons, default=None,
                        help="N (default: on train the training's lowest level, "
                             "perturb.initial_magnitude; on eval 0, as eval.py)")
    parser.add_argument("--layout", choices=terrain.LAYOUTS, default="train",
                        help="train: stage 2's world (default); eval: eval.py's world")
    parser.add_argument("--variants", type=evaluation.arg_positive_int, default=None,
                        metavar="N", help="terrain samples (default 4 on train, "
                                          f"{TrainConfig().eval_variants} on eval)")
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=32)
    parser.add_argument("--seed", type=evaluation.arg_seed, default=0)
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="EnvConfig overrides, e.g. termination.leg_in_terrain=false")
    args = parser.parse_intermixed_args(argv)
    try:
        cfg = config_lib.with_overrides(EnvConfig(), args.overrides)
    except ValueError as e:
        parser.error(str(e))
    perturb = default_perturb(cfg, args.layout) if args.perturb is None else args.perturb
    meta, rows = run_meta(), []
    print(f"{'terrain':8} {'guide':>6} {'success':>8} {'distance %':>10} {'leg falls':>9}")
    for kind in args.terrain:
        env = world(kind, args.difficulty, cfg, args.layout, args.variants)
        for f in args.guide:
            result = evaluation.evaluate(zero_policy(env.action_size), env, trials=args.trials,
                                         difficulty=args.difficulty, perturb=perturb,
                                         seed=args.seed, guide=f)
            rows.append({"terrain": kind, "difficulty": args.difficulty, "guide": f,
                         "perturb": perturb, **evaluation.public(result)})
            print(f"{kind:8} {f:6.3f} {result['success_rate']:8.2f} "
                  f"{result['distance_pct']:10.1f} {result['fall_leg_rate']:9.2f}", flush=True)
            if args.json:
                write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
