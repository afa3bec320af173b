"""Reward terms: one per RewardWeights term, each w * exp(-c e) at its max on target; act <= 0."""

from __future__ import annotations

import dataclasses
import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped import rewards
from mjx_biped.config import RewardWeights
from mjx_biped.env import BipedEnv

W = RewardWeights()
RNG = np.random.default_rng(0)
TARGET = RNG.uniform(-0.5, 0.5, 12).astype(np.float32)


def on_target(**changes: object) -> rewards.RewardInputs:
    """Inputs at every term's target, with `changes` applied."""
    x = rewards.RewardInputs(
        heading_vel=jnp.float32(1.0), goal_speed=jnp.float32(1.0),
        joint_pos=jnp.asarray(TARGET), target_pos=jnp.asarray(TARGET),
        joint_vel=jnp.zeros(12), height_error=jnp.float32(0.0), roll=jnp.float32(0.0),
        pitch=jnp.float32(0.0), landed=jnp.bool_(True),
        step_lengths=jnp.array([0.5, 0.5], jnp.float32), action=jnp.zeros(12))
    return x.replace(**{k: jnp.asarray(v) for k, v in changes.items()})


def term_names_from_weights() -> set[str]:
    names = set()
    for f in dataclasses.fields(RewardWeights):
        prefix, suffix = f.name.rsplit("_", 1)
        assert suffix in ("w", "c"), f.name
        names.add(prefix)
    return names


def test_registry_matches_weights_exactly() -> None:
    assert set(rewards.REWARD_TERMS) == term_names_from_weights()
    assert set(rewards.REWARD_TERMS) == {"goal", "pos", "vel", "base", "step", "act"}
    fields = {f.name for f in dataclasses.fields(RewardWeights)}
    for name in rewards.REWARD_TERMS:
        assert f"{name}_w" in fields
        # Every shaped term has a sharpness; act is the only one without.
        assert (f"{name}_c" in fields) == (name != "act")


def test_every_term_is_at_its_max_on_target() -> None:
    x = on_target()
    total, terms = rewards.compute(x, W)
    assert set(terms) == {f"reward/{n}" for n in rewards.REWARD_TERMS}
    for name in ("goal", "pos", "vel", "base", "step"):
        assert float(terms[f"reward/{name}"]) == pytest.approx(getattr(W, f"{name}_w"), rel=1e-6)
    assert float(terms["reward/act"]) == 0.0
    expected = W.goal_w + W.pos_w + W.vel_w + W.base_w + W.step_w
    assert float(total) == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(1.0)  # the documented weights make a maximal reward of 1


