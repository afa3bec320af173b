"""The three-stage guided curriculum, with its levels held per environment in the state.

Each env carries its own terrain difficulty d, guide level f (1 = full gains, 0 = none),
perturbation magnitude p (N), the stage it is in and its streak of successes. `update` is
the pure rule applied when that env's episode ends:

- a success (the end of the path reached) extends the streak, anything else resets it;
- `successes_to_advance` (3) consecutive successes advance one step and reset the streak:
  stage 1 raises d by one; reaching `max_difficulty` starts stage 2, whose advances multiply
  f by `guide_decay` (0.65) until it falls under `guide_threshold`, when f becomes 0 and
  stage 3 starts; stage 3 raises p in `perturb_steps` linear steps to `perturb_end`, then
  the curriculum is done;
- a disabled stage is skipped; `continuous_decay` > 0 decays f every stage-2 episode
  whatever the outcome (the paper's "continuous decay" ablation) instead of per advance;
- not in the paper, off by default: with `guide_recover_after` = n > 0, n consecutive
  stage-2 failures undo one decay (f / guide_decay, at most the initial level). The streak
  then counts failures as negative numbers (-1, -2, ...) so no extra state is needed.
- not in the paper, off by default: with `guide_return_after` = n > 0, n consecutive
  failures in stage 3 or after it (f = 0) send the env back to stage 2 at the last guide
  level before 0 (`last_guide_level`), keeping p; failures count down the same way.
- not in the paper, off by default: with `guide_rejoin_gap` = n > 0, an env whose stage-2
  episode ends more than n decays above the median guide level of the batch's stage-2 envs
  takes that median level (`rejoin`, applied by the training wrapper, which sees the batch).

In the global mode (`mode="global"`) one set of levels is shared: the batch advances when a
`global_fraction` of envs have met the streak (see `update_global`).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_biped.config import CurriculumConfig, CurriculumStage, EnvConfig

MODES = ("per_env", "global")


@struct.dataclass
class Levels:
    """One env's curriculum position."""

    difficulty: jax.Array  # int32, terrain difficulty 1..12
    guide: jax.Array  # float32, guide gain scale f in [0, 1]
    perturb: jax.Array  # float32, perturbation magnitude p (N)
    stage: jax.Array  # int32, a CurriculumStage
    streak: jax.Array  # int32, consecutive successes at the current level (< 0: failures,
    # counted only with curriculum.guide_recover_after (stage 2) or guide_return_after
    # (stage 3 and done))


def validate(cfg: EnvConfig) -> None:
    """Raise ValueError (before any compilation) for an inconsistent curriculum config."""
    c = cfg.curriculum
    problems = []
    if c.mode not in MODES:
        problems.append(f"curriculum.mode must be one of {', '.join(MODES)}, got {c.mode!r}")
    if not 0.0 < c.global_fraction <= 1.0:
        problems.append(f"curriculum.global_fraction must be in (0, 1], got {c.global_fraction}")
    if c.successes_to_advance < 1:
        problems.append(f"curriculum.successes_to_advance must be >= 1, got {c.successes_to_advance}")
    if not 1 <= c.max_difficulty <= 12:
        problems.append(f"curriculum.max_difficulty must be in 1..12, got {c.max_difficulty}")
    if not 1 <= cfg.terrain.initial_difficulty <= c.max_difficulty:
        problems.append(f"terrain.initial_difficulty must be in 1..curriculum.max_difficulty "
                        f"({c.max_difficulty}), got {cfg.terrain.initial_difficulty}")
    if not 0.0 < c.guide_decay < 1.0:
        problems.append(f"curriculum.guide_decay must be in (0, 1), got {c.guide_decay}")
    if not 0.0 <= c.guide_threshold < 1.0:
        problems.append(f"curriculum.guide_threshold must be in [0, 1), got {c.guide_threshold}")
    if not (c.continuous_decay == 0.0 or 0.0 < c.continuous_decay < 1.0):
        problems.append(f"curriculum.continuous_decay must be 0 (off) or in (0, 1), "
                        f"got {c.continuous_decay}")
    if not 0.0 <= cfg.guide.initial_level <= 1.0:
        problems.append(f"guide.initial_level must be in [0, 1], got {cfg.guide.initial_level}")
    p0 = cfg.perturb.initial_magnitude
    if p0 < 0 or c.perturb_end < 0:
        problems.append(f"perturbation magnitudes must be >= 0, got perturb.initial_magnitude={p0}"
                        f" and curriculum.perturb_end={c.perturb_end}")
    elif c.stage3 and c.perturb_end < p0:
        problems.append(f"curriculum.perturb_end ({c.perturb_end}) must be >= "
                        f"perturb.initial_magnitude ({p0})")
    if c.perturb_steps < 1:
        problems.append(f"curriculum.perturb_steps must be >= 1, got {c.perturb_steps}")
    for name in ("guide_recover_after", "guide_return_after", "guide_rejoin_gap"):
        problems += _option_problems(c, name)
    if c.guide_return_after > 0:
        if not (c.stage2 and c.stage3):
            problems.append("curriculum.guide_return_after needs curriculum.stage2 and stage3 "
                            "(it returns from stage 3 to stage 2)")
        if cfg.guide.initial_level < c.guide_threshold:
            problems.append(f"curriculum.guide_return_after needs guide.initial_level "
                            f"({cfg.guide.initial_level}) >= curriculum.guide_threshold "
                            f"({c.guide_threshold}): there is no guide level to return to")
    if c.guide_rejoin_gap > 0:
        if not c.stage2:
            problems.append("curriculum.guide_rejoin_gap needs curriculum.stage2 (it moves "
                            "stage-2 guide levels)")
        if cfg.guide.initial_level <= 0:
            problems.append("curriculum.guide_rejoin_gap needs guide.initial_level > 0, got "
                            f"{cfg.guide.initial_level}")
    if problems:
        raise ValueError("; ".join(problems))


