"""Guide forces and perturbations: the full guide carries a zero policy at ~1 m/s, no guide
drops it, and impulses arrive at ~2.5 Hz with each DOF in [-p, p]."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ENV_KW, make_levels, make_rollout

from mjx_biped import guide, sensing
from mjx_biped.config import GuideConfig, PerturbConfig

HZ = 120
S = sensing.STATE_SLICES


@pytest.fixture(scope="module")
def guided(env, reset_at, rollout):
    """10 s of a zero policy under the full guide (level 1) on flat d1, no perturbation."""
    state = reset_at(jax.random.PRNGKey(1), make_levels(1, guide=1.0, perturb=0.0))
    return state, rollout(state, n=10 * HZ)[1]


def test_full_guide_carries_a_zero_policy_at_1_m_per_s(env, guided) -> None:
    _state, rec = guided
    m = rec["metrics"]
    done = rec["done"] > 0
    if done.any():  # reaching the path end is the only acceptable way to stop early
        first = int(np.argmax(done))
        assert m["success"][first] == 1.0
        rows = slice(0, first + 1)
    else:
        rows = slice(0, len(done))
    assert np.all(m["fall"][rows] == 0.0)
    assert np.all(m["nonfinite"][rows] == 0.0)
    height = rec["obs"][rows, S["height"]][:, 0]
    assert height.min() > 0.6
    assert rec["qpos"][rows, 2].min() > 0.6
    tilt = np.abs(rec["obs"][rows, S["pitch_roll"]]).max()
    assert tilt < 0.3
    # Mean heading-frame forward velocity over the last 5 s, and progress along the path.
    last = slice(5 * HZ, 10 * HZ)
    fwd = rec["obs"][last, S["base_lin_vel"]][:, 0]
    assert 0.7 < fwd.mean() < 1.3
    dist = m["distance"]
    speed = (dist[10 * HZ - 1] - dist[5 * HZ - 1]) / 5.0
    assert 0.7 < speed < 1.3
    assert dist[-1] > 7.0  # 10 s at ~1 m/s, along the curved path
    # With a zero policy every joint torque is the guide's; the gantry holds part of the
    # weight up and pushes the robot along the path, never more than its weight.
    # (The first step starts on the target pose at rest: no torque at all, so no share.)
    share = m["guide_joint_share"][rows]
    assert share[0] == 0.0
    np.testing.assert_array_equal(share[1:], 1.0)
    assert 0.0 < m["guide_lift"][rows].mean() < 1.0
    assert 0.0 < m["guide_push"][rows].mean() < 0.5


def test_guided_walk_follows_the_gait_link(env, guided) -> None:
    """The guided robot keeps stepping, feet alternating, and each landing restarts the
    target at the landing foot's segment; between landings the target advances one row."""
    state, rec = guided
    n_rows = env.trajectory.shape[0]
    n_seg = n_rows // 2
    swing = np.concatenate([[bool(state.info["env"].gait.swing_left)], rec["swing_left"]])
    flips = np.flatnonzero(swing[1:] != swing[:-1])  # rows whose step saw a landing
    # About 2 to 4 steps a second (the designed 0.5 s step, or shorter when a guided swing
    # foot lands early), never sooner than the chatter guard.
    assert 15 <= len(flips) <= 40
    assert np.diff(flips).min() >= env._min_swing_steps
    for k in flips:
        # swing[k] is the foot that swung into this landing: left -> LEFT segment start.
        assert rec["gait_index"][k] == (n_seg if swing[k] else 0)
    index = np.concatenate([[int(state.info["env"].gait.index)], rec["gait_index"]])
    between = np.setdiff1d(np.arange(len(rec["gait_index"])), flips)
    np.testing.assert_array_equal(index[between + 1], (index[between] + 1) % n_rows)


def test_no_guide_zero_policy_falls(env, reset_at, rollout) -> None:
    state = reset_at(jax.random.PRNGKey(2), make_levels(1, guide=0.0, perturb=0.0))
    _, rec = rollout(state, n=4 * HZ)
    done = rec["done"] > 0
    assert done.any()
    first = int(np.argmax(done))
    assert first < 3 * HZ  # within a few seconds
    assert rec["metrics"]["fall"][first] == 1.0
    assert rec["metrics"]["success"][first] == 0.0
    assert rec["truncation"][first] == 0.0  # a fall is terminal for the value function
    # With the guide off and p = 0 nothing but the policy pushes the base.
    np.testing.assert_array_equal(rec["xfrc_base"][: first + 1], 0.0)
    for name in guide.EFFORT_METRICS:  # and the guide does none of the work
        np.testing.assert_array_equal(rec["metrics"][name][: first + 1], 0.0)
    np.testing.assert_array_equal(rec["qvel"].shape[1], env.mj_model.nv)


