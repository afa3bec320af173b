"""Batched training wrapper with our own auto-reset.

Brax's and MuJoCo Playground's auto-reset wrappers restore a cached first state, so a done
env would come back on its old terrain tile at its old curriculum level. Here a done env is
respawned by `BipedEnv.reset_at` with its *current* levels, on a freshly drawn tile.

The wrapper also keeps the per-episode metric sums that Brax PPO's training-metrics logger
reads (`info["episode_metrics"]`, `info["episode_done"]`); the raw env supplies
`info["truncation"]`.

Several devices: Brax PPO pmaps the wrapped env over its local devices (axis "i"), each
device holding `num_envs / devices` envs. Given that `axis_name`, the wrapper treats the
batch as one across devices: restored levels are the whole batch's, split by device index;
the levels report gathers every device's envs; and the global curriculum mode updates from
the whole batch, so every device holds the same shared levels.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from mjx_biped import curriculum
from mjx_biped.config import EnvConfig
from mjx_biped.env import BipedEnv

LEVELS_CLOCK = "levels_clock"  # info key: batch steps since reset, for the levels report


def _gather(tree: Any, axis_name: str | None) -> Any:
    """Every device's batch, concatenated in device order (identity without an axis)."""
    if axis_name is None:
        return tree
    return jax.tree_util.tree_map(lambda x: jax.lax.all_gather(x, axis_name, tiled=True), tree)


def _shard(tree: Any, n: int, axis_name: str | None) -> Any:
    """This device's `n` rows of a whole-batch pytree (the inverse of `_gather`)."""
    if axis_name is None:
        return tree
    start = jax.lax.axis_index(axis_name) * n
    return jax.tree_util.tree_map(lambda x: jax.lax.dynamic_slice_in_dim(x, start, n), tree)


def update_global_over_devices(cfg: EnvConfig, levels: curriculum.Levels, ended: jax.Array,
                               success: jax.Array, axis_name: str | None = None
                               ) -> curriculum.Levels:
    """The global-mode curriculum update of one device's batch, over the whole batch.

    Under pmap each device would otherwise count only its own envs towards
    `global_fraction` and could advance while the others do not, splitting the "one set of
    levels" into one per device. Gathering the (small) levels and episode outcomes of all
    devices every step and taking this device's rows of the whole-batch update keeps the
    levels identical everywhere and the rule exactly the single-device one; a pmean of the
    fraction alone would do for the advance, but the continuous decay's fraction and the
    per-env streaks make the gather the simpler exact choice. Its cost (one all-gather of
    7 numbers per env per step) is paid by the global-mode ablation only.
    """
    n = ended.shape[0]
    full = curriculum.update_global(cfg, _gather(levels, axis_name), _gather(ended, axis_name),
                                    _gather(success, axis_name))
    return _shard(full, n, axis_name)


def update_rejoin_over_devices(cfg: EnvConfig, levels: curriculum.Levels, ended: jax.Array,
                               success: jax.Array, axis_name: str | None = None
                               ) -> curriculum.Levels:
    """The per-env update of the envs whose episode ended, then curriculum.rejoin
    (guide_rejoin_gap) against the median guide level of the whole batch: every device
    gathers the stage-2 guide levels (two numbers per env per step, paid only with the
    option on), so each takes the same median as one device holding the whole batch."""
    updated = jax.vmap(lambda lv, s: curriculum.update(cfg, lv, s))(levels, success)
    levels = _select(ended, updated, levels)
    guide, stage = _gather((levels.guide, levels.stage), axis_name)
    median = curriculum.median_guide_rung(cfg, guide, stage)
    return curriculum.rejoin(cfg, levels, ended, median)


def _select(done: jax.Array, fresh: Any, old: Any) -> Any:
    """Per-env choice between two batched pytrees."""
    def pick(a: jax.Array, b: jax.Array) -> jax.Array:
        mask = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
        return jnp.where(mask, a, b)
    return jax.tree_util.tree_map(pick, fresh, old)