# The per-env options not in the paper (0 = off), and whether each counts stage-2 decays,
# which a held or continuously decaying guide does not have.
_COUNTS_DECAYS = {"guide_recover_after": False, "guide_return_after": True,
                  "guide_rejoin_gap": True}


def _option_problems(c: CurriculumConfig, name: str) -> list[str]:
    """What every per-env option (_COUNTS_DECAYS) requires: >= 0, and when on, the per-env
    mode and (if it counts decays) the per-advance guide decay."""
    value = getattr(c, name)
    if value < 0:
        return [f"curriculum.{name} must be >= 0 (0 = off), got {value}"]
    problems = []
    if value > 0 and c.mode != "per_env":
        problems.append(f"curriculum.{name} works in the per_env mode only, got mode {c.mode!r}")
    if value > 0 and _COUNTS_DECAYS[name] and (c.hold_guide or c.continuous_decay > 0):
        problems.append(f"curriculum.{name} needs the per-advance guide decay (hold_guide off, "
                        "continuous_decay 0)")
    return problems


def check_levels(levels: dict[str, np.ndarray], cfg: EnvConfig) -> list[str]:
    """Problems with a batch of levels (as stored in a checkpoint) under `cfg`'s curriculum,
    one line each; empty when every env's levels are ones this curriculum can hold.

    For a run that starts at another run's levels (TrainConfig.init.levels) under a changed
    config: an env in a stage this config disables, or beyond its limits, would otherwise
    train under rules that never lead there.
    """
    c = cfg.curriculum
    names = [f.name for f in dataclasses.fields(Levels)]
    missing = [n for n in names if n not in levels]
    if missing:
        return [f"levels lack {', '.join(missing)}"]
    d, f, p, stage = (np.asarray(levels[n]) for n in ("difficulty", "guide", "perturb", "stage"))
    problems = []
    enabled = {int(CurriculumStage.TERRAIN): c.stage1, int(CurriculumStage.GUIDE): c.stage2,
               int(CurriculumStage.PERTURB): c.stage3, int(CurriculumStage.DONE): True}
    unknown = sorted({int(s) for s in stage.ravel()} - set(enabled))
    if unknown:
        problems.append(f"unknown curriculum stages {unknown} (valid: 1..4)")
    off = sorted({int(s) for s in stage.ravel() if enabled.get(int(s)) is False})
    for s in off:
        name = CurriculumStage(s).name.lower()
        problems.append(f"{int(np.sum(stage == s))} envs are in stage {s} ({name}), which "
                        f"this config turns off (curriculum.stage{s}=false)")
    if d.min() < 1 or d.max() > c.max_difficulty:
        problems.append(f"difficulties {int(d.min())}..{int(d.max())} outside "
                        f"1..curriculum.max_difficulty ({c.max_difficulty})")
    # Stage 1 ends at max_difficulty, and without stage 1 every env trains there.
    at_top = stage != int(CurriculumStage.TERRAIN) if c.stage1 else np.ones(d.shape, bool)
    if np.any(at_top & (d != c.max_difficulty)):
        problems.append(f"{int(np.sum(at_top & (d != c.max_difficulty)))} envs "
                        + ("past stage 1" if c.stage1 else "(stage 1 off)")
                        + f" are not at curriculum.max_difficulty ({c.max_difficulty})")
    top = cfg.guide.initial_level if c.stage2 else 0.0
    if f.min() < 0 or f.max() > top + 1e-6:
        problems.append(f"guide levels {float(f.min()):.3g}..{float(f.max()):.3g} outside "
                        f"0..{top:g} (guide.initial_level, 0 without stage 2)")
    if c.mode == "global" and any(len(np.unique(np.asarray(a))) > 1 for a in (d, f, p, stage)):
        problems.append("curriculum.mode=global shares one set of levels, but these differ "
                        "between envs (per-env levels)")
    p_lo = cfg.perturb.initial_magnitude
    p_hi = max(c.perturb_end, p_lo) if c.stage3 else p_lo
    if p.min() < p_lo - 1e-3 or p.max() > p_hi + 1e-3:
        problems.append(f"perturbation magnitudes {float(p.min()):g}..{float(p.max()):g} N "
                        f"outside perturb.initial_magnitude..curriculum.perturb_end "
                        f"({p_lo:g}..{p_hi:g})")
    return problems


