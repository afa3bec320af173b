"""The curriculum update rule as a table of cases, the global mode, presets and validation."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped import curriculum, presets
from mjx_biped.config import CurriculumStage as S
from mjx_biped.config import EnvConfig

CFG = EnvConfig()
T, G, P, D = int(S.TERRAIN), int(S.GUIDE), int(S.PERTURB), int(S.DONE)


def lv(d=1, f=1.0, p=50.0, stage=T, streak=0) -> curriculum.Levels:
    return curriculum.Levels(difficulty=jnp.int32(d), guide=jnp.float32(f),
                             perturb=jnp.float32(p), stage=jnp.int32(stage),
                             streak=jnp.int32(streak))


def with_curriculum(cfg: EnvConfig, **changes) -> EnvConfig:
    """`cfg` with these CurriculumConfig fields changed."""
    return dataclasses.replace(cfg, curriculum=dataclasses.replace(cfg.curriculum, **changes))


def as_tuple(x: curriculum.Levels) -> tuple:
    return (int(x.difficulty), round(float(x.guide), 6), round(float(x.perturb), 3),
            int(x.stage), int(x.streak))


update = jax.jit(lambda levels, success: curriculum.update(CFG, levels, success))

# (levels before, success, levels after) as (d, f, p, stage, streak)
CASES = [
    ((1, 1.0, 50.0, T, 0), True, (1, 1.0, 50.0, T, 1)),  # streak grows
    ((1, 1.0, 50.0, T, 1), True, (1, 1.0, 50.0, T, 2)),
    ((1, 1.0, 50.0, T, 2), True, (2, 1.0, 50.0, T, 0)),  # third success: d up, streak reset
    ((1, 1.0, 50.0, T, 2), False, (1, 1.0, 50.0, T, 0)),  # a failure resets the streak
    ((9, 1.0, 50.0, T, 2), True, (10, 1.0, 50.0, G, 0)),  # d10 reached: stage 2 begins
    ((10, 1.0, 50.0, G, 2), True, (10, 0.65, 50.0, G, 0)),  # guide x0.65
    ((10, 0.65, 50.0, G, 2), True, (10, 0.4225, 50.0, G, 0)),
    ((10, 0.06, 50.0, G, 2), True, (10, 0.0, 50.0, P, 0)),  # 0.039 < 0.05: zero, stage 3
    ((10, 0.0, 50.0, P, 2), True, (10, 0.0, 145.0, P, 0)),  # p up by (1000 - 50) / 10
    ((10, 0.0, 905.0, P, 2), True, (10, 0.0, 1000.0, D, 0)),  # last step: done
    ((10, 0.0, 1000.0, D, 2), True, (10, 0.0, 1000.0, D, 0)),  # done stays done
    ((10, 0.0, 1000.0, D, 0), False, (10, 0.0, 1000.0, D, 0)),
]


@pytest.mark.parametrize("before,success,after", CASES)
def test_update_table(before, success, after):
    got = as_tuple(update(lv(*before), jnp.bool_(success)))
    assert got == pytest.approx(after, abs=1e-4)


def test_scripted_success_climbs_all_stages_in_order():
    levels, stages = lv(), []
    for _ in range(200):
        levels = update(levels, jnp.bool_(True))
        stages.append(int(levels.stage))
    # Stages appear in order 1 -> 2 -> 3 -> done, never going back.
    assert stages == sorted(stages)
    assert set(stages) == {T, G, P, D}
    # 9 d-advances + 7 guide decays (0.65^7 = 0.049 < 0.05) + 10 p steps, 3 successes each.
    assert stages.index(G) == 9 * 3 - 1
    assert stages.index(P) == (9 + 7) * 3 - 1
    assert stages.index(D) == (9 + 7 + 10) * 3 - 1
    assert as_tuple(levels)[:4] == (10, 0.0, 1000.0, D)


def test_advances_per_stage_match_the_rule_and_the_floor_scales_with_envs():
    """The count of advances is the one the scripted climb above takes (9 + 7 + 10), and
    the floor of env steps is advances x expected episodes per streak x length x envs."""
    assert curriculum.advances_per_stage(CFG) == {"1": 9, "2": 7, "3": 10}
    assert curriculum.advances_per_stage(presets.apply("stages-1-2", CFG)) == {
        "1": 9, "2": 7, "3": 0}
    assert curriculum.advances_per_stage(presets.apply("continuous-decay", CFG))["2"] == 0
    assert curriculum.advances_per_stage(with_curriculum(CFG, perturb_steps=5))["3"] == 5
    e = curriculum.expected_episodes_per_advance
    assert e(1.0, 3) == 3.0 and e(0.5, 1) == pytest.approx(2.0)
    assert e(0.5, 3) == pytest.approx(14.0) and e(0.4, 3) == pytest.approx(24.375)
    assert e(0.0, 3) == float("inf")
    with pytest.raises(ValueError, match="success_rate must be in"):
        e(1.5, 3)
    # a streak of 3 by simulation agrees with the closed form (s = 0.4)
    rng = np.random.default_rng(0)
    runs = []
    for _ in range(4000):
        n = streak = 0
        while streak < 3:
            n += 1
            streak = streak + 1 if rng.random() < 0.4 else 0
        runs.append(n)
    assert np.mean(runs) == pytest.approx(24.375, rel=0.05)
    floor = curriculum.curriculum_floor_steps(CFG, 256, 1.0, 600)
    assert floor == 26 * 3 * 600 * 256
    assert curriculum.curriculum_floor_steps(CFG, 1024, 1.0, 600) == 4 * floor


RECOVER = with_curriculum(CFG, guide_recover_after=3)
update_recover = jax.jit(lambda levels, success: curriculum.update(RECOVER, levels, success))
# guide_recover_after=3 (off by default): failures in stage 2 count down; the third undoes a decay
RECOVER_CASES = [
    ((10, 0.4225, 50.0, G, 0), False, (10, 0.4225, 50.0, G, -1)),
    ((10, 0.4225, 50.0, G, 2), False, (10, 0.4225, 50.0, G, -1)),  # a success streak ends
    ((10, 0.4225, 50.0, G, -1), False, (10, 0.4225, 50.0, G, -2)),
    ((10, 0.4225, 50.0, G, -2), False, (10, 0.65, 50.0, G, 0)),  # third failure: f / 0.65
    ((10, 0.65, 50.0, G, -2), False, (10, 1.0, 50.0, G, 0)),
    ((10, 1.0, 50.0, G, -2), False, (10, 1.0, 50.0, G, 0)),  # never above the initial level
    ((10, 0.4225, 50.0, G, -2), True, (10, 0.4225, 50.0, G, 1)),  # a success starts a streak
    ((10, 0.4225, 50.0, G, 2), True, (10, 0.274625, 50.0, G, 0)),  # advances as before
    ((5, 1.0, 50.0, T, -0), False, (5, 1.0, 50.0, T, 0)),  # stage 1: failures not counted
    ((5, 1.0, 50.0, T, 2), False, (5, 1.0, 50.0, T, 0)),
    ((10, 0.0, 145.0, P, 1), False, (10, 0.0, 145.0, P, 0)),  # stage 3 neither
]


@pytest.mark.parametrize("before,success,after", RECOVER_CASES)
def test_guide_recovery_table(before, success, after):
    got = as_tuple(update_recover(lv(*before), jnp.bool_(success)))
    assert got == pytest.approx(after, abs=1e-4)


def test_guide_recovery_off_is_the_paper_rule():
    """With the default (0) failures never move f: the table above without recovery."""
    for before, success, _ in RECOVER_CASES:
        base = as_tuple(update(lv(*before), jnp.bool_(success)))
        if not success:
            assert base[1] == pytest.approx(before[1]) and base[4] == 0


RETURN = with_curriculum(CFG, guide_return_after=3)
update_return = jax.jit(lambda levels, success: curriculum.update(RETURN, levels, success))
F_LAST = 0.075419  # 0.65^6, the last guide level above 0.05
# guide_return_after=3 (off by default): failures in stage 3 or done count down; the third
# returns to stage 2 at the last guide level, p kept
RETURN_CASES = [
    ((10, 0.0, 145.0, P, 0), False, (10, 0.0, 145.0, P, -1)),
    ((10, 0.0, 145.0, P, 2), False, (10, 0.0, 145.0, P, -1)),  # a success streak ends
    ((10, 0.0, 145.0, P, -1), False, (10, 0.0, 145.0, P, -2)),
    ((10, 0.0, 145.0, P, -2), False, (10, F_LAST, 145.0, G, 0)),  # third failure: back
    ((10, 0.0, 1000.0, D, -2), False, (10, F_LAST, 1000.0, G, 0)),  # after stage 3 too
    ((10, 0.0, 145.0, P, -2), True, (10, 0.0, 145.0, P, 1)),  # a success starts a streak
    ((10, 0.0, 145.0, P, 2), True, (10, 0.0, 240.0, P, 0)),  # advances as before
    ((10, F_LAST, 145.0, G, 2), True, (10, 0.0, 145.0, P, 0)),  # stage 3 resumes at its p
    ((10, F_LAST, 145.0, G, 0), False, (10, F_LAST, 145.0, G, 0)),  # stage 2: not counted
    ((5, 1.0, 50.0, T, 0), False, (5, 1.0, 50.0, T, 0)),  # stage 1 neither
]


@pytest.mark.parametrize("before,success,after", RETURN_CASES)
def test_guide_return_table(before, success, after):
    got = as_tuple(update_return(lv(*before), jnp.bool_(success)))
    assert got == pytest.approx(after, abs=1e-4)


def test_last_guide_level_is_the_last_decay_before_zero():
    """last_guide_level is the f that `advance` leaves before its next decay makes it 0."""
    f = curriculum.last_guide_level(CFG)
    assert f == pytest.approx(0.65 ** 6, rel=1e-6)
    out = curriculum.advance(CFG, lv(10, f, 50.0, G))
    assert (float(out.guide), int(out.stage)) == (0.0, P)
    out = curriculum.advance(CFG, lv(10, f / 0.65, 50.0, G))
    assert float(out.guide) == pytest.approx(f) and int(out.stage) == G


def test_recovery_and_return_together_climb_back_from_stage_3():
    """Both options at 3: stage-3 failures return to f_last, further stage-2 failures then
    undo decays one at a time."""
    both = with_curriculum(RETURN, guide_recover_after=3)
    levels = lv(10, 0.0, 145.0, P, 0)
    fs = []
    for _ in range(9):
        levels = curriculum.update(both, levels, jnp.bool_(False))
        fs.append((round(float(levels.guide), 4), int(levels.stage)))
    assert fs[2] == (round(F_LAST, 4), G)
    assert fs[5] == (round(F_LAST / 0.65, 4), G) and fs[8] == (round(F_LAST / 0.65 ** 2, 4), G)
    assert float(levels.perturb) == 145.0


REJOIN = with_curriculum(CFG, guide_rejoin_gap=2)


def _ladder_by_advance(n: int) -> float:
    """f after n stage-2 advances from the initial level, as `advance` computes it."""
    levels = lv(10, 1.0, 50.0, G)
    for _ in range(n):
        levels = curriculum.advance(CFG, levels)
    return float(levels.guide)


def test_rejoin_moves_ended_stage2_envs_far_above_the_median_to_it():
    """guide_rejoin_gap=2: the stage-2 rungs are 0, 4, 4, 5, 5, 1, 2 (median 4); env 0
    (rung 0, ended) is more than two decays above it and takes rung 4's f exactly as four
    advances make it, its streak cleared. Env 6 (rung 1) did not end and env 7 (rung 2)
    is not more than two above: both stay, as do the stage-1 and stage-3 envs."""
    rungs = [0, 4, 4, 5, 5, None, 1, 2, None]
    stage = [G, G, G, G, G, T, G, G, P]
    guide = [0.0 if s == P else (1.0 if r is None else _ladder_by_advance(r))
             for r, s in zip(rungs, stage)]
    batch = curriculum.Levels(difficulty=jnp.full(9, 10, jnp.int32),
                              guide=jnp.asarray(guide, jnp.float32),
                              perturb=jnp.full(9, 50.0, jnp.float32),
                              stage=jnp.asarray(stage, jnp.int32),
                              streak=jnp.asarray([2, 1, 0, 0, 0, 2, 1, 1, 0], jnp.int32))
    ended = jnp.asarray([True, True, True, True, True, True, False, True, True])
    median = curriculum.median_guide_rung(REJOIN, batch.guide, batch.stage)
    assert int(median) == 4
    assert np.asarray(curriculum.guide_rung(REJOIN, batch.guide))[:5].tolist() == [0, 4, 4, 5, 5]
    out = jax.jit(lambda b, e, m: curriculum.rejoin(REJOIN, b, e, m))(batch, ended, median)
    want = list(guide)
    want[0] = _ladder_by_advance(4)
    assert np.asarray(out.guide).tolist() == np.asarray(want, np.float32).tolist()
    assert np.asarray(out.streak).tolist() == [0, 1, 0, 0, 0, 2, 1, 1, 0]
    assert np.array_equal(out.stage, batch.stage) and np.all(np.asarray(out.difficulty) == 10)


def test_median_guide_rung_rounds_to_the_stronger_guide_and_ignores_other_stages():
    f4, f5 = _ladder_by_advance(4), _ladder_by_advance(5)
    med = lambda g, s: int(curriculum.median_guide_rung(  # noqa: E731
        REJOIN, jnp.asarray(g, jnp.float32), jnp.asarray(s, jnp.int32)))
    assert med([f4, f5], [G, G]) == 4  # between 4 and 5: the higher f
    assert med([f4, f5, 0.0, 0.0, 0.0], [G, G, P, P, D]) == 4  # f = 0 envs not counted
    assert med([1.0, 0.0], [T, P]) == -1  # no env in stage 2
    out = curriculum.rejoin(REJOIN, curriculum.Levels(
        difficulty=jnp.int32([10]), guide=jnp.float32([1.0]), perturb=jnp.float32([50.0]),
        stage=jnp.int32([T]), streak=jnp.int32([0])), jnp.bool_([True]), jnp.int32(-1))
    assert float(out.guide[0]) == 1.0
    # the ladder ends at the last guide level; rungs past it clip there
    assert float(curriculum.guide_at_rung(REJOIN, jnp.int32(20))) == curriculum.last_guide_level(CFG)


def test_continuous_decay_ignores_outcome():
    cfg = presets.apply("continuous-decay", CFG)
    out = curriculum.update(cfg, lv(10, 1.0, 50.0, G, 0), jnp.bool_(False))
    assert float(out.guide) == pytest.approx(0.995)
    # success streaks do not decay it further
    out = curriculum.update(cfg, lv(10, 1.0, 50.0, G, 2), jnp.bool_(True))
    assert float(out.guide) == pytest.approx(0.995)
    # stage 1 is untouched by the decay
    out = curriculum.update(cfg, lv(3, 1.0, 50.0, T, 0), jnp.bool_(False))
    assert float(out.guide) == 1.0
    # 0.995^n falls under 0.05 after 598 episodes: then zero and the stage ends
    levels = lv(10, 1.0, 50.0, G, 0)
    step = jax.jit(lambda x: curriculum.update(cfg, x, jnp.bool_(False)))
    for _ in range(597):
        levels = step(levels)
    assert int(levels.stage) == G and float(levels.guide) > 0.05
    levels = step(levels)
    assert float(levels.guide) == 0.0 and int(levels.stage) == D  # stage 3 off in this preset


def test_guide_held_preset_keeps_full_guide():
    """guide-held: the terrain curriculum climbs, the guide never decays, stage 2 never ends."""
    cfg = presets.apply("guide-held", CFG)
    assert cfg.curriculum.hold_guide and not cfg.curriculum.stage3
    levels = lv()
    step = jax.jit(lambda x: curriculum.update(cfg, x, jnp.bool_(True)))
    for _ in range(100):
        levels = step(levels)
    assert as_tuple(levels)[:4] == (10, 1.0, 50.0, G)
    # and the held guide survives the continuous-decay rule too
    both = with_curriculum(cfg, continuous_decay=0.9)
    assert float(curriculum.update(both, lv(10, 1.0, 50.0, G, 0), jnp.bool_(False)).guide) == 1.0


def test_global_mode_fraction():
    cfg = with_curriculum(CFG, mode="global", global_fraction=0.5)
    n = 4
    batch = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,)), lv(2, 1.0, 50.0, T, 0))
    batch = batch.replace(streak=jnp.array([2, 2, 0, 0], jnp.int32))
    ended = jnp.array([True, False, False, False])
    success = jnp.array([True, False, False, False])
    out = curriculum.update_global(cfg, batch, ended, success)
    # one env of four met the streak: 25% < 50%, no advance; its streak is kept at 3
    assert np.all(np.asarray(out.difficulty) == 2)
    assert np.asarray(out.streak).tolist() == [3, 2, 0, 0]
    ended = jnp.array([False, True, False, False])
    out = curriculum.update_global(cfg, out, ended, ended)
    # now two of four (50%) met it: everyone advances together, streaks restart
    assert np.all(np.asarray(out.difficulty) == 3)
    assert np.all(np.asarray(out.streak) == 0)


def test_initial_levels_follow_presets():
    assert as_tuple(curriculum.initial_levels(CFG)) == (1, 1.0, 50.0, T, 0)
    assert as_tuple(curriculum.initial_levels(presets.apply("no-stage-1", CFG))) == (
        10, 1.0, 50.0, G, 0)
    assert as_tuple(curriculum.initial_levels(presets.apply("no-stage-2", CFG))) == (
        1, 0.0, 50.0, T, 0)
    assert as_tuple(curriculum.initial_levels(presets.apply("no-curriculum", CFG))) == (
        10, 0.0, 50.0, D, 0)
    assert as_tuple(curriculum.initial_levels(presets.apply("perturb-large", CFG))) == (
        1, 1.0, 1000.0, T, 0)
    # no stage 2: reaching d10 goes straight to done when stage 3 is off too
    out = curriculum.update(presets.apply("no-stage-2", CFG), lv(9, 0.0, 50.0, T, 2),
                            jnp.bool_(True))
    assert as_tuple(out) == (10, 0.0, 50.0, D, 0)


def test_each_preset_produces_its_config():
    c = {name: presets.apply(name, CFG) for name in presets.ABLATIONS}
    assert c["full"] == CFG
    assert not c["stages-1-2"].curriculum.stage3 and c["stages-1-2"].curriculum.stage2
    assert not c["no-stage-1"].curriculum.stage1 and c["no-stage-1"].curriculum.stage2
    assert c["no-stage-2"].curriculum.stage1 and not c["no-stage-2"].curriculum.stage2
    assert not c["no-curriculum"].curriculum.stage1 and not c["no-curriculum"].curriculum.stage2
    assert c["continuous-decay"].curriculum.continuous_decay == 0.995
    assert not c["guide-base-only"].guide.on_joints and c["guide-base-only"].guide.on_base
    assert not c["no-link"].gait.link
    assert c["perturb-large"].perturb.initial_magnitude == 1000.0
    for name in presets.ABLATIONS:
        curriculum.validate(c[name])  # every preset is a consistent config


def test_unknown_preset_and_inconsistent_configs_raise():
    with pytest.raises(ValueError, match="valid: full, stages-1-2"):
        presets.apply("stage-4", CFG)
    bad = [
        ("mode", "sometimes", "curriculum.mode must be one of per_env, global"),
        ("guide_threshold", 1.5, "guide_threshold must be in"),
        ("guide_decay", 1.2, "guide_decay must be in"),
        ("perturb_end", -5.0, "magnitudes must be >= 0"),
        ("successes_to_advance", 0, "successes_to_advance must be >= 1"),
        ("max_difficulty", 13, "max_difficulty must be in 1..12"),
        ("guide_recover_after", -1, "guide_recover_after must be >= 0"),
        ("guide_return_after", -1, "guide_return_after must be >= 0"),
    ]
    for field, value, message in bad:
        cfg = with_curriculum(CFG, **{field: value})
        with pytest.raises(ValueError, match=message):
            curriculum.validate(cfg)
    cfg = dataclasses.replace(CFG, perturb=dataclasses.replace(CFG.perturb, initial_magnitude=-1.0))
    with pytest.raises(ValueError, match="magnitudes must be >= 0"):
        curriculum.validate(cfg)
    with pytest.raises(ValueError, match="per_env mode only"):
        curriculum.validate(with_curriculum(RECOVER, mode="global"))
    for changes, message in [
        (dict(mode="global"), "guide_return_after works in the per_env mode only"),
        (dict(stage2=False), "needs curriculum.stage2 and stage3"),
        (dict(stage3=False), "needs curriculum.stage2 and stage3"),
        (dict(hold_guide=True), "needs the per-advance guide decay"),
        (dict(continuous_decay=0.995), "needs the per-advance guide decay"),
    ]:
        cfg = with_curriculum(RETURN, **changes)
        with pytest.raises(ValueError, match=message):
            curriculum.validate(cfg)
    cfg = dataclasses.replace(RETURN, guide=dataclasses.replace(RETURN.guide, initial_level=0.01))
    with pytest.raises(ValueError, match="no guide level to return to"):
        curriculum.validate(cfg)
    curriculum.validate(RETURN)
    for changes, message in [
        (dict(guide_rejoin_gap=-1), "guide_rejoin_gap must be >= 0"),
        (dict(mode="global"), "guide_rejoin_gap works in the per_env mode only"),
        (dict(stage2=False), "guide_rejoin_gap needs curriculum.stage2"),
        (dict(continuous_decay=0.995), "guide_rejoin_gap needs the per-advance guide decay"),
    ]:
        with pytest.raises(ValueError, match=message):
            curriculum.validate(with_curriculum(REJOIN, **changes))
    curriculum.validate(REJOIN)


def test_levels_logged_per_stage_and_stage_marks():
    from mjx_biped import training

    levels = {"difficulty": np.array([10, 10, 4, 2]), "guide": np.array([0.65, 1.0, 1.0, 1.0]),
              "perturb": np.full(4, 50.0), "stage": np.array([G, G, T, T]),
              "streak": np.zeros(4, np.int32)}
    row = training.report_row(100, {}, levels, None, sps=1.0, wall=1.0)
    assert row["levels/difficulty"] == pytest.approx(6.5)
    assert row["levels/difficulty_std"] == pytest.approx(np.std([10, 10, 4, 2]))
    # the extremes and the median show envs stranded away from the mean
    assert row["levels/guide_min"] == pytest.approx(0.65)
    assert row["levels/guide_median"] == pytest.approx(1.0)
    assert row["levels/guide_max"] == pytest.approx(1.0)
    assert row["levels/difficulty_median"] == pytest.approx(7.0)
    assert row["levels/difficulty_min"] == 2 and row["levels/difficulty_max"] == 10
    assert row["levels/stage_terrain"] == 0.5 and row["levels/stage_guide"] == 0.5
    assert row["levels/stage_perturb"] == 0.0 and row["levels/stage_done"] == 0.0
    rows = [
        {"step": 0, "levels/stage_terrain": 1.0, "levels/stage_guide": 0.0},
        {"step": 10, "levels/stage_terrain": 0.5, "levels/stage_guide": 0.5},
        {"step": 20, "levels/stage_terrain": 0.25, "levels/stage_guide": 0.5},
        {"step": 30, "levels/stage_terrain": 0.0, "levels/stage_guide": 0.4},
    ]
    # stage 1 is done once fewer than half remain in it; stage 2 once fewer than half in 1 or 2
    assert training.stage_marks(rows) == {"stage 1 done": 20, "stage 2 done": 30}
    assert training.stage_marks(rows[:2]) == {}
    # a preset without stages 1 and 2 (no-curriculum) starts past them: no mark at all
    done = [{"step": s, "levels/stage_terrain": 0.0, "levels/stage_guide": 0.0} for s in (10, 20)]
    assert training.stage_marks(done) == {}
    # without stage 1 (no-stage-1) only stage 2 ends during the run
    no_s1 = [{"step": 10, "levels/stage_terrain": 0.0, "levels/stage_guide": 1.0},
             {"step": 20, "levels/stage_terrain": 0.0, "levels/stage_guide": 0.2}]
    assert training.stage_marks(no_s1) == {"stage 2 done": 20}


def test_env_rollout_with_always_successful_episodes_climbs_every_stage():
    """Through the training wrapper: each step teleports every base past its path end, so
    every episode succeeds; the respawned envs climb stage 1 -> 2 -> 3 -> done in order."""
    from mjx_biped import config as config_lib
    from mjx_biped import make_env, wrappers

    cfg = config_lib.with_overrides(EnvConfig(), [
        "depth.enabled=false", "curriculum.max_difficulty=2", "curriculum.perturb_steps=2"])
    env = make_env("flat", cfg, n_levels=2, n_variants=1)
    benv = wrappers.wrap_for_training(env)
    ends = env.tables.path[:, :, -1]  # (L, V, 2) the last point of each tile's path

    def body(state, _):
        info = state.info["env"]
        xy = ends[info.row, info.variant] + 0.05
        qpos = state.pipeline_state.qpos.at[:, :2].set(xy)
        state = state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos))
        state = benv.step(state, jnp.zeros((2, env.action_size)))
        lv = state.info["env"].levels
        return state, (lv.stage, lv.difficulty, lv.guide, lv.perturb, state.metrics["success"])

    state = jax.jit(benv.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    _, (stage, d, f, p, success) = jax.jit(
        lambda s: jax.lax.scan(body, s, None, length=36))(state)
    stage, d, f, p = (np.asarray(x)[:, 0] for x in (stage, d, f, p))
    assert np.all(np.asarray(success) == 1.0)
    assert np.all(np.diff(stage) >= 0)  # never back
    # 1 terrain advance, 7 guide decays (0.65^7 < 0.05), 2 perturbation steps; 3 episodes each
    assert list(np.flatnonzero(np.diff(stage)) + 1) == [2, 23, 29]
    assert stage[-1] == D and d[-1] == 2 and f[-1] == 0.0 and p[-1] == pytest.approx(1000.0)
    assert p[24] == pytest.approx(50.0) and p[27] == pytest.approx(525.0)


def test_restored_levels_start_every_env_where_it_was():
    """What --resume does: the wrapper resets each env at its checkpointed levels."""
    from mjx_biped import config as config_lib
    from mjx_biped import make_env, wrappers

    cfg = config_lib.with_overrides(EnvConfig(), ["depth.enabled=false"])
    env = make_env("gaps", cfg, n_levels=3, n_variants=1)
    saved = curriculum.Levels(difficulty=np.array([3, 1], np.int32),
                              guide=np.array([0.3, 1.0], np.float32),
                              perturb=np.array([50.0, 145.0], np.float32),
                              stage=np.array([G, P], np.int32), streak=np.array([2, 0], np.int32))
    benv = wrappers.wrap_for_training(env, initial_levels=saved)
    state = jax.jit(benv.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    lv = state.info["env"].levels
    assert np.asarray(lv.difficulty).tolist() == [3, 1]
    assert np.allclose(lv.guide, [0.3, 1.0]) and np.allclose(lv.perturb, [50.0, 145.0])
    assert np.asarray(lv.stage).tolist() == [G, P] and np.asarray(lv.streak).tolist() == [2, 0]
    # each env is on a tile of its own difficulty
    assert np.asarray(state.info["env"].row).tolist() == [2, 0]
    with pytest.raises(ValueError, match="levels are for 2 envs, the batch has 3"):
        benv.reset(jax.random.split(jax.random.PRNGKey(0), 3))


def test_global_mode_through_the_wrapper_moves_every_env_together():
    """Global mode: only env 0 succeeds; with global_fraction 0.5 its streak (half of the
    batch) advances both envs, including env 1 that never reached its path end."""
    from mjx_biped import config as config_lib
    from mjx_biped import make_env, wrappers

    cfg = config_lib.with_overrides(EnvConfig(), [
        "depth.enabled=false", "curriculum.mode=global", "curriculum.global_fraction=0.5"])
    env = make_env("flat", cfg, n_levels=3, n_variants=1)
    benv = wrappers.wrap_for_training(env)
    ends = env.tables.path[:, :, -1]

    def body(state, _):
        info = state.info["env"]
        xy = ends[info.row, info.variant] + 0.05
        qpos = state.pipeline_state.qpos
        qpos = qpos.at[0, :2].set(xy[0])  # only env 0 is put past its path end
        state = state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos))
        state = benv.step(state, jnp.zeros((2, env.action_size)))
        return state, state.info["env"].levels.difficulty

    state = jax.jit(benv.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    _, d = jax.jit(lambda s: jax.lax.scan(body, s, None, length=4))(state)
    d = np.asarray(d)
    assert d[:2].tolist() == [[1, 1], [1, 1]]  # two successes of env 0: not yet
    assert d[2].tolist() == [2, 2]  # the third: both advance together


def test_rejoin_through_the_wrapper_uses_the_batch_median():
    """guide_rejoin_gap=2 on three flat envs restored in stage 2 at f 1, 0.65^5, 0.65^5:
    env 0 reaches its path end (a success: streak 1 under the paper's rule alone) and
    respawns at the batch's median level 0.65^5, its streak cleared; the others, mid
    episode, keep theirs."""
    from mjx_biped import config as config_lib
    from mjx_biped import make_env, wrappers

    cfg = config_lib.with_overrides(EnvConfig(), ["depth.enabled=false",
                                                  "curriculum.guide_rejoin_gap=2"])
    env = make_env("flat", cfg, n_levels=3, n_variants=1)
    f5 = _ladder_by_advance(5)
    saved = curriculum.Levels(difficulty=np.full(3, 10, np.int32),
                              guide=np.array([1.0, f5, f5], np.float32),
                              perturb=np.full(3, 50.0, np.float32),
                              stage=np.full(3, G, np.int32), streak=np.array([0, 1, 2], np.int32))
    benv = wrappers.wrap_for_training(env, initial_levels=saved)
    ends = env.tables.path[:, :, -1]

    def step(state):
        info = state.info["env"]
        xy = ends[info.row, info.variant] + 0.05
        qpos = state.pipeline_state.qpos.at[0, :2].set(xy[0])  # env 0 past its path end
        state = state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos))
        return benv.step(state, jnp.zeros((3, env.action_size)))

    state = jax.jit(benv.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    out = jax.jit(step)(state)
    assert np.asarray(out.done).tolist() == [1.0, 0.0, 0.0]
    got = out.info["env"].levels
    assert np.asarray(got.guide).tolist() == np.asarray([f5, f5, f5], np.float32).tolist()
    assert np.asarray(got.streak).tolist() == [0, 1, 2]
    assert np.asarray(got.stage).tolist() == [G, G, G]
