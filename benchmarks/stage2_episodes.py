"""How many stage-2 episodes per env a run's guide decay took, and the continuous rate like it.

The paper's continuous-decay ablation lowers f by x0.995 every stage-2 episode, a rate it
found "similar" to its success-based decay (x0.65 per advance): 598 episodes from f 1 to
under 0.05. With hundreds of envs the policy learns from all of them, so each env needs far
fewer episodes of its own to earn its advances, and the rate that matches the
success-based decay is another. For each run directory
this reads its metrics.jsonl and config.json and estimates the stage-2 episodes per env

    sum over reports of  (steps in the report / num_envs / train/length) * levels/stage_guide

(the report's mean episode length, and the share of envs in stage 2 at its end: an estimate,
good to a report's width), then the rate R = guide_threshold^(1/episodes) that would end
stage 2 after as many episodes, and the env steps that x0.995 would take at the run's mean
stage-2 episode length.

    python benchmarks/stage2_episodes.py benchmarks/policies/flat_gpu_stages-1-2 \
        benchmarks/policies/flat_gpu_no-stage-1 policies/flat
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # curriculum_floor.episodes_per_env

import curriculum_floor  # noqa: E402

from mjx_biped import curriculum, evaluation, presets, training  # noqa: E402
from mjx_biped.config import EnvConfig  # noqa: E402

STAGE2 = "levels/stage_guide"  # the share of envs in stage 2 at a report's end
# The paper's rate, x0.995 per stage-2 episode, as the continuous-decay preset holds it.
PAPER_RATE = presets.PRESETS["continuous-decay"]["curriculum"]["continuous_decay"]


def stage2_episodes(rows: list[dict], num_envs: int) -> tuple[float, float, int | None,
                                                                 int | None]:
    """(episodes per env in stage 2, their mean length in steps, the first report's step with
    envs in stage 2, the first after it with none left there) from a run's metrics rows."""
    episodes = curriculum_floor.episodes_per_env(rows, num_envs, share=STAGE2)
    steps = sum((b["step"] - a["step"]) / num_envs * float(b.get(STAGE2, 0.0))
                for a, b in zip([{"step": 0}] + rows, rows) if b.get("train/length"))
    first = next((int(r["step"]) for r in rows if r.get(STAGE2, 0.0) > 0), None)
    last = None if first is None else next(
        (int(r["step"]) for r in rows if r["step"] > first and r.get(STAGE2, 0.0) == 0), None)
    return episodes, (steps / episodes if episodes > 0 else 0.0), first, last


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = evaluation.argument_parser(prog="stage2_episodes.py",
                                        description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path, help="run or policy folders")
    parser.add_argument("--json", default=None, help="also write the rows here (atomically)")
    args = parser.parse_args(argv)
    missing = [r for r in args.runs
               if not ((r / "metrics.jsonl").is_file() and (r / "config.json").is_file())]
    if missing:  # before any is read: no half-written output
        parser.error(f"{missing[0]} is not a run folder (it needs metrics.jsonl and config.json)")
    out = []
    for run in args.runs:
        cfg = training.load_config(run / "config.json")
        c = cfg.env.curriculum
        rows = training.read_metrics(run / "metrics.jsonl")
        episodes, length, first, last = stage2_episodes(rows, cfg.ppo.num_envs)
        if first is None:
            print(f"{run}: no report with envs in stage 2")
            continue
        paper = curriculum.continuous_decay_episodes(_with_paper_rate(cfg.env))
        row = dict(run=str(run), num_envs=cfg.ppo.num_envs, guide_threshold=c.guide_threshold,
                   stage2_first_report=first, stage2_empty_report=last,
                   stage2_episodes_per_env=round(episodes, 1),
                   stage2_mean_episode_steps=round(length, 1),
                   # only where stage 2 emptied: before that the count is a lower bound
                   matched_rate=(round(c.guide_threshold ** (1.0 / episodes), 4)
                                 if episodes > 0 and last is not None else None),
                   guide_mean_at_end=rows[-1].get("levels/guide") if rows else None,
                   paper_rate_episodes=paper,
                   paper_rate_env_steps=round(paper * cfg.ppo.num_envs * length))
        out.append(row)
        ended = (f"emptied by the report at {last:,}; matched rate {row['matched_rate']}"
                 if last is not None else
                 f"not emptied by the last report (mean f {row['guide_mean_at_end']:.3f})")
        print(f"{run}: {row['stage2_episodes_per_env']} stage-2 episodes per env from the "
              f"report at {first:,} ({cfg.ppo.num_envs} envs, {length:,.0f} steps an "
              f"episode), {ended}; x{PAPER_RATE:g} needs {paper} episodes, "
              f"{row['paper_rate_env_steps']:,} env steps at that length")
    if args.json:
        write_rows(args.json, run_meta(), out)
    return 0


def _with_paper_rate(env_cfg: EnvConfig) -> EnvConfig:
    """`env_cfg` with the paper's continuous decay (PAPER_RATE per stage-2 episode)."""
    c = dataclasses.replace(env_cfg.curriculum, continuous_decay=PAPER_RATE, hold_guide=False,
                            stage2=True)
    return dataclasses.replace(env_cfg, curriculum=c)


if __name__ == "__main__":
    sys.exit(main())