def advances_per_stage(cfg: EnvConfig) -> dict[str, int]:
    """How many advances each enabled stage takes from a fresh env's levels to its end:
    {"1": 9, "2": 7, "3": 10} for the defaults (d1 -> d10; f 1 -> 0.0754 -> 0, the last
    decay under the threshold ending the stage; 50 -> 1000 N in 10 steps). A stage that
    does not advance by streaks (disabled, a continuous decay, a held guide) counts 0.

    With a per-env curriculum each env climbs these itself, so the env steps a run needs to
    finish it grow with the number of envs (curriculum_floor_steps)."""
    c = cfg.curriculum
    start = cfg.terrain.initial_difficulty if c.stage1 else c.max_difficulty
    guide = c.stage2 and not c.continuous_decay > 0 and not c.hold_guide
    return {"1": max(c.max_difficulty - start, 0) if c.stage1 else 0,
            "2": len(_ladder(cfg)) if guide else 0,
            "3": c.perturb_steps if c.stage3 else 0}


def expected_episodes_per_advance(success_rate: float, successes: int) -> float:
    """Expected episodes until `successes` consecutive successes, each episode a success
    with probability `success_rate` independently: (1 - s^k) / ((1 - s) s^k), k at s = 1,
    infinite at s = 0 (k = 3: 3 at s = 1, 14 at 0.5, 24.4 at 0.4, 111 at 0.2)."""
    s, k = float(success_rate), int(successes)
    if not 0.0 <= s <= 1.0 or k < 1:
        raise ValueError(f"success_rate must be in [0, 1] and successes >= 1, got {s}, {k}")
    if s == 1.0:
        return float(k)
    if s == 0.0:
        return float("inf")
    return (1.0 - s ** k) / ((1.0 - s) * s ** k)


def curriculum_floor_steps(cfg: EnvConfig, num_envs: int, success_rate: float,
                           episode_steps: float) -> float:
    """Env steps (summed over envs) for every env of a per-env curriculum to reach its end,
    if each episode lasts `episode_steps` control steps and succeeds with `success_rate`
    at every level: a floor that scales with num_envs, since each env earns its own
    streaks. (A success rate that varies by level needs the sum over levels instead.)"""
    advances = sum(advances_per_stage(cfg).values())
    per_env = advances * expected_episodes_per_advance(
        success_rate, cfg.curriculum.successes_to_advance) * episode_steps
    return per_env * num_envs


def _first_stage(c: CurriculumConfig) -> CurriculumStage:
    if c.stage1:
        return CurriculumStage.TERRAIN
    if c.stage2:
        return CurriculumStage.GUIDE
    if c.stage3:
        return CurriculumStage.PERTURB
    return CurriculumStage.DONE


