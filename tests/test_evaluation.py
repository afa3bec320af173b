"""Evaluation: the distance metric measures progress along the path; summaries; checkpoints.

A scripted zero-torque policy collapses where it spawns (near 0 % of the path); the same
policy with the guide forces held on (guide level 1, a test-only setting) is carried along
the path by the gantry, and the metric grows with the distance it covers. Both share one
compiled rollout (the levels are data, not constants).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped import config as config_lib
from mjx_biped import evaluation, guide, terrain, training
from mjx_biped.config import EnvConfig, TrainConfig
from mjx_biped.evaluation import CheckpointError
from conftest import fake_checkpoint

TIME_LIMIT = 3.0  # s: enough for the guided robot to cover a clear part of an 11 m path
FAST = config_lib.with_overrides(EnvConfig(), ["depth.enabled=false"])


def zero_policy(obs: dict, key: object) -> jnp.ndarray:
    """Zero torque on every joint."""
    return jnp.zeros(obs["state"].shape[:-1] + (12,))


@pytest.fixture(scope="module")
def flat_env() -> evaluation.BipedEnv:
    """The evaluation layout (seven bends) of flat at d1, two samples, a 3 s limit."""
    return evaluation.make_eval_env("flat", 1, FAST, n_variants=2, time_limit=TIME_LIMIT)


def test_zero_policy_goes_nowhere_and_the_guide_carries_it(flat_env) -> None:
    still = evaluation.evaluate(zero_policy, flat_env, trials=4, difficulty=1, seed=0)
    guided = evaluation.evaluate(zero_policy, flat_env, trials=4, difficulty=1, seed=0,
                                 guide=1.0)
    assert evaluation.evaluator_for(flat_env, 4) is evaluation.evaluator_for(flat_env, 4)

    assert still["distance_pct"] < 10.0
    assert still["fall_rate"] == 1.0 and still["success_rate"] == 0.0
    assert still["episode_steps"] < 120  # it collapses within a second
    # Carried at up to the 1 m/s goal speed for 3 s along a path of about 11 m.
    path = guided["path_length_m"]
    assert 9.0 < path < 14.0
    assert guided["fall_rate"] == 0.0 and guided["timeout_rate"] == 1.0
    assert guided["episode_steps"] == TIME_LIMIT * 120
    assert guided["distance_pct"] > still["distance_pct"] + 10.0
    assert 1.5 < guided["distance_m"] < 3.2
    assert guided["distance_pct"] == pytest.approx(100 * guided["distance_m"] / path, rel=0.05)
    # The guide's effort over the trials' steps: all of the joint torque of a zero policy,
    # and none of anything with the guide off.
    # (Each trial's first step starts on the target pose at rest: no torque, no share.)
    assert guided["guide_joint_share"] == pytest.approx(1.0 - 1.0 / guided["episode_steps"])
    assert 0.0 < guided["guide_lift"] < 1.0 and 0.0 < guided["guide_push"] < 0.5
    assert 0.05 < guided["guide_righting"] < 0.3  # m (0.12): a limp robot leans on the gantry
    assert all(still[name] == 0 for name in guide.EFFORT_METRICS)
    assert "guide's effort per step: 99.7% of the joint torque" in (
        evaluation.format_summary(guided))
    assert "effort" not in evaluation.format_summary(still)

    # Per trial: the percentage is the distance along the path over that sample's length.
    t = guided["_trials"]
    lengths = np.asarray(flat_env.tables.path_length)[0][t.variant]
    assert np.allclose(t.distance_frac, t.distance / lengths, atol=1e-5)
    assert guided["histogram"][int(guided["distance_pct"] // 10)] >= 1
    # The first trials' poses are kept (30 per second) for videos.
    assert t.poses.shape[0] == 3 and t.frames[0] == TIME_LIMIT * 120 // 4 + 1
    assert t.poses[0, t.frames[0] - 1, 0] > t.poses[0, 0, 0] + 1.0  # moved ~2 m forward

    again = evaluation.evaluate(zero_policy, flat_env, trials=4, difficulty=1, seed=0,
                                guide=1.0)
    assert again["distance_pct"] == guided["distance_pct"]  # deterministic for a seed
    json.dumps(evaluation.public(guided))  # the JSON part serialises


def test_summary_numbers() -> None:
    fracs = np.array([0.0, 0.5, 1.0, 0.25])
    trials = evaluation.Trials(
        distance_frac=fracs, distance=fracs * 20, success=np.array([0, 0, 1, 0], bool),
        fall=np.array([1, 1, 0, 0], bool), fall_pit=np.array([0, 1, 0, 0], bool),
        fall_leg=np.array([1, 0, 0, 0], bool), timeout=np.array([0, 0, 0, 1], bool), nonfinite=np.zeros(4, bool),
        steps=np.array([10, 20, 30, 40]), variant=np.zeros(4, int),
        poses=np.zeros((3, 2, 19)), frames=np.ones(3, int),
        effort={"guide_joint_share": np.array([10.0, 0.0, 15.0, 0.0]),
                "guide_lift": np.array([1.0, 2.0, 3.0, 4.0])})
    s = evaluation.summarize(trials)
    assert s["distance_pct"] == pytest.approx(43.75)
    # Pooled over the trials' 100 steps, not averaged per trial.
    assert s["guide_joint_share"] == pytest.approx(0.25) and s["guide_lift"] == 0.1
    half = 1.96 * np.std(100 * fracs, ddof=1) / 2
    assert s["distance_pct_ci95"] == pytest.approx([43.75 - half, 43.75 + half])
    assert (s["success_rate"], s["fall_rate"], s["timeout_rate"]) == (0.25, 0.5, 0.25)
    assert s["fall_pit_rate"] == 0.25 and s["fall_leg_rate"] == 0.25
    assert s["histogram"] == [1, 0, 1, 0, 0, 1, 0, 0, 0, 1]
    assert s["histogram_text"] == "0% |█ █  █   █| 100%"
    assert s["distance_m"] == pytest.approx(8.75)
    assert evaluation.histogram(np.array([100.0, 99.9, 0.0, 10.0])) == [1, 1] + [0] * 7 + [2]


def test_the_interval_counts_terrain_samples_not_copies_of_a_walk() -> None:
    # 64 trials over 4 samples, each sample's 16 trials one identical walk (a deterministic
    # policy without perturbations): the interval is that of 4 numbers, not of 64.
    walks = np.array([20.0, 40.0, 60.0, 80.0])
    variant = np.repeat(np.arange(4), 16)
    pct = walks[variant]
    mean, half, over = evaluation.mean_ci95(pct, variant)
    assert mean == pytest.approx(50.0) and over == "4 terrain samples"
    assert half == pytest.approx(3.182 * np.std(walks, ddof=1) / 2)  # t(3), sqrt(4) samples
    naive = 1.96 * np.std(pct, ddof=1) / 8
    assert half > 3 * naive
    # Unequal trial counts: the mean stays the trials' mean, the samples weigh by their trials.
    pct2, var2 = np.array([10.0, 10.0, 10.0, 50.0]), np.array([0, 0, 0, 1])
    mean2, half2, _ = evaluation.mean_ci95(pct2, var2)
    assert mean2 == pytest.approx(20.0)
    se = np.sqrt((9 * 10.0 ** 2 + 1 * 30.0 ** 2) * 2) / 4
    assert half2 == pytest.approx(12.706 * se)
    # One sample: the trials are all there is (normal approximation).
    _, half1, over1 = evaluation.mean_ci95(np.array([10.0, 30.0]), np.zeros(2))
    assert half1 == pytest.approx(1.96 * np.std([10.0, 30.0], ddof=1) / np.sqrt(2))
    assert over1.startswith("trials")
    assert evaluation.t975(30) == 2.042 and abs(evaluation.t975(40) - 2.021) < 1e-3
    with pytest.raises(ValueError, match=">= 1"):
        evaluation.t975(0)
    trials = evaluation.Trials(
        distance_frac=pct / 100, distance=pct, success=np.zeros(64, bool),
        fall=np.ones(64, bool), fall_pit=np.zeros(64, bool), fall_leg=np.zeros(64, bool),
        timeout=np.zeros(64, bool), nonfinite=np.zeros(64, bool),
        steps=(pct * 10).astype(int), variant=variant, poses=np.zeros((3, 2, 19)),
        frames=np.ones(3, int))
    s = evaluation.summarize(trials)
    assert s["terrain_samples"] == 4 and s["distinct_trials"] == 4
    assert s["distance_pct_ci95"] == pytest.approx([50.0 - half, 50.0 + half])
    text = evaluation.format_summary({**s, "terrain": "flat", "difficulty": 10, "perturb": 0.0,
                                      "guide": 0.0, "trials": 64})
    assert "over 4 terrain samples; 4 distinct of 64 trials" in text


def test_eval_env_layout_and_time_limit() -> None:
    env = evaluation.make_eval_env("stairs", 12, FAST, n_variants=2)
    assert env.cfg.terrain.layout == "eval" and env.grid.tile_shape == terrain.tile_shape("eval")
    assert list(np.asarray(env.tables.levels)) == [12]
    longest = float(np.max(env.grid.path_length))
    train = terrain.build_grid("stairs", 1, 2, 0, layout="train", levels=[12])
    assert longest > 2.4 * float(np.max(train.path_length))  # seven flights instead of two
    assert env.cfg.termination.time_limit == pytest.approx(longest / 1.0 * 2 + 5)
    assert evaluation.time_limit_for(20.0, 1.0) == 45.0
    for bad in (0, 13, 2.5):
        with pytest.raises(ValueError, match="1..12"):
            evaluation.check_difficulty(bad)
    with pytest.raises(ValueError, match="trials"):
        evaluation.evaluate(zero_policy, env, trials=0)
    with pytest.raises(ValueError, match="not in this env"):
        evaluation.Evaluator(env, 1).levels(10, 0.0, 0.0)




def test_env_overrides_change_the_world_not_the_observation() -> None:
    cfg = TrainConfig()
    assert cfg.env.termination.leg_in_terrain
    out = evaluation.with_env_overrides(cfg, ["env.termination.leg_in_terrain=false",
                                              "env.terrain.kind=hurdles"])
    assert not out.env.termination.leg_in_terrain and out.env.terrain.kind == "hurdles"
    assert out.ppo == cfg.ppo and out.env.depth == cfg.env.depth
    assert evaluation.with_env_overrides(cfg, []) == cfg
    for bad, words in ((["ppo.num_envs=8"], "env.KEY=VALUE"), (["env.termination"], "env.KEY"),
                       (["env.depth.far=3"], "observes"),
                       (["env.path_obs.lookahead=(1.0,)"], "observes"),
                       (["env.terrain.kind=moon"], "flat, gaps, hurdles, stairs, steps"),
                       (["env.termination.nope=1"], "TerminationConfig has"),
                       (["env.termination.leg_in_terrain=maybe"], "bool"),
                       (["env.curriculum.mode=global"], "no curriculum runs in an evaluation"),
                       (["env.terrain.n_variants=64"], "use --variants"),
                       (["env.termination.time_limit=30"], "use --time-limit"),
                       (["env.guide.initial_level=0.5"], "use --guide"),
                       (["env.terrain.levels=(8,)"], "use --difficulty"),
                       (["env.terrain.layout=train"], "evaluation layout")):
        with pytest.raises(ValueError, match=words):
            evaluation.with_env_overrides(cfg, bad)


def test_an_evaluation_standing_in_place_needs_a_time_limit() -> None:
    still = dataclasses.replace(FAST, goal_speed=0.0)  # a valid env: the target is to stand
    with pytest.raises(ValueError, match="goal_speed 0 needs a time limit"):
        evaluation.make_eval_env("flat", 1, still, n_variants=1)


def test_load_policy_rejects_missing_unfinished_and_corrupt(tmp_path: pathlib.Path) -> None:
    with pytest.raises(CheckpointError, match="no such run directory"):
        evaluation.load_policy(str(tmp_path / "nope"))

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    training.save_config(TrainConfig(), run / "config.json")
    with pytest.raises(CheckpointError, match="no finished checkpoint"):
        evaluation.load_policy(str(run))
    unfinished = run / "checkpoints" / "000000000020.orbax-checkpoint-tmp-1234"
    unfinished.mkdir()
    with pytest.raises(CheckpointError, match="no finished checkpoint"):
        evaluation.load_policy(str(run))  # a killed save is never taken for a checkpoint
    with pytest.raises(CheckpointError, match="unfinished"):
        evaluation.load_policy(str(unfinished))

    step_dir = fake_checkpoint(run / "checkpoints")
    with pytest.raises(CheckpointError, match="do not fit the network"):
        evaluation.load_policy(str(run))  # readable, but not this config's network
    for f in (step_dir / "params").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        evaluation.load_policy(str(step_dir))
