"""The optional path command (EnvConfig.path_obs): centreline points ahead in the heading frame.

Pure geometry first (paths.point_at, sensing.path_ahead on hand-made polylines), then the
env's wiring: with lookaheads set the state is the same 51 numbers plus the command, at
reset and after guided steps, and bad lookaheads are one-line usage errors.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import make_levels

from mjx_biped import paths, sensing
from mjx_biped.config import PathObsConfig
from mjx_biped.env import OBS_STATE, BipedEnv

LOOKAHEAD = (0.0, 0.5, 1.0)

# An L: 1 m along +x, then 1 m along +y, padded by repeating the last point (as the grid does).
L_PATH = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
L_CUM = jnp.array([0.0, 1.0, 2.0, 2.0, 2.0])


@pytest.mark.parametrize("s, point", [
    (0.0, (0.0, 0.0)), (0.25, (0.25, 0.0)), (1.0, (1.0, 0.0)), (1.5, (1.0, 0.5)),
    (2.0, (1.0, 1.0)),
    (-0.3, (0.0, 0.0)),  # before the start: clamped
    (7.0, (1.0, 6.0)),  # past the end: on along the last real segment (+y), not the padding
])
def test_point_at_walks_the_polyline(s: float, point: tuple[float, float]) -> None:
    np.testing.assert_allclose(paths.point_at(L_PATH, L_CUM, jnp.float32(s)), point, atol=1e-6)


def test_point_at_takes_a_batch_of_distances() -> None:
    got = paths.point_at(L_PATH, L_CUM, jnp.array([0.5, 1.25, 3.0]))
    np.testing.assert_allclose(got, [[0.5, 0.0], [1.0, 0.25], [1.0, 2.0]], atol=1e-6)


def test_path_ahead_does_not_collapse_at_the_end() -> None:
    """At the end of the L, heading +y, the points ahead stay 0.5 and 1 m ahead."""
    got = sensing.path_ahead(L_PATH, L_CUM, jnp.float32(2.0), jnp.array([1.0, 1.0]),
                             jnp.float32(np.pi / 2), jnp.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(got, [0.0, 0.0, 0.5, 0.0, 1.0, 0.0], atol=1e-6)


def test_path_ahead_is_in_the_heading_frame() -> None:
    """A path along world +y, the base 0.2 m to its right (x = +0.2) facing +y: the points
    ahead lie straight in front (heading-frame x) and 0.2 m to the left (+y)."""
    path = jnp.array([[0.0, 0.0], [0.0, 5.0]])
    cum = jnp.array([0.0, 5.0])
    got = sensing.path_ahead(path, cum, jnp.float32(1.0), jnp.array([0.2, 1.0]),
                             jnp.float32(np.pi / 2), jnp.array([0.0, 1.0]))
    np.testing.assert_allclose(got, [0.0, 0.2, 1.0, 0.2], atol=1e-6)


def test_path_ahead_shows_the_bend() -> None:
    """On the L's first leg, heading +x: 1.5 m past the start the point is 0.5 m to the left."""
    got = sensing.path_ahead(L_PATH, L_CUM, jnp.float32(0.5), jnp.array([0.5, 0.0]),
                             jnp.float32(0.0), jnp.array([0.0, 1.0]))
    np.testing.assert_allclose(got, [0.0, 0.0, 0.5, 0.5], atol=1e-6)


@pytest.fixture(scope="module")
def blind_pair(env):
    """The shared env's tiles, blind, without and with the path command."""
    blind = dataclasses.replace(env.cfg, depth=dataclasses.replace(env.cfg.depth, enabled=False))
    plain = BipedEnv(blind, env.grid)
    cmd = BipedEnv(dataclasses.replace(blind, path_obs=PathObsConfig(lookahead=LOOKAHEAD)),
                   env.grid)
    return plain, cmd


def _expected_command(env: BipedEnv, state) -> np.ndarray:
    """The command recomputed from the state's pose and progress (the env's own tables)."""
    info = state.info["env"]
    pos, _, rpy = sensing.base_pose(state.pipeline_state, env.robot)
    return np.asarray(sensing.path_ahead(
        env.tables.path[info.row, info.variant], env.tables.path_cum[info.row, info.variant],
        info.progress, pos[:2], rpy[2], jnp.asarray(LOOKAHEAD)))


def test_command_follows_the_51_numbers(blind_pair) -> None:
    plain, cmd = blind_pair
    levels = make_levels(difficulty=2)
    key = jax.random.PRNGKey(3)
    a = jax.jit(lambda k: plain.reset_at(k, levels))(key)
    b = jax.jit(lambda k: cmd.reset_at(k, levels))(key)
    assert cmd.observation_size == {OBS_STATE: (51 + 2 * len(LOOKAHEAD),)}
    assert plain.observation_size == {OBS_STATE: (51,)}
    np.testing.assert_array_equal(b.obs[OBS_STATE][:51], a.obs[OBS_STATE])
    got = np.asarray(b.obs[OBS_STATE][51:])
    np.testing.assert_allclose(got, _expected_command(cmd, b), atol=1e-5)
    # At the spawn (on the run-up's straight) the points lie ahead, off to the side by no more
    # than the random start's offset and turn (spawn_lateral, spawn_yaw) make them.
    ahead = np.asarray(LOOKAHEAD)
    np.testing.assert_allclose(got.reshape(-1, 2)[:, 0], ahead, atol=0.05)
    side = cmd.cfg.spawn_lateral + ahead * np.sin(cmd.cfg.spawn_yaw)
    assert np.all(np.abs(got.reshape(-1, 2)[:, 1]) <= side + 0.05)


def test_command_tracks_the_robot_while_it_walks(blind_pair) -> None:
    """After 1.5 s of guided walking the command is recomputed from the new pose each step."""
    _, cmd = blind_pair
    levels = make_levels(difficulty=2, guide=1.0)

    @jax.jit
    def walk(key):
        s0 = cmd.reset_at(key, levels)
        return jax.lax.fori_loop(0, 180, lambda _, s: cmd.step(s, jnp.zeros(12)), s0)

    s = walk(jax.random.PRNGKey(1))
    assert float(s.done) == 0.0 and float(s.info["env"].progress) > 1.0
    np.testing.assert_allclose(np.asarray(s.obs[OBS_STATE][51:]), _expected_command(cmd, s),
                               atol=1e-5)


@pytest.mark.parametrize("value", ["(-0.5)", "(0.5,11)", "(nan)"])
def test_bad_lookahead_is_a_one_line_usage_error(value: str) -> None:
    from mjx_biped.training import UsageError, resolve_config
    with pytest.raises(UsageError, match=r"path_obs.lookahead must be distances in 0..10 m"):
        resolve_config("flat", [f"env.path_obs.lookahead={value}"], on_cpu=False)


def test_cpu_profile_turns_the_command_on() -> None:
    from mjx_biped.training import resolve_config
    assert resolve_config("flat", on_cpu=True).env.path_obs.lookahead == LOOKAHEAD
    assert resolve_config("flat", on_cpu=False).env.path_obs.lookahead == ()
    off = resolve_config("flat", ["env.path_obs.lookahead=()"], on_cpu=True)
    assert off.env.path_obs.lookahead == ()