# The curriculum levels the asymmetric critic sees (EnvConfig.critic_levels), in order.
LEVEL_FEATURES = ("guide", "difficulty", "perturb")


def level_features(levels: Levels, cfg: EnvConfig) -> jax.Array:
    """An env's levels as numbers of order one (LEVEL_FEATURES): guide f as it is, the
    difficulty over max_difficulty and the perturbation over perturb_end (N; 1 N if less)."""
    c = cfg.curriculum
    return jnp.stack([
        jnp.asarray(levels.guide, jnp.float32),
        jnp.asarray(levels.difficulty, jnp.float32) / c.max_difficulty,
        jnp.asarray(levels.perturb, jnp.float32) / max(c.perturb_end, 1.0),
    ])


def initial_levels(cfg: EnvConfig) -> Levels:
    """The levels a fresh env starts at (disabled stages start at their end values)."""
    c = cfg.curriculum
    return Levels(
        difficulty=jnp.int32(cfg.terrain.initial_difficulty if c.stage1 else c.max_difficulty),
        guide=jnp.float32(cfg.guide.initial_level if c.stage2 else 0.0),
        perturb=jnp.float32(cfg.perturb.initial_magnitude),
        stage=jnp.int32(_first_stage(c)),
        streak=jnp.int32(0),
    )


def _after_terrain(c: CurriculumConfig) -> int:
    return int(CurriculumStage.GUIDE if c.stage2 else
               (CurriculumStage.PERTURB if c.stage3 else CurriculumStage.DONE))


def _after_guide(c: CurriculumConfig) -> int:
    return int(CurriculumStage.PERTURB if c.stage3 else CurriculumStage.DONE)


def advance(cfg: EnvConfig, levels: Levels) -> Levels:
    """One step up the curriculum from `levels` (the streak is left to the caller)."""
    c = cfg.curriculum
    stage = levels.stage
    # Stage 1: one difficulty level; reaching the top starts the next enabled stage.
    d_next = jnp.minimum(levels.difficulty + 1, c.max_difficulty)
    s_terrain = jnp.where(d_next >= c.max_difficulty, _after_terrain(c), int(CurriculumStage.TERRAIN))
    # Stage 2: decay the guide (per advance unless the decay is continuous).
    # (hold_guide: the guide-held baseline of the first learning result keeps f where it is.)
    f_next = levels.guide * (1.0 if c.continuous_decay > 0 or c.hold_guide else c.guide_decay)
    f_done = f_next < c.guide_threshold
    f_next = jnp.where(f_done, 0.0, f_next)
    s_guide = jnp.where(f_done, _after_guide(c), int(CurriculumStage.GUIDE))
    # Stage 3: linear steps of p.
    p0 = cfg.perturb.initial_magnitude
    p_step = (c.perturb_end - p0) / c.perturb_steps
    p_next = jnp.minimum(levels.perturb + p_step, c.perturb_end)
    s_perturb = jnp.where(p_next >= c.perturb_end - 1e-6 * max(1.0, c.perturb_end),
                          int(CurriculumStage.DONE), int(CurriculumStage.PERTURB))

    is_t = stage == CurriculumStage.TERRAIN
    is_g = stage == CurriculumStage.GUIDE
    is_p = stage == CurriculumStage.PERTURB
    return levels.replace(
        difficulty=jnp.where(is_t, d_next, levels.difficulty).astype(jnp.int32),
        guide=jnp.where(is_g, f_next, levels.guide).astype(jnp.float32),
        perturb=jnp.where(is_p, p_next, levels.perturb).astype(jnp.float32),
        stage=jnp.where(is_t, s_terrain, jnp.where(is_g, s_guide, jnp.where(is_p, s_perturb, stage))
                        ).astype(jnp.int32),
    )


