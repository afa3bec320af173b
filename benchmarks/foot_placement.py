"""Where a policy puts its feet: each touchdown's sole corners over an edge, and the last
touchdown before each trial ends.

eval.py says that a steps policy falls into a pit; this says how its feet got there. The
rollout is eval.py's (probe.py), looked at every control step. A foot touches down when
one of its four sole spheres comes within CONTACT_GAP of the surface under it after
MIN_AIR_STEPS with none there. At that step each of its corners is "over an edge" as the
foothold reward term sees it (sensing.corners_over_edge): the surface under the sphere's
centre lies more than sensing.EDGE_DROP (5 cm) below the surface under the highest
touching sphere, a toe past the far edge of a stone, a heel short of the near one, a side
off it. Each touchdown gets a label from its corners over an edge:

    on            none (the whole sole over the surface it landed on)
    toe / heel    the front or back pair (stepped long / short)
    inner / outer the pair towards the other foot / away from it (stepped across / wide)
    <end> <side> corner   one corner
    only the <end> <side> corner on   three (only a heel on: the foot went past the edge)

    python benchmarks/foot_placement.py benchmarks/policies/steps_pathcmd_32M --trials 16
    python benchmarks/foot_placement.py RUN --guide 0.116 --json out.json

env.KEY=VALUE settings change the world as in eval.py.
"""

from __future__ import annotations

import collections
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta, probe

import probe  # noqa: E402
from mjx_biped import evaluation, paths, sensing  # noqa: E402
from mjx_biped.robot import SIDES, SOLE_CORNERS  # noqa: E402

CONTACT_GAP = 0.01  # m, a sphere's bottom this near the surface under it touches
MIN_AIR_STEPS = 6  # control steps (50 ms) with no sphere of the foot touching: a swing


def corner_parts() -> list[tuple[str, str]]:
    """(end, side) of each of a foot's four sole spheres in robot.SOLE_CORNERS order, the
    side as "left" / "right" of the foot (inner or outer depends on the foot)."""
    parts = []
    for c in SOLE_CORNERS:
        end, side = c.split("_")
        parts.append(("toe" if end == "front" else "heel", side))
    return parts


def label(over: np.ndarray, foot: str) -> str:
    """A touchdown's label from its corners over an edge ((4,) bool, SOLE_CORNERS order) and
    the foot ("right" or "left": its inner side is the other foot's)."""
    inner_side = "left" if foot == "right" else "right"
    parts = [(end, "inner" if side == inner_side else "outer")
             for (end, side), o in zip(corner_parts(), over) if o]
    if not parts:
        return "on"
    if len(parts) == 1:
        return f"{parts[0][0]} {parts[0][1]} corner"
    if len(parts) == 2:
        ends, sides = {p[0] for p in parts}, {p[1] for p in parts}
        if len(ends) == 1:
            return ends.pop()
        if len(sides) == 1:
            return sides.pop()
        return "diagonal corners"
    if len(parts) == 3:  # which corner is left on says which way the foot missed
        end, side = next((e, "inner" if sd == inner_side else "outer")
                         for (e, sd), o in zip(corner_parts(), over) if not o)
        return f"only the {end} {side} corner on"
    return "four corners"


def touchdowns(touching: np.ndarray, air: np.ndarray, min_air: int = MIN_AIR_STEPS
               ) -> tuple[np.ndarray, np.ndarray]:
    """One step of the touchdown detector: touching (trials, 2 feet) bool now, air the steps
    each foot has had no sphere touching so far. Returns (touchdown now, the new air)."""
    down = touching & (air >= min_air)
    return down, np.where(touching, 0, air + 1)


