"""How deep a policy's soles go into the terrain, and when a leg is first inside it.

Rolls a committed policy out on the evaluation layout with the leg check off
(`termination.leg_in_terrain=false`, so that a leg inside does not end the trial) and probes
every control step: the deepest any sole sphere's bottom gets below the heightfield surface
under its centre, the first step (and path percentage) at which a thigh, shank or foot box
axis is inside the terrain (`BipedEnv.leg_in_terrain`), and where each trial ends.

    python benchmarks/sole_depth.py benchmarks/policies/stairs_cpu_path_command --trials 16
    python benchmarks/sole_depth.py benchmarks/policies/stairs_cpu_path_command env.sim.substeps=4

env.KEY=VALUE settings change the world as in eval.py.
"""

from __future__ import annotations

import pathlib
import sys

import jax.numpy as jnp
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta, probe

import probe  # noqa: E402
from mjx_biped import evaluation, paths  # noqa: E402


def probe_rollout(policy: evaluation.Policy, env: evaluation.BipedEnv, trials: int,
                  difficulty: int, seed: int) -> dict:
    """Per trial: deepest sole (cm below the surface), first step and % with a leg inside,
    % at the end (the episode as the env's own termination ends it)."""
    r = env.robot

    def look(state):
        data = state.pipeline_state
        soles = data.geom_xpos[r.sole_geoms]
        under = paths.ground_height(env.tables.heights, env.tables.cell, env.tables.origin,
                                    soles[:, :2])
        gap = soles[:, 2] - r.sole_radius - under
        return jnp.min(gap), env.leg_in_terrain(data), state.info["env"].variant

    deepest = np.zeros(trials)
    first_step = np.full(trials, -1)
    first_pct = np.full(trials, np.nan)
    end_pct = np.zeros(trials)
    variant = np.zeros(trials, int)
    for t, metrics, live, (gap, leg, variant) in probe.rollout(policy, env, trials,
                                                               difficulty, seed, look):
        pct = 100.0 * metrics["distance_frac"]
        deepest = np.where(live, np.minimum(deepest, gap), deepest)
        hit = live & leg & (first_step < 0)
        first_step[hit], first_pct[hit] = t, pct[hit]
        end_pct = np.where(live, pct, end_pct)
    return {"variant": variant.tolist(), "deepest_sole_cm": np.round(-100 * deepest, 2).tolist(),
            "first_leg_step": first_step.tolist(),
            "distance_pct_at_first_leg": [None if np.isnan(x) else round(float(x), 1)
                                          for x in first_pct],
            "distance_pct_at_end": np.round(end_pct, 1).tolist()}


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_json

    parser = probe.argument_parser("sole_depth.py", __doc__.split("\n")[0])
    args = parser.parse_intermixed_args(argv)
    overrides = ["env.termination.leg_in_terrain=false", *args.overrides]
    policy, env = probe.load(parser, args.path, overrides, args.difficulty, args.json)
    out = {"meta": run_meta(), "checkpoint": args.path, "difficulty": args.difficulty,
           "trials": args.trials, "seed": args.seed, "overrides": overrides,
           **probe_rollout(policy, env, args.trials, args.difficulty, args.seed)}
    walks = sorted({(v, d, e) for v, d, e in zip(out["variant"], out["deepest_sole_cm"],
                                                 out["distance_pct_at_end"])})
    print(f"{len(walks)} distinct walks of {args.trials} trials")
    print(f"deepest sole below the surface: {min(out['deepest_sole_cm']):.1f}-"
          f"{max(out['deepest_sole_cm']):.1f} cm")
    legs = [x for x in out["distance_pct_at_first_leg"] if x is not None]
    print(f"a leg inside the terrain in {len(legs)} of {args.trials} trials"
          + (f", first at {min(legs):.1f}-{max(legs):.1f}% of the path" if legs else "")
          + f"; trials end at {min(out['distance_pct_at_end']):.1f}-"
            f"{max(out['distance_pct_at_end']):.1f}%")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