def continuous_decay_episodes(cfg: EnvConfig) -> int | None:
    """Stage-2 episodes per env after which the continuous decay takes f from the guide's
    initial level under guide_threshold, ending stage 2 (None: no continuous decay).

    The count does not depend on the batch, but the env steps it costs do: each env sees
    num_envs times fewer episodes per env step than one env would, while the policy learns
    from all of them. The paper found x0.995 "a similar rate" to its success-based decay:
    598 episodes from f 1 to 0.05 (it does not say how many envs it ran). With 256 envs our
    success-based decay took 27-38 episodes per env on flat (benchmarks/stage2_episodes.py,
    RESULTS.md 2026-12-24).
    """
    c = cfg.curriculum
    if c.continuous_decay <= 0 or c.hold_guide or not c.stage2:
        return None
    f0 = cfg.guide.initial_level
    if f0 < c.guide_threshold:  # f starts under the threshold: the first episode ends it
        return 1
    # f0 r^n < threshold first at n = floor(log(threshold / f0) / log(r)) + 1
    return math.floor(math.log(c.guide_threshold / f0) / math.log(c.continuous_decay)) + 1


def _continuous(cfg: EnvConfig, levels: Levels, episodes: jax.Array | float = 1.0) -> Levels:
    """The per-episode decay of the continuous-decay ablation (stage 2 only).

    `episodes`: how many episodes' worth of decay to apply (fractional in the global mode).
    """
    c = cfg.curriculum
    if c.continuous_decay <= 0 or c.hold_guide:
        return levels
    in_guide = levels.stage == CurriculumStage.GUIDE
    f = levels.guide * c.continuous_decay ** episodes
    done = in_guide & (f < c.guide_threshold)
    return levels.replace(
        guide=jnp.where(in_guide, jnp.where(done, 0.0, f), levels.guide).astype(jnp.float32),
        stage=jnp.where(done, _after_guide(c), levels.stage).astype(jnp.int32),
    )


def _recover(cfg: EnvConfig, levels: Levels, old_streak: jax.Array, success: jax.Array
             ) -> Levels:
    """guide_recover_after = n: a stage-2 failure extends the (negative) failure count of the
    streak before the episode; the n-th in a row undoes one decay and clears the count."""
    c = cfg.curriculum
    failed_in_guide = (levels.stage == CurriculumStage.GUIDE) & ~success
    failures = jnp.where(failed_in_guide, jnp.minimum(old_streak, 0) - 1, levels.streak)
    back = failures <= -c.guide_recover_after
    f = jnp.minimum(levels.guide / c.guide_decay, cfg.guide.initial_level)
    return levels.replace(guide=jnp.where(back, f, levels.guide).astype(jnp.float32),
                          streak=jnp.where(back, 0, failures).astype(jnp.int32))


def last_guide_level(cfg: EnvConfig) -> float:
    """The smallest f stage 2 reaches before 0: initial_level times guide_decay as often as
    stays >= guide_threshold, multiplied in float32 as `advance` does (0.65^6 = 0.0754 for
    the defaults)."""
    return float(_ladder(cfg)[-1])


def _ladder(cfg: EnvConfig) -> list[np.float32]:
    """The guide levels stage 2 holds, from guide.initial_level down to last_guide_level."""
    c = cfg.curriculum
    levels = [np.float32(cfg.guide.initial_level)]
    while levels[-1] > 0:
        f = np.float32(levels[-1] * np.float32(c.guide_decay))
        if f < c.guide_threshold:
            break
        levels.append(f)
    return levels


def _return(cfg: EnvConfig, levels: Levels, old_streak: jax.Array, success: jax.Array
            ) -> Levels:
    """guide_return_after = n: a failure in stage 3 or after it extends the (negative)
    failure count; the n-th in a row puts the env back in stage 2 at the last guide level."""
    c = cfg.curriculum
    unguided = (levels.stage == CurriculumStage.PERTURB) | (levels.stage == CurriculumStage.DONE)
    failures = jnp.where(unguided & ~success, jnp.minimum(old_streak, 0) - 1, levels.streak)
    back = failures <= -c.guide_return_after
    return levels.replace(
        guide=jnp.where(back, last_guide_level(cfg), levels.guide).astype(jnp.float32),
        stage=jnp.where(back, int(CurriculumStage.GUIDE), levels.stage).astype(jnp.int32),
        streak=jnp.where(back, 0, failures).astype(jnp.int32))


def guide_rung(cfg: EnvConfig, guide: jax.Array) -> jax.Array:
    """How many stage-2 decays below guide.initial_level each f is (0 at the initial level),
    rounded to the nearest whole decay; int32. Meaningful for f > 0 (stage 2)."""
    c = cfg.curriculum
    ratio = jnp.maximum(jnp.asarray(guide, jnp.float32), 1e-12) / cfg.guide.initial_level
    return jnp.round(jnp.log(ratio) / np.log(c.guide_decay)).astype(jnp.int32)


