"""The asymmetric critic (EnvConfig.critic_levels): the value network sees the curriculum levels.

The env's wiring first (obs["privileged_state"] is the policy's state with the levels
appended, at reset and after steps, and absent by default), then the networks (the value
reads the privileged key with its level tail raw, the policy never reads it), then the
checkpoint template a run saves and loads with. (test_training.py: a run started from a
checkpoint without it needs init.value=false, and then gets the checkpoint's policy and a
widened normaliser.)
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs
from conftest import make_levels

from mjx_biped import curriculum, networks, training
from mjx_biped.config import PPOConfig, TrainConfig
from mjx_biped.env import OBS_DEPTH, OBS_PRIVILEGED, OBS_STATE, BipedEnv

N_LEVELS = len(curriculum.LEVEL_FEATURES)


@pytest.fixture(scope="module")
def critic_env(env):
    """The shared env's tiles, blind, with the critic's levels on."""
    cfg = dataclasses.replace(env.cfg, critic_levels=True,
                              depth=dataclasses.replace(env.cfg.depth, enabled=False))
    return BipedEnv(cfg, env.grid)


def test_levels_follow_the_state_at_reset_and_after_steps(critic_env, env) -> None:
    levels = make_levels(difficulty=2, guide=0.4225, perturb=240.0, stage=2)
    s0 = jax.jit(lambda k: critic_env.reset_at(k, levels))(jax.random.PRNGKey(2))
    c = critic_env.cfg.curriculum
    expected = np.array([0.4225, 2 / c.max_difficulty, 240.0 / c.perturb_end], np.float32)
    assert critic_env.observation_size == {OBS_STATE: (51,), OBS_PRIVILEGED: (51 + N_LEVELS,)}
    for s in (s0, jax.jit(lambda s: critic_env.step(s, jnp.zeros(12)))(s0)):
        priv = np.asarray(s.obs[OBS_PRIVILEGED])
        np.testing.assert_array_equal(priv[:51], np.asarray(s.obs[OBS_STATE]))
        np.testing.assert_allclose(priv[51:], expected, rtol=1e-6)
    # Off by default, and the depth image stays beside the state when the camera is on.
    assert OBS_PRIVILEGED not in env.observation_size and OBS_DEPTH in env.observation_size


def test_level_features_are_of_order_one() -> None:
    cfg = TrainConfig().env
    got = curriculum.level_features(make_levels(difficulty=10, guide=1.0, perturb=1000.0), cfg)
    np.testing.assert_allclose(np.asarray(got), [1.0, 1.0, 1.0])
    assert curriculum.LEVEL_FEATURES == ("guide", "difficulty", "perturb")


@pytest.mark.parametrize("pixels", [False, True])
def test_value_reads_the_levels_raw_and_the_policy_never(pixels: bool) -> None:
    """With a normaliser far from identity (mean 0.5, std 2), the value equals that of the
    state part normalised by hand and the level tail as it is; changing the levels changes
    the value and leaves the policy's output alone."""
    size = {OBS_STATE: (51,), OBS_PRIVILEGED: (51 + N_LEVELS,)}
    extra = {}
    if pixels:
        size[OBS_DEPTH] = (48, 48, 1)
        extra = {OBS_DEPTH: jnp.full((3, 48, 48, 1), 0.5)}
    net = networks.network_factory(PPOConfig(policy_hidden=(8,), value_hidden=(8,)))(
        size, 12, preprocess_observations_fn=running_statistics.normalize)
    p = net.policy_network.init(jax.random.PRNGKey(0))
    v = net.value_network.init(jax.random.PRNGKey(1))
    stats = {k: specs.Array(size[k], jnp.float32) for k in (OBS_STATE, OBS_PRIVILEGED)}
    identity = running_statistics.init_state(stats)
    shifted = identity.replace(
        mean=jax.tree_util.tree_map(lambda m: m + 0.5, identity.mean),
        std=jax.tree_util.tree_map(lambda s: s * 2.0, identity.std))
    state = jax.random.normal(jax.random.PRNGKey(3), (3, 51))
    levels = jnp.array([[1.0, 0.3, 0.05], [0.65, 1.0, 0.05], [0.0, 1.0, 0.6]])
    obs = {OBS_STATE: state, OBS_PRIVILEGED: jnp.concatenate([state, levels], -1), **extra}
    by_hand = {**obs, OBS_PRIVILEGED: jnp.concatenate([(state - 0.5) / 2.0, levels], -1)}
    np.testing.assert_allclose(net.value_network.apply(shifted, v, obs),
                               net.value_network.apply(identity, v, by_hand), rtol=1e-5)
    other = {**obs, OBS_PRIVILEGED: jnp.concatenate([state, levels[::-1]], -1)}
    assert float(jnp.max(jnp.abs(net.value_network.apply(shifted, v, other)
                                 - net.value_network.apply(shifted, v, obs)))) > 1e-6
    np.testing.assert_array_equal(net.policy_network.apply(shifted, p, other),
                                  net.policy_network.apply(shifted, p, obs))


def test_checkpoint_template_has_the_wider_critic() -> None:
    cfg = training.resolve_config("flat", ["env.critic_levels=true", "env.depth.enabled=false",
                                           "ppo.value_hidden=8", "ppo.policy_hidden=8"],
                                  on_cpu=False)
    sizes = {OBS_STATE: (51,), OBS_PRIVILEGED: (51 + N_LEVELS,)}
    norm, policy, value = training._params_template(cfg, sizes, 12)
    assert set(norm.mean) == {OBS_STATE, OBS_PRIVILEGED}
    widths = lambda params: [x.shape[0] for path, x in  # noqa: E731
                             jax.tree_util.tree_flatten_with_path(params)[0] if x.ndim == 2]
    assert widths(policy)[0] == 51 and widths(value)[0] == 51 + N_LEVELS