DQ = RNG.normal(0, 0.2, 12).astype(np.float32)
QD = RNG.normal(0, 3.0, 12).astype(np.float32)
CASES = {
    "goal": ({"heading_vel": 0.7}, W.goal_w * np.exp(-W.goal_c * 0.3**2)),
    "goal_fast": ({"heading_vel": 1.5}, W.goal_w * np.exp(-W.goal_c * 0.5**2)),
    "pos": ({"joint_pos": TARGET + DQ},
            W.pos_w * np.exp(-W.pos_c * float(np.sum(DQ.astype(np.float64) ** 2)))),
    "vel": ({"joint_vel": QD}, W.vel_w * np.exp(-W.vel_c * float(np.sum(QD.astype(np.float64) ** 2)))),
    "base": ({"height_error": -0.05, "roll": 0.1, "pitch": -0.2},
             W.base_w * np.exp(-W.base_c * (0.05**2 + 0.1**2 + 0.2**2))),
    "step": ({"step_lengths": np.array([0.55, 0.35], np.float32)},
             W.step_w * np.exp(-W.step_c * 0.2**2)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_away_from_target_is_the_exp_value(case: str) -> None:
    changes, expected = CASES[case]
    name = case.split("_")[0]
    value = float(rewards.REWARD_TERMS[name](on_target(**changes), W))
    assert value == pytest.approx(expected, rel=1e-5)
    assert value < getattr(W, f"{name}_w")
    # The other terms do not see this change.
    _, terms = rewards.compute(on_target(**changes), W)
    for other in ("goal", "pos", "vel", "base", "step"):
        if other != name:
            assert float(terms[f"reward/{other}"]) == pytest.approx(getattr(W, f"{other}_w"))


def test_terms_fall_off_monotonically() -> None:
    errs = [0.0, 0.1, 0.3, 0.6, 1.0]
    goal = [float(rewards.goal(on_target(heading_vel=1.0 + e), W)) for e in errs]
    base = [float(rewards.base(on_target(roll=e), W)) for e in errs]
    assert all(a > b for a, b in itertools.pairwise(goal))
    assert all(a > b for a, b in itertools.pairwise(base))
    # Symmetric in the sign of the error.
    assert float(rewards.goal(on_target(heading_vel=0.8), W)) == pytest.approx(
        float(rewards.goal(on_target(heading_vel=1.2), W)))


def test_act_is_a_nonpositive_quadratic_penalty() -> None:
    assert W.act_w < 0
    for seed in range(5):
        a = np.random.default_rng(seed).uniform(-1, 1, 12).astype(np.float32)
        value = float(rewards.act(on_target(action=a), W))
        assert value <= 0.0
        assert value == pytest.approx(W.act_w * float(np.sum(a.astype(np.float64) ** 2)), rel=1e-5)
    saturated = float(rewards.act(on_target(action=np.ones(12, np.float32)), W))
    assert saturated == pytest.approx(12 * W.act_w)
    assert saturated == pytest.approx(-0.024)  # the config docstring's "at most 0.024"


def test_step_is_paid_only_on_landing() -> None:
    unequal = np.array([0.6, 0.3], np.float32)
    assert float(rewards.step(on_target(landed=False), W)) == 0.0
    assert float(rewards.step(on_target(landed=False, step_lengths=unequal), W)) == 0.0
    assert float(rewards.step(on_target(landed=True, step_lengths=unequal), W)) == pytest.approx(
        W.step_w * np.exp(-W.step_c * 0.09), rel=1e-5)


def test_weights_are_applied_from_the_config() -> None:
    w = dataclasses.replace(W, goal_w=2.0, goal_c=1.0, act_w=-1.0)
    assert float(rewards.goal(on_target(heading_vel=0.0), w)) == pytest.approx(2.0 * np.exp(-1.0))
    assert float(rewards.act(on_target(action=np.full(12, 0.5, np.float32)), w)) == pytest.approx(-3.0)


def test_every_term_is_an_env_metric() -> None:
    names = BipedEnv.metric_names()
    for term in rewards.REWARD_TERMS:
        assert f"reward/{term}" in names
    assert len(names) == len(set(names))


def test_env_logs_every_term_and_sums_them(env, start, rollout) -> None:
    """In a guided walk, metrics hold each term and the reward is their sum."""
    _, rec = rollout(start, n=240)
    m = rec["metrics"]
    total = sum(m[f"reward/{t}"] for t in rewards.REWARD_TERMS)
    np.testing.assert_allclose(rec["reward"], total, rtol=1e-5, atol=1e-6)
    for term in ("goal", "pos", "vel", "base"):
        v = m[f"reward/{term}"]
        assert np.all(v > 0) and np.all(v <= getattr(W, f"{term}_w") + 1e-6)
    np.testing.assert_allclose(m["reward/act"], 0.0)  # zero action
    # step is paid only on the steps where the swing foot landed (swing indicator flips).
    swing = np.concatenate([[start.info["env"].gait.swing_left], rec["swing_left"]]).astype(int)
    flips = np.flatnonzero(np.diff(swing) != 0)  # rows whose step saw a landing
    paid = np.flatnonzero(m["reward/step"] > 0)
    assert len(flips) >= 2
    np.testing.assert_array_equal(paid, flips)