def placement_rollout(policy: evaluation.Policy, env: evaluation.BipedEnv, trials: int,
                      difficulty: int, seed: int, guide: float = 0.0) -> dict:
    """Every touchdown of every trial (trial, step, foot, % of the path, label), and each
    trial's end (success / fall / timeout, %, its last touchdown's label)."""
    r = env.robot
    n_corners = len(SOLE_CORNERS)

    def look(state):
        soles = state.pipeline_state.geom_xpos[r.sole_geoms]  # right foot's 4, then left's
        under = paths.ground_height(env.tables.heights, env.tables.cell, env.tables.origin,
                                    soles[:, :2]).reshape(len(SIDES), n_corners)
        gap = soles[:, 2].reshape(len(SIDES), n_corners) - r.sole_radius - under
        return gap, sensing.corners_over_edge(under, gap < CONTACT_GAP)

    # SIDES order is the sole geoms' (robot.SOLE_NAMES): the first foot's corners first.
    # Both feet stand at the start: no swing yet, so no touchdown until each has swung.
    air = np.zeros((trials, len(SIDES)), int)
    events = []
    last = ["none"] * trials
    end = {"distance_pct": np.zeros(trials), "success": np.zeros(trials, bool),
           "fall": np.zeros(trials, bool), "fall_pit": np.zeros(trials, bool),
           "timeout": np.zeros(trials, bool)}
    for t, metrics, live, (gap, over) in probe.rollout(policy, env, trials, difficulty,
                                                       seed, look, guide=guide):
        down, air = touchdowns((gap < CONTACT_GAP).any(axis=2), air)
        for i, f in zip(*np.nonzero(down & live[:, None])):
            name = label(over[i, f], SIDES[f])
            last[i] = name
            events.append({"trial": int(i), "step": t, "foot": SIDES[f],
                           "distance_pct": round(100.0 * float(metrics["distance_frac"][i]), 2),
                           "label": name})
        for k in end:
            value = 100.0 * metrics["distance_frac"] if k == "distance_pct" else metrics[k] > 0
            end[k] = np.where(live, value, end[k])
    outcome = np.where(end["success"], "success",
                       np.where(end["fall"], "fall", np.where(end["timeout"], "timeout", "-")))
    return {"touchdowns": events,
            "trials": [{"trial": i, "end": str(outcome[i]),
                        "fall_pit": bool(end["fall_pit"][i]),
                        "distance_pct": round(float(end["distance_pct"][i]), 2),
                        "last_touchdown": last[i]} for i in range(trials)]}


def summary(result: dict) -> dict:
    """Counts of every label over all touchdowns, and over each falling trial's last one."""
    labels = collections.Counter(e["label"] for e in result["touchdowns"])
    before_fall = collections.Counter(t["last_touchdown"] for t in result["trials"]
                                      if t["end"] == "fall")
    return {"touchdowns": len(result["touchdowns"]), "labels": dict(labels.most_common()),
            "falls": sum(t["end"] == "fall" for t in result["trials"]),
            "last_before_fall": dict(before_fall.most_common())}


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_json

    parser = probe.argument_parser("foot_placement.py", __doc__.split("\n\n")[0])
    parser.add_argument("--guide", type=evaluation.arg_guide_level, default=0.0)
    args = parser.parse_intermixed_args(argv)
    policy, env = probe.load(parser, args.path, args.overrides, args.difficulty, args.json)
    result = placement_rollout(policy, env, args.trials, args.difficulty, args.seed, args.guide)
    s = summary(result)
    share = {k: f"{v} ({100 * v / max(s['touchdowns'], 1):.0f}%)" for k, v in s["labels"].items()}
    print(f"{s['touchdowns']} touchdowns over {args.trials} trials: "
          + ", ".join(f"{k} {v}" for k, v in share.items()))
    print(f"{s['falls']} falls; the last touchdown before each: "
          + (", ".join(f"{k} {v}" for k, v in s["last_before_fall"].items()) or "-"))
    if args.json:
        write_json(args.json, {"meta": run_meta(), "checkpoint": args.path,
                               "difficulty": args.difficulty, "guide": args.guide,
                               "trials": args.trials, "seed": args.seed,
                               "overrides": args.overrides,
                               "constants": {"contact_gap_m": CONTACT_GAP,
                                             "min_air_steps": MIN_AIR_STEPS,
                                             "drop_m": sensing.EDGE_DROP},
                               "summary": s, **result})
    return 0


if __name__ == "__main__":
    sys.exit(main())