def guide_at_rung(cfg: EnvConfig, rung: jax.Array) -> jax.Array:
    """guide.initial_level after `rung` decays (clipped to the ladder), multiplied in float32
    one decay at a time as `advance` does, so that it is exactly a level stage 2 can hold."""
    ladder = jnp.asarray(np.array(_ladder(cfg), np.float32))
    return ladder[jnp.clip(rung, 0, ladder.shape[0] - 1)]


def median_guide_rung(cfg: EnvConfig, guide: jax.Array, stage: jax.Array) -> jax.Array:
    """The median rung (guide_rung) of the stage-2 envs of a batch (`guide`, `stage`: (N,)),
    rounded down (to the stronger guide) when it falls between two; -1 when no env is in
    stage 2."""
    in_guide = stage == CurriculumStage.GUIDE
    r = jnp.where(in_guide, guide_rung(cfg, guide).astype(jnp.float32), jnp.nan)
    med = jnp.floor(jnp.nanmedian(r))
    return jnp.where(jnp.any(in_guide), med, -1.0).astype(jnp.int32)


def rejoin(cfg: EnvConfig, levels: Levels, ended: jax.Array, median_rung: jax.Array
           ) -> Levels:
    """guide_rejoin_gap = n on a batch: each env whose episode ended (`ended`, (N,) bool) in
    stage 2 more than n decays above `median_rung` (median_guide_rung of the whole batch,
    after this step's updates) takes the median's guide level, its streak cleared.

    Only envs whose episode ended move, so no env's f changes within an episode.
    """
    c = cfg.curriculum
    behind = (ended & (levels.stage == CurriculumStage.GUIDE) & (median_rung >= 0)
              & (guide_rung(cfg, levels.guide) < median_rung - c.guide_rejoin_gap))
    f = guide_at_rung(cfg, jnp.broadcast_to(median_rung, levels.guide.shape))
    return levels.replace(guide=jnp.where(behind, f, levels.guide).astype(jnp.float32),
                          streak=jnp.where(behind, 0, levels.streak).astype(jnp.int32))


def update(cfg: EnvConfig, levels: Levels, success: jax.Array) -> Levels:
    """The rule applied at the end of one env's episode (per-env mode)."""
    c = cfg.curriculum
    streak = jnp.where(success, jnp.maximum(levels.streak, 0) + 1, 0)
    met = streak >= c.successes_to_advance
    advanced = advance(cfg, levels)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(met, a, b), advanced, levels)
    new = new.replace(streak=jnp.where(met, 0, streak).astype(jnp.int32))
    if c.guide_recover_after > 0 and not c.hold_guide and c.continuous_decay <= 0:
        new = _recover(cfg, new, levels.streak, success)
    if c.guide_return_after > 0:
        new = _return(cfg, new, levels.streak, success)
    return _continuous(cfg, new)


def update_global(cfg: EnvConfig, levels: Levels, ended: jax.Array, success: jax.Array
                  ) -> Levels:
    """Global mode on a batch: streaks are per env, the levels one for all.

    `levels` is batched (every env holds the same d, f, p, stage); `ended`, `success`: (N,)
    bool for envs whose episode ended now. When a `global_fraction` of the batch has met the
    streak, everyone advances together and all streaks restart.
    """
    c = cfg.curriculum
    streak = jnp.where(ended, jnp.where(success, levels.streak + 1, 0), levels.streak)
    met = jnp.mean((streak >= c.successes_to_advance).astype(jnp.float32)) >= c.global_fraction
    shared = jax.tree_util.tree_map(lambda x: x[0], levels)
    advanced = advance(cfg, shared)
    new_shared = jax.tree_util.tree_map(lambda a, b: jnp.where(met, a, b), advanced, shared)
    n = streak.shape[0]
    # Continuous decay: each env decays f once per its own episode on average, so the shared
    # f decays by the fraction of the batch whose episode ended now.
    new_shared = _continuous(cfg, new_shared, jnp.sum(ended) / n)
    out = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), new_shared)
    return out.replace(streak=jnp.where(met, 0, streak).astype(jnp.int32))
