"""Reward terms: one per RewardWeights term, each w * exp(-c e) at its max on target; act <= 0.
line (not in the paper) is off by default: w = 0 leaves the reward its six terms."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_biped
from mjx_biped import rewards, sensing, terrain
from mjx_biped.config import DepthConfig, EnvConfig, RewardWeights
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
        step_lengths=jnp.array([0.5, 0.5], jnp.float32), action=jnp.zeros(12),
        lateral=jnp.float32(0.0), yaw_error=jnp.float32(0.0),
        over_edge=jnp.zeros((2, 4), bool))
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
    assert set(rewards.REWARD_TERMS) == {"goal", "pos", "vel", "base", "step", "act", "line",
                                         "foothold"}
    fields = {f.name for f in dataclasses.fields(RewardWeights)}
    for name in rewards.REWARD_TERMS:
        assert f"{name}_w" in fields
        # Every shaped term has a sharpness; the costs act and foothold have none.
        assert (f"{name}_c" in fields) == (name not in ("act", "foothold"))


def test_every_term_is_at_its_max_on_target() -> None:
    x = on_target()
    total, terms = rewards.compute(x, W)
    assert set(terms) == {f"reward/{n}" for n in rewards.REWARD_TERMS}
    for name in ("goal", "pos", "vel", "base", "step"):
        assert float(terms[f"reward/{name}"]) == pytest.approx(getattr(W, f"{name}_w"), rel=1e-6)
    assert float(terms["reward/act"]) == 0.0
    assert float(terms["reward/line"]) == 0.0  # off by default: the paper's six terms
    assert float(terms["reward/foothold"]) == 0.0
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


def test_line_pays_for_holding_the_path_and_is_off_by_default() -> None:
    w = dataclasses.replace(W, line_w=0.5, line_c=10.0)
    assert float(rewards.line(on_target(), w)) == pytest.approx(0.5)
    away = on_target(lateral=0.2, yaw_error=-0.3)
    assert float(rewards.line(away, w)) == pytest.approx(0.5 * np.exp(-10.0 * 0.13), rel=1e-5)
    # Symmetric: left or right of the line, turned either way.
    assert float(rewards.line(on_target(lateral=-0.2, yaw_error=0.3), w)) == pytest.approx(
        float(rewards.line(away, w)))
    # The documented sharpness: 0.1 m off keeps 90%, 0.3 m 41% (config.RewardWeights).
    assert float(rewards.line(on_target(lateral=0.1), w)) / 0.5 == pytest.approx(0.905, abs=1e-3)
    assert float(rewards.line(on_target(yaw_error=0.3), w)) / 0.5 == pytest.approx(0.407, abs=1e-3)
    # Default weights: nothing, however far off, and no other term sees the line.
    assert W.line_w == 0.0
    assert float(rewards.line(away, W)) == 0.0
    total, terms = rewards.compute(away, W)
    assert float(total) == pytest.approx(float(rewards.compute(on_target(), W)[0]))


def test_corners_over_an_edge_are_read_from_the_heights_under_them() -> None:
    # Right foot: heel corners on a stone (0), toes over a pit (-1): the toes hang over.
    # Left foot: on a stair tread at 0.17 with its heel 2 cm lower (not an edge: < 5 cm).
    under = jnp.array([[-1.0, -1.0, 0.0, 0.0], [0.17, 0.17, 0.15, 0.15]])
    touching = jnp.array([[False, False, True, True], [True, True, False, False]])
    over = np.asarray(sensing.corners_over_edge(under, touching))
    np.testing.assert_array_equal(over, [[1, 1, 0, 0], [0, 0, 0, 0]])
    # A foot in the air hangs over nothing, whatever is under it.
    over = np.asarray(sensing.corners_over_edge(under, jnp.zeros((2, 4), bool)))
    assert not over.any()
    # Measured from the highest touching corner: a toe that touched the pit floor does not
    # make the stone under the heel an edge; the pit under the toe is one for the heel.
    over = np.asarray(sensing.corners_over_edge(under[0], jnp.array([True, False, True, False])))
    np.testing.assert_array_equal(over, [1, 1, 0, 0])
    # The threshold: a 6 cm drop is an edge at the default 5 cm, not at 10 cm.
    step = jnp.array([0.0, 0.0, -0.06, -0.06])
    assert np.asarray(sensing.corners_over_edge(step, jnp.array([1, 1, 0, 0], bool))).sum() == 2
    assert not np.asarray(sensing.corners_over_edge(step, jnp.array([1, 1, 0, 0], bool),
                                                    drop=0.1)).any()


def test_foothold_costs_the_share_of_corners_over_an_edge_and_is_off_by_default() -> None:
    w = dataclasses.replace(W, foothold_w=-0.2)
    assert float(rewards.foothold(on_target(), w)) == 0.0  # both soles wholly on
    toes = jnp.array([[True, True, False, False], [False, False, False, False]])
    assert float(rewards.foothold(on_target(over_edge=toes), w)) == pytest.approx(-0.1)
    three = jnp.array([[True, True, True, False], [True, False, False, False]])
    assert float(rewards.foothold(on_target(over_edge=three), w)) == pytest.approx(
        -0.2 * (0.75 + 0.25))
    # Default weights: nothing, however far off, and no other term sees the edge.
    assert W.foothold_w == 0.0
    assert float(rewards.foothold(on_target(over_edge=three), W)) == 0.0
    total, _ = rewards.compute(on_target(over_edge=three), W)
    assert float(total) == pytest.approx(float(rewards.compute(on_target(), W)[0]))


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
    np.testing.assert_allclose(m["reward/line"], 0.0)  # off by default
    np.testing.assert_allclose(m["reward/foothold"], 0.0)
    # step is paid only on the steps where the swing foot landed (swing indicator flips).
    swing = np.concatenate([[start.info["env"].gait.swing_left], rec["swing_left"]]).astype(int)
    flips = np.flatnonzero(np.diff(swing) != 0)  # rows whose step saw a landing
    paid = np.flatnonzero(m["reward/step"] > 0)
    assert len(flips) >= 2
    np.testing.assert_array_equal(paid, flips)


@pytest.fixture(scope="module")
def line_env():
    """A gaps env (its path straight down the corridor, heading 0) paying line_w = 0.5."""
    cfg = EnvConfig(rewards=RewardWeights(line_w=0.5), depth=DepthConfig(enabled=False),
                    spawn_lateral=0.0, spawn_yaw=0.0)
    env = mjx_biped.make_env("gaps", cfg, n_levels=1, n_variants=1, layout="train", seed=0)
    return env, jax.jit(env.reset)(jax.random.PRNGKey(0)), jax.jit(env.step)


@pytest.mark.parametrize("offset, yaw", [(0.2, 0.3), (-0.15, -0.2)])
def test_env_pays_line_from_its_offset_and_yaw(line_env, offset: float, yaw: float) -> None:
    """The env feeds the term the base's signed offset from the centreline and its yaw
    against the path heading, measured after the physics step."""
    env, start, step = line_env
    path = env.grid.path[0, 0, : env.grid.path_n[0, 0]]
    qpos = np.array(start.pipeline_state.qpos)
    qpos[1] += offset
    qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]  # yaw about z
    s = start.replace(pipeline_state=start.pipeline_state.replace(qpos=jnp.asarray(qpos)))
    after = step(s, jnp.zeros(12))
    q = np.asarray(after.pipeline_state.qpos, np.float64)
    _, lateral = terrain.path_progress(path, q[:2])
    base_yaw = float(sensing.quat_to_rpy(jnp.asarray(q[3:7]))[2])
    heading = np.arctan2(*(path[-1] - path[0])[::-1])
    assert heading == pytest.approx(0.0, abs=1e-6)
    # One control step (the gantry at full level holds yaw and line) moves the pose a little.
    assert float(lateral) == pytest.approx(offset, abs=0.02)
    assert base_yaw == pytest.approx(yaw, abs=0.03)
    expected = 0.5 * np.exp(-10.0 * (float(lateral) ** 2 + (base_yaw - heading) ** 2))
    assert float(after.metrics["reward/line"]) == pytest.approx(expected, rel=1e-3)
    assert float(after.metrics["reward/line"]) < 0.5 * 0.6  # well off the line pays less


@pytest.fixture(scope="module")
def foothold_env():
    """A gaps env (straight path down the corridor, heading 0) charging foothold_w = -0.2."""
    cfg = EnvConfig(rewards=RewardWeights(foothold_w=-0.2), depth=DepthConfig(enabled=False),
                    spawn_lateral=0.0, spawn_yaw=0.0)
    env = mjx_biped.make_env("gaps", cfg, n_levels=1, n_variants=1, layout="train", seed=0)
    return env, jax.jit(env.reset)(jax.random.PRNGKey(0)), jax.jit(env.step)


def test_env_charges_foothold_for_toes_over_a_gap(foothold_env) -> None:
    """The spawn stands in the target walk's first pose, the right foot 0.5 m ahead. Its
    front corners 3 cm past a gap's near edge cost half the weight (half of one foot over
    the edge, the left foot wholly on the walkway); 10 cm short of the edge, nothing."""
    env, start, step = foothold_env
    r = env.robot
    qpos = np.array(start.pipeline_state.qpos)
    y = float(qpos[1])
    # The first gap ahead along the path: where the surface under the centreline drops.
    xs = np.arange(qpos[0], qpos[0] + 8.0, 0.005)
    h = env.grid.height_at(xs, np.full_like(xs, y))
    edge = float(xs[np.argmax(h < -0.2)])
    assert h[0] > -0.01 and edge > qpos[0]
    soles = np.asarray(start.pipeline_state.geom_xpos)[r.sole_geoms]  # right 4, then left 4
    right_toe, right_heel, left_toe = soles[0, 0], soles[2, 0], soles[4, 0]
    assert right_toe - left_toe > 0.4  # the right foot leads
    for shift, expected in ((edge + 0.03 - right_toe, -0.1), (edge - 0.10 - right_toe, 0.0)):
        assert right_heel + shift < edge - 0.1 and left_toe + shift < edge - 0.3
        q = qpos.copy()
        q[0] += shift
        s = start.replace(pipeline_state=start.pipeline_state.replace(qpos=jnp.asarray(q)))
        after = step(s, jnp.zeros(12))
        assert float(after.metrics["reward/foothold"]) == pytest.approx(expected, abs=1e-6)