def test_base_wrench_targets() -> None:
    cfg = GuideConfig()
    z = jnp.zeros(3)
    args = {"pos": jnp.array([0.0, 0.0, 0.91]), "lin_vel": z, "rpy": z, "ang_vel": z,
                "path_heading": jnp.float32(0.0), "lateral": jnp.float32(0.0),
                "target_height": jnp.float32(0.91), "goal_speed": 1.0}
    w = np.asarray(guide.base_wrench(cfg, jnp.float32(1.0), **args))
    # At rest on target except the speed: pushed forward by kd * 1 m/s, nothing else.
    np.testing.assert_allclose(w, [cfg.base_kd_lin[0], 0, 0, 0, 0, 0], atol=1e-4)
    # At the goal speed along a path heading of 90 deg with the base facing it: zero.
    a = dict(args, lin_vel=jnp.array([0.0, 1.0, 0.0]), path_heading=jnp.float32(np.pi / 2),
             rpy=jnp.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(guide.base_wrench(cfg, jnp.float32(1.0), **a), 0.0, atol=1e-3)
    # Left of the centreline by 0.1 m, 5 cm low, rolled +0.1: pushed right, up, rolled back.
    b = dict(args, lin_vel=jnp.array([1.0, 0.0, 0.0]), lateral=jnp.float32(0.1),
             pos=jnp.array([0.0, 0.0, 0.86]), rpy=jnp.array([0.1, 0.0, 0.0]))
    w = np.asarray(guide.base_wrench(cfg, jnp.float32(1.0), **b))
    np.testing.assert_allclose(w[:3], [0.0, -cfg.base_kp_lin[1] * 0.1, cfg.base_kp_lin[2] * 0.05],
                               atol=1e-3)
    np.testing.assert_allclose(w[3:], [-cfg.base_kp_rot[0] * 0.1, 0.0, 0.0], atol=1e-3)
    # The level scales it linearly, and zero turns it off; guide-base-only keeps it.
    half = np.asarray(guide.base_wrench(cfg, jnp.float32(0.5), **b))
    np.testing.assert_allclose(half, 0.5 * w, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(guide.base_wrench(cfg, jnp.float32(0.0), **b), 0.0)
    off = GuideConfig(on_base=False)
    np.testing.assert_array_equal(guide.base_wrench(off, jnp.float32(1.0), **b), 0.0)
    # guide.max_lift caps the upward force at a fraction of the weight, nothing else.
    capped = GuideConfig(max_lift=0.1)
    w_cap = np.asarray(guide.base_wrench(capped, jnp.float32(1.0), **b, weight=400.0))
    assert w[2] == pytest.approx(200.0, abs=1e-2) and w_cap[2] == pytest.approx(40.0)
    np.testing.assert_allclose(np.delete(w_cap, 2), np.delete(w, 2), atol=1e-6)
    high = dict(b, pos=jnp.array([0.0, 0.0, 0.96]))  # 5 cm high: pulled down, uncapped
    np.testing.assert_allclose(guide.base_wrench(capped, jnp.float32(1.0), **high, weight=400.0),
                               guide.base_wrench(cfg, jnp.float32(1.0), **high), atol=1e-6)
    with pytest.raises(ValueError, match="needs that weight"):
        guide.base_wrench(capped, jnp.float32(1.0), **b)
    # guide.max_push caps the forward force (along the path heading) the same way; braking,
    # the other axes and the torque stay. At rest on a path heading 90 deg: kd x 1 m/s = 500 N
    # forward (+y in the world), capped at 0.02 x 400 N = 8 N.
    push = GuideConfig(max_push=0.02)
    rest = dict(args, path_heading=jnp.float32(np.pi / 2), rpy=jnp.array([0.05, 0.0, 1.0]))
    w_p = np.asarray(guide.base_wrench(push, jnp.float32(1.0), **rest, weight=400.0))
    w_0 = np.asarray(guide.base_wrench(cfg, jnp.float32(1.0), **rest))
    assert w_0[1] == pytest.approx(500.0, abs=1e-2) and w_p[1] == pytest.approx(8.0, abs=1e-4)
    np.testing.assert_allclose(w_p[[0, 2, 3, 4, 5]], w_0[[0, 2, 3, 4, 5]], atol=1e-4)
    fast = dict(rest, lin_vel=jnp.array([0.0, 1.5, 0.0]))  # 0.5 m/s over: braked, uncapped
    np.testing.assert_allclose(guide.base_wrench(push, jnp.float32(1.0), **fast, weight=400.0),
                               guide.base_wrench(cfg, jnp.float32(1.0), **fast), atol=1e-4)
    with pytest.raises(ValueError, match="max_push"):
        guide.base_wrench(push, jnp.float32(1.0), **rest)
    # guide.max_righting caps the (roll, pitch) torque's norm at that lever arm x the weight,
    # keeping its direction, after the level scales it; the force and the yaw torque stay.
    tilted = dict(b, rpy=jnp.array([0.1, -0.2, 0.3]), path_heading=jnp.float32(0.5))
    full = np.asarray(guide.base_wrench(cfg, jnp.float32(1.0), **tilted))
    righting = GuideConfig(max_righting=0.05)
    w_r = np.asarray(guide.base_wrench(righting, jnp.float32(1.0), **tilted, weight=400.0))
    assert np.hypot(*full[3:5]) > 20.0  # uncapped: 400 N m/rad x 0.22 rad = 89 N m
    assert np.hypot(*w_r[3:5]) == pytest.approx(0.05 * 400.0, rel=1e-5)
    np.testing.assert_allclose(w_r[3:5] / np.hypot(*w_r[3:5]), full[3:5] / np.hypot(*full[3:5]),
                               atol=1e-6)
    np.testing.assert_allclose(w_r[[0, 1, 2, 5]], full[[0, 1, 2, 5]], atol=1e-4)
    small = np.asarray(guide.base_wrench(righting, jnp.float32(0.1), **tilted, weight=400.0))
    np.testing.assert_allclose(small, 0.1 * full, rtol=1e-5, atol=1e-5)  # 8.9 N m: under it
    with pytest.raises(ValueError, match="max_righting"):
        guide.base_wrench(righting, jnp.float32(1.0), **tilted)


def test_base_zero_at_fades_the_gantry_ahead_of_the_joint_pd() -> None:
    """guide.base_zero_at = a: the wrench's factor falls linearly from 1 at f 1 to 0 at f a
    (the paper's factor is f); the joint PD keeps f."""
    ahead = GuideConfig(base_zero_at=0.5)
    for f, want in ((1.0, 1.0), (0.75, 0.5), (0.5, 0.0), (0.3, 0.0)):
        assert float(guide.base_scale(ahead, jnp.float32(f))) == pytest.approx(want)
        assert float(guide.base_scale(GuideConfig(), jnp.float32(f))) == pytest.approx(f)
    assert float(guide.base_scale(GuideConfig(base_zero_at=0.5, on_base=False),
                                  jnp.float32(1.0))) == 0.0
    z = jnp.zeros(3)
    args = {"pos": jnp.array([0.0, 0.0, 0.86]), "lin_vel": z, "rpy": jnp.array([0.1, 0.0, 0.0]),
            "ang_vel": z, "path_heading": jnp.float32(0.0), "lateral": jnp.float32(0.1),
            "target_height": jnp.float32(0.91), "goal_speed": 1.0}
    full = np.asarray(guide.base_wrench(GuideConfig(), jnp.float32(1.0), **args))
    np.testing.assert_allclose(guide.base_wrench(ahead, jnp.float32(0.75), **args), 0.5 * full,
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(guide.base_wrench(ahead, jnp.float32(0.4), **args), 0.0)
    q, qd = jnp.linspace(-0.5, 0.5, 12), jnp.zeros(12)
    np.testing.assert_allclose(guide.joint_torques(ahead, jnp.float32(0.4), q, qd, jnp.zeros(12)),
                               guide.joint_torques(GuideConfig(), jnp.float32(0.4), q, qd,
                                                   jnp.zeros(12)))


def test_effort_metrics() -> None:
    """The guide's share of the joint torque and its lift and push in body weights."""
    tau_g = jnp.array([3.0, -1.0] + [0.0] * 10)
    tau_p = jnp.array([0.0, 2.0, -2.0] + [0.0] * 9)
    wrench = jnp.array([0.0, 100.0, 200.0, 5.0, 5.0, 5.0])
    e = guide.effort(tau_g, tau_p, wrench, jnp.float32(np.pi / 2), weight=800.0)
    assert set(e) == set(guide.EFFORT_METRICS)
    assert float(e["guide_joint_share"]) == pytest.approx(4.0 / 8.0)
    assert float(e["guide_lift"]) == pytest.approx(0.25)
    assert float(e["guide_push"]) == pytest.approx(0.125, abs=1e-6)  # heading +y
    # Roll and pitch 5 N m each: sqrt(50) N m over 800 N; the yaw torque is not righting.
    assert float(e["guide_righting"]) == pytest.approx(np.sqrt(50.0) / 800.0)
    zero = guide.effort(jnp.zeros(12), jnp.zeros(12), jnp.zeros(6), jnp.float32(0.0), 800.0)
    assert all(float(v) == 0.0 for v in zero.values())  # 0/0 is no share, not NaN
    bad = guide.effort(tau_g.at[0].set(jnp.nan), tau_p, wrench.at[2].set(jnp.inf),
                       jnp.float32(0.0), 800.0)
    assert all(np.isfinite(float(v)) for v in bad.values())


def test_effort_reported_per_step_over_finished_episodes() -> None:
    from mjx_biped import training

    episode = {"episode/length": 200.0, "episode/guide_joint_share": 120.0,
               "episode/guide_lift": 20.0, "episode/guide_push": -10.0,
               "episode/guide_righting": 4.0}
    row = training.report_row(100, episode, None, None, sps=1.0, wall=1.0)
    assert row["train/guide_joint_share"] == pytest.approx(0.6)
    assert row["train/guide_lift"] == pytest.approx(0.1)
    assert row["train/guide_push"] == pytest.approx(-0.05)
    assert row["train/guide_righting"] == pytest.approx(0.02)
    assert "train/guide_lift" not in training.report_row(0, {}, None, None, 1.0, 1.0)


@pytest.fixture(scope="module")
def capped() -> tuple[object, dict]:
    """A zero policy's first second under the full guide with the gantry's three caps
    (guide.max_lift=0.1, guide.max_push=0.5, guide.max_righting=0.005): one env and one
    compile for the tests below. Each cap binds on its own axes (lift: z force; push: the
    forward force; righting: roll and pitch torque), and the zero policy sags, lags and
    leans into all three."""
    import mjx_biped
    from mjx_biped import config as config_lib
    from mjx_biped.config import EnvConfig

    cfg = config_lib.with_overrides(EnvConfig(), ["depth.enabled=false", "guide.max_lift=0.1",
                                                  "guide.max_push=0.5",
                                                  "guide.max_righting=0.005"])
    env = mjx_biped.make_env("flat", cfg, **ENV_KW)
    state = jax.jit(env.reset_at)(jax.random.PRNGKey(1), make_levels(1, guide=1.0))
    _, rec = make_rollout(env)(state, jnp.zeros(env.action_size), 120)
    return env, rec


def test_env_caps_the_gantry_lift_at_max_lift(capped) -> None:
    """With guide.max_lift the env's gantry never lifts more than that share of the weight
    (a zero policy under the full guide sags into the cap and reaches it), and the wrench the
    env applies is capped too."""
    env, rec = capped
    lift = rec["metrics"]["guide_lift"][:120]
    assert lift.max() == pytest.approx(0.1, abs=1e-5)  # it reaches the cap and stays under
    assert 0.05 < lift.mean() <= 0.1 + 1e-6
    np.testing.assert_allclose(rec["xfrc_base"][:120, 2].max(), 0.1 * env.weight, rtol=1e-4)


def test_env_caps_the_forward_push_at_max_push(capped) -> None:
    """With guide.max_push the gantry never pushes the base forward along the path with more
    than that share of the weight: a zero policy starts at rest, 1 m/s behind the target
    (500 N of push uncapped, 1.2 weights), and is pushed at the cap until it catches up."""
    env, rec = capped
    push = rec["metrics"]["guide_push"][:120]
    assert push[:3].max() == pytest.approx(0.5, rel=1e-4)  # it starts at the cap
    assert push.max() <= 0.5 * (1 + 1e-4)


def test_env_caps_the_righting_torque_at_max_righting(capped) -> None:
    """With guide.max_righting the gantry's roll and pitch torque never passes that lever arm
    times the weight: a zero policy under the full guide leans into the cap."""
    env, rec = capped
    righting = rec["metrics"]["guide_righting"][:120]
    assert righting.max() == pytest.approx(0.005, rel=1e-4)
    applied = np.hypot(rec["xfrc_base"][:120, 3], rec["xfrc_base"][:120, 4])
    assert applied.max() <= 0.005 * env.weight * (1 + 1e-4)


def test_joint_torques_pd() -> None:
    cfg = GuideConfig()
    q = jnp.linspace(-0.5, 0.5, 12)
    qd = jnp.linspace(1.0, -1.0, 12)
    target = jnp.zeros(12)
    tau = np.asarray(guide.joint_torques(cfg, jnp.float32(0.65), q, qd, target))
    np.testing.assert_allclose(tau, 0.65 * (-cfg.joint_kp * np.asarray(q) - cfg.joint_kd * np.asarray(qd)),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(
        guide.joint_torques(GuideConfig(on_joints=False), jnp.float32(1.0), q, qd, target), 0.0)


def _perturb_process(magnitude: float, n: int, seed: int = 0, torque_scale: float = 1.0):
    cfg = PerturbConfig(torque_scale=torque_scale)

    @jax.jit
    def run(key):
        def body(s, k):
            s = guide.perturb_step(cfg, s, jnp.float32(magnitude), float(HZ), k)
            return s, (guide.perturb_wrench(s), s.steps_left)
        return jax.lax.scan(body, guide.no_perturbation(), jax.random.split(key, n))[1]

    wrench, left = run(jax.random.PRNGKey(seed))
    return np.asarray(wrench), np.asarray(left)


def test_perturbations_arrive_at_2_5_hz_within_p() -> None:
    n = 200 * HZ  # 200 s: ~500 impulses
    wrench, left = _perturb_process(1000.0, n)
    active = np.any(wrench != 0, axis=1)
    np.testing.assert_array_equal(active, left > 0)
    starts = int(np.sum(active & ~np.concatenate([[False], active[:-1]])))
    rate = starts / (n / HZ)
    assert rate == pytest.approx(PerturbConfig().rate_hz, rel=0.15)
    # Random intervals: the gaps between impulses spread like a geometric law's (cv ~ 1).
    gaps = np.diff(np.flatnonzero(active))
    assert 0.7 < gaps.std() / gaps.mean() < 1.3
    # Each of the 6 DOF uniform in [-p, p]: bounded, filling the range, centred.
    draws = wrench[active]
    assert np.all(np.abs(draws) <= 1000.0)
    assert np.all(np.abs(draws).max(axis=0) > 950.0)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=120.0)
    np.testing.assert_allclose(draws.std(axis=0), 1000.0 / np.sqrt(3), rtol=0.15)
    # One control step each (duration_steps = 1).
    assert PerturbConfig().duration_steps == 1
    assert np.all(left <= 1)


def test_torque_scale_shrinks_only_the_torques() -> None:
    """The same draws with the torques at half and at none: the forces are unchanged."""
    full, _ = _perturb_process(1000.0, 20 * HZ, seed=5)
    half, _ = _perturb_process(1000.0, 20 * HZ, seed=5, torque_scale=0.5)
    none, _ = _perturb_process(1000.0, 20 * HZ, seed=5, torque_scale=0.0)
    assert np.any(full[:, 3:] != 0)
    np.testing.assert_array_equal(half[:, :3], full[:, :3])
    np.testing.assert_array_equal(none[:, :3], full[:, :3])
    np.testing.assert_allclose(half[:, 3:], 0.5 * full[:, 3:], rtol=1e-6)
    np.testing.assert_array_equal(none[:, 3:], 0.0)


def test_no_perturbation_at_p_zero() -> None:
    wrench, _ = _perturb_process(0.0, 20 * HZ, seed=3)
    np.testing.assert_array_equal(wrench, 0.0)


def test_env_applies_the_perturbation_to_the_base(env, reset_at, rollout) -> None:
    """In the env at p = 1000 N with the guide off, the base wrench is exactly the impulse."""
    state = reset_at(jax.random.PRNGKey(4), make_levels(1, guide=0.0, perturb=1000.0))
    _, rec = rollout(state, n=10 * HZ)
    applied = rec["xfrc_base"]
    np.testing.assert_array_equal(applied, np.where(rec["perturb_left"][:, None] > 0,
                                                    rec["perturb_wrench"], 0.0))
    count = int(np.sum(np.any(applied != 0, axis=1)))
    assert 10 <= count <= 45  # Poisson, mean ~24.5 in 10 s
    assert np.abs(applied).max() <= 1000.0
    assert np.abs(applied).max() > 500.0