class AutoResetEnv(Env):
    """vmap over a batch of BipedEnvs, respawning done envs at their current levels.

    `initial_levels` (batched `curriculum.Levels`, e.g. restored from a checkpoint) replaces
    the config's starting levels on `reset`. `on_levels(levels)` is called on the host with
    the batch's levels every `report_every` steps (for logging and checkpointing: Brax PPO
    never hands the env state back to its caller).

    `axis_name`: the pmap axis the wrapper runs under (Brax PPO's "i"), or None for one
    device. With it, `initial_levels` holds the whole batch (all devices, device-major),
    `on_levels` receives the whole batch, once per report (from the device at axis index 0,
    which is on process 0 in a multi-process run), and the global curriculum mode is shared
    by all devices.
    """

    def __init__(self, env: BipedEnv, initial_levels: curriculum.Levels | None = None,
                 on_levels: Callable[[curriculum.Levels], None] | None = None,
                 report_every: int = 0, axis_name: str | None = None):
        self.env = env
        self.initial_levels = initial_levels
        self.on_levels = on_levels
        self.report_every = report_every
        self.axis_name = axis_name

    @property
    def observation_size(self) -> Any:
        """Per-env observation shapes."""
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        """Per-env action size."""
        return self.env.action_size

    @property
    def backend(self) -> str:
        """Physics backend name."""
        return self.env.backend

    @property
    def unwrapped(self) -> BipedEnv:
        """The raw environment."""
        return self.env

    def reset(self, rng: jax.Array) -> State:
        """Reset a batch: `rng` is (envs on this device, 2)."""
        if self.initial_levels is not None:
            n = rng.shape[0]
            devices = 1 if self.axis_name is None else jax.lax.psum(1, self.axis_name)
            have = self.initial_levels.difficulty.shape[0]
            if have != n * devices:
                where = "" if devices == 1 else f" ({devices} devices x {n})"
                raise ValueError(f"restored curriculum levels are for {have} envs, the batch has "
                                 f"{n * devices}{where}")
            levels = jax.tree_util.tree_map(jnp.asarray, self.initial_levels)
            return self.reset_at(rng, _shard(levels, n, self.axis_name))
        state = jax.vmap(self.env.reset)(rng)
        return self._with_episode_info(state)

    def reset_at(self, rng: jax.Array, levels: Any) -> State:
        """Reset a batch at given per-env levels (used to resume a curriculum)."""
        state = jax.vmap(self.env.reset_at)(rng, levels)
        return self._with_episode_info(state)

    def _with_episode_info(self, state: State) -> State:
        batch = state.reward.shape
        episode = {name: jnp.zeros(batch) for name in state.metrics}
        episode["sum_reward"] = jnp.zeros(batch)
        episode["length"] = jnp.zeros(batch)
        info = {**state.info, "episode_metrics": episode, "episode_done": jnp.zeros(batch),
                LEVELS_CLOCK: jnp.zeros(batch, jnp.int32)}
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """Step the batch; envs that finished come back respawned, keeping done/reward."""
        nstate = jax.vmap(lambda s, a: self.env.step(s, a, render=False))(state, action)
        done = nstate.done > 0

        # Episode sums restart after an env was done on the previous step.
        prev_done = state.info["episode_done"]
        episode = {}
        for name, total in state.info["episode_metrics"].items():
            if name == "sum_reward":
                increment = nstate.reward
            elif name == "length":
                increment = jnp.ones_like(nstate.reward)
            else:
                increment = nstate.metrics[name]
            episode[name] = total * (1.0 - prev_done) + increment

        if self.env.cfg.curriculum.mode == "global":
            # One set of levels for all: every env takes the shared update now (its tile
            # stays until its own episode ends); respawn then uses them as they are.
            levels = update_global_over_devices(self.env.cfg, nstate.info["env"].levels, done,
                                                nstate.metrics["success"] > 0, self.axis_name)
            nstate = nstate.replace(info={**nstate.info,
                                          "env": nstate.info["env"].replace(levels=levels)})
        rejoin = (self.env.cfg.curriculum.mode == "per_env"
                  and self.env.cfg.curriculum.guide_rejoin_gap > 0)
        if rejoin:
            # The rejoin rule needs the whole batch's levels, which one env's respawn does
            # not see: update here (done envs only) and let respawn take them as they are.
            levels = update_rejoin_over_devices(self.env.cfg, nstate.info["env"].levels, done,
                                                nstate.metrics["success"] > 0, self.axis_name)
            nstate = nstate.replace(info={**nstate.info,
                                          "env": nstate.info["env"].replace(levels=levels)})
        fresh = jax.vmap(lambda s: self.env.respawn(s, render=False,
                                                    update_levels=not rejoin))(nstate)
        pipeline_state = _select(done, fresh.pipeline_state, nstate.pipeline_state)
        obs = _select(done, fresh.obs, nstate.obs)
        env_info = _select(done, fresh.info["env"], nstate.info["env"])
        clock = state.info[LEVELS_CLOCK] + 1
        info = {**nstate.info, "env": env_info, "episode_metrics": episode,
                "episode_done": done.astype(jnp.float32), LEVELS_CLOCK: clock}
        if self.on_levels is not None and self.report_every > 0:
            # Every device steps in lockstep, so all take this branch together (the gather
            # inside it is a collective); one device then reports the whole batch.
            jax.lax.cond(clock[0] % self.report_every == 0, self._report_levels,
                         lambda lv: None, env_info.levels)
        out = nstate.replace(pipeline_state=pipeline_state, obs=obs, info=info)
        if self.env.cfg.depth.enabled:
            # Off-tick, render only if some env respawned (the budgeted gather still costs
            # `respawn_budget` images, the whole batch when it is small); with a budget of
            # 0 never: respawned envs wait for the next tick.
            if self.env.cfg.depth.respawn_budget > 0:
                off_tick = lambda st: jax.lax.cond(  # noqa: E731
                    jnp.any(done), lambda x: self._render_respawned(x, done), lambda x: x, st)
            else:
                off_tick = lambda st: st  # noqa: E731
            out = jax.lax.cond(clock[0] % self.env.depth_every == 0, self._render_all,
                               off_tick, out)
        return out

    def _report_levels(self, levels: curriculum.Levels) -> None:
        levels = _gather(levels, self.axis_name)
        if self.axis_name is None:
            jax.debug.callback(self.on_levels, levels)
        else:
            jax.lax.cond(jax.lax.axis_index(self.axis_name) == 0,
                         lambda lv: jax.debug.callback(self.on_levels, lv), lambda lv: None,
                         levels)

    # Depth images on a batch-wide 20 Hz clock: every env is rendered on the same steps, and
    # lax.cond at this (unbatched) level skips the ray casts on the steps in between, which a
    # per-env schedule under vmap cannot. Envs that respawn between ticks would otherwise see
    # their old terrain: up to `respawn_budget` of them are rendered on the step they respawn.
    def _render_all(self, state: State) -> State:
        images = jax.vmap(self.env.render)(state.pipeline_state)
        return jax.vmap(self.env.with_depth)(state, images)

    def _render_respawned(self, state: State, done: jax.Array) -> State:
        n = done.shape[0]
        budget = min(self.env.cfg.depth.respawn_budget, n)
        (idx,) = jnp.nonzero(done, size=budget, fill_value=n)
        valid = idx < n
        safe = jnp.where(valid, idx, 0)
        picked = jax.tree_util.tree_map(lambda x: x[safe], state.pipeline_state)
        images = jax.vmap(self.env.render)(picked)
        current = state.info["env"].depth
        target = jnp.where(valid, safe, n)  # out-of-range rows are dropped by the scatter
        depth = current.at[target].set(images, mode="drop")
        return jax.vmap(self.env.with_depth)(state, depth)


def wrap_for_training(env: BipedEnv, episode_length: int | None = None, action_repeat: int = 1,
                      randomization_fn: Callable | None = None, **kwargs: Any) -> AutoResetEnv:
    """The `wrap_env_fn` for brax.training.agents.ppo.train.

    Extra keyword arguments go to AutoResetEnv (bind them with functools.partial).
    The env keeps its own time limit (config.termination.time_limit), so `episode_length`
    from PPO only sets how long Brax's evaluator runs. Action repeat and domain randomisation
    are not supported: the control rate is fixed at the paper's 120 Hz.
    """
    del episode_length
    if action_repeat != 1:
        raise ValueError(f"action_repeat must be 1 (control is fixed at 120 Hz), got {action_repeat}")
    if randomization_fn is not None:
        raise ValueError("randomization_fn is not supported by BipedEnv")
    return AutoResetEnv(env, **kwargs)
