"""Where the environment step time goes: each part timed alone on the same batch of states.

Parts (each vmapped over the batch and jitted on its own; median over `--repeats` of the
mean time of `--inner` back-to-back calls):
  env step       the whole control step through the training wrapper (depth off)
  physics        mjx.step x substeps (collision, constraints, solver, integration)
  collision      mjx.collision alone (the sole-sphere / heightfield contacts)
  constraint     mjx.make_constraint alone (contact rows of the solver)
  solver         mjx.solve alone (the Newton solver on those rows)
  depth image    one 48x48 depth image (ray march + mjx.ray on the robot's geoms), divided
                 by the image period (6 control steps at 20 Hz) for its per-step cost
  depth: terrain march, depth: robot rays
                 its two halves alone (the rays' origins and directions included in each)
  depth: respawn renders
                 the training wrapper's off-tick images for envs that respawned between
                 ticks (`depth.respawn_budget` of them gathered, rendered and scattered
                 back), per control step as if some env respawned on every off-tick step
                 (at thousands of envs with 600-900-step episodes, about 10 do per step)
  env step, depth on
                 the wrapper's control step with the camera on, timed over one image period
                 (6 steps: one batch-wide tick, 5 off-ticks) and divided by it; against the
                 env step (depth off) it is the camera's whole cost in the wrapper, which
                 the image and the respawn renders should account for
  policy         the policy network's forward pass (state MLP + depth CNN) per step
  PPO update     one minibatch gradient step (Brax's PPO loss, its gradient, clip + Adam)
                 on a minibatch of ppo.batch_size x ppo.unroll_length transitions with
                 depth images; per control step of the batch it is that time x
                 ppo.num_updates_per_batch x batch / (batch_size x unroll_length), since
                 every collected transition is seen num_updates_per_batch times
  ... [SETTING]  the policy and the PPO update again for each `--update-setting`: a set of
                 ppo.* overrides (space-separated), e.g. "ppo.network_dtype=bfloat16"
                 (the default's second setting), "ppo.cnn.strides=2,2,2 ppo.cnn.pool=none",
                 "ppo.batch_size=1024 ppo.num_minibatches=8"; per control step with that
                 setting's own minibatch size and updates per batch

The rest of a control step (observation, reward, guide, termination, auto-reset) is the env
step minus physics. The PPO figures use the default (GPU) PPO settings on every platform;
train_throughput.py measures the whole training loop.

    python benchmarks/profile_step.py --batch 64              # CPU
    python benchmarks/profile_step.py --batch 8192 --json out.json   # GPU
    python benchmarks/profile_step.py --update-setting "" --update-setting "ppo.cnn.pool=none"
    python benchmarks/profile_step.py --batch 8192 depth.march_samples=32   # an env setting
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from types import SimpleNamespace
from typing import Any, Callable, Iterator

import functools

import jax
import jax.numpy as jnp
import optax
from mujoco import mjx

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import throughput  # noqa: E402  (for its commit helper)


def _timed(fn: Callable, arg: Any, inner: int, repeats: int) -> tuple[float, float]:
    """(compile s, median seconds per call of fn): `inner` dispatches per timed repeat.

    Separate dispatches rather than one loop inside jit: in a loop XLA hoists a part whose
    inputs the loop does not change (collision on fixed positions) and times it once.
    """
    jitted = jax.jit(fn)
    t0 = time.perf_counter()
    jax.block_until_ready(jitted(arg))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            out = jitted(arg)
        jax.block_until_ready(out)
        times.append((time.perf_counter() - t0) / inner)
    return compile_s, statistics.median(times)


def _transitions(obs_size: dict, action_size: int, batch_size: int, unroll: int) -> Any:
    """A random PPO minibatch shaped like Brax's: [batch_size, unroll_length, ...]."""
    from brax.training import types

    keys = iter(jax.random.split(jax.random.PRNGKey(1), 2 * len(obs_size) + 2))
    lead = (batch_size, unroll)

    def observation() -> dict:
        return {k: (jax.random.uniform(next(keys), lead + v) if k.startswith("pixels/")
                    else jax.random.normal(next(keys), lead + v)) for k, v in obs_size.items()}

    raw = jax.random.normal(next(keys), lead + (action_size,))
    return types.Transition(
        observation=observation(), action=jnp.tanh(raw),
        reward=jax.random.normal(next(keys), lead), discount=jnp.ones(lead),
        next_observation=observation(),
        extras={"state_extras": {"truncation": jnp.zeros(lead)},
                "policy_extras": {"raw_action": raw, "log_prob": jnp.full(lead, -10.0),
                                  # the behaviour policy's (loc, scale) logits, for the KL
                                  "distribution_params": jnp.zeros(lead + (2 * action_size,))}})


def _network_parts(tcfg: Any, obs_size: dict, action_size: int) -> tuple:
    """(policy forward, one PPO minibatch update, its (params, optimiser state)) of a config."""
    from brax.training.agents.ppo import losses as ppo_losses

    from mjx_biped import training

    p = tcfg.ppo
    net = training.make_ppo_network(tcfg, obs_size, action_size)
    normalizer, policy_params, value_params = training._params_template(tcfg, obs_size,
                                                                         action_size)
    params = ppo_losses.PPONetworkParams(policy=policy_params, value=value_params)
    # The optimiser Brax's PPO builds from these settings: global-norm clip, then Adam.
    optimizer = optax.chain(optax.clip_by_global_norm(p.max_grad_norm),
                            optax.adam(p.learning_rate))
    loss = functools.partial(
        ppo_losses.compute_ppo_loss, ppo_network=net, entropy_cost=p.entropy_cost,
        discounting=p.discounting, reward_scaling=p.reward_scaling, gae_lambda=p.gae_lambda,
        clipping_epsilon=p.clipping_epsilon)

    def policy(o: dict) -> jax.Array:
        return net.policy_network.apply(normalizer, policy_params, o)

    def update(arg: tuple) -> tuple:
        params, opt_state, data = arg
        grads, _ = jax.grad(loss, has_aux=True)(params, normalizer, data,
                                                jax.random.PRNGKey(0))
        step, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, step), opt_state

    return policy, update, (params, optimizer.init(params))


DEFAULT_UPDATE_SETTINGS = ("", "ppo.network_dtype=bfloat16")


def update_overrides(setting: str) -> list[str]:
    """The TrainConfig overrides of one --update-setting (space-separated KEY=VALUE words)."""
    return setting.split()


def setting_label(setting: str) -> str:
    """How a setting's rows are named: nothing for the defaults, else the setting itself."""
    return f" [{setting}]" if setting.strip() else ""


class Later:
    """A row's argument made only when the row is reached, once."""

    def __init__(self, make: Callable[[], Any]):
        self._make, self._made, self._value = make, False, None

    def get(self) -> Any:
        if not self._made:
            self._value, self._made = self._make(), True
        return self._value


def profile(kind: str, batch: int, inner: int, repeats: int, warm_steps: int,
            update_inner: int = 2,
            update_settings: tuple[str, ...] | list[str] = DEFAULT_UPDATE_SETTINGS,
            env_overrides: tuple[str, ...] | list[str] = ()) -> Iterator[dict]:
    """The rows one by one, as each part is timed (the env step first: the others' shares
    are of it), so a caller can keep the rows done when a time limit cuts the run."""
    from mjx_biped import config as C
    from mjx_biped import make_env, wrappers

    env_cfg = C.with_overrides(C.EnvConfig(), list(env_overrides))
    env = make_env(kind, env_cfg)
    m = env.mjx_model
    wrapped = wrappers.wrap_for_training(
        make_env(kind, C.with_overrides(env_cfg, ["depth.enabled=false"])))
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), batch))
    zero = jnp.zeros((batch, env.action_size))
    # Walk a little (guide on, zero policy) so contacts and constraints are the usual ones.
    walk = jax.jit(lambda s: jax.lax.fori_loop(0, warm_steps, lambda _, x: wrapped.step(x, zero), s))
    state = jax.block_until_ready(walk(state))
    data = state.pipeline_state
    substeps = env.cfg.sim.substeps
    image_period = max(1, round(env.cfg.sim.control_hz / env.cfg.depth.rate_hz))

    from mjx_biped.config import TrainConfig

    obs_size = {k: tuple(v) for k, v in env.observation_size.items()}
    obs = {"state": jnp.zeros((batch,) + tuple(env.observation_size["state"])),
           "pixels/depth": jnp.zeros((batch,) + tuple(env.observation_size["pixels/depth"]))}

    def physics(d):
        return jax.vmap(lambda x: jax.lax.fori_loop(0, substeps, lambda _, y: mjx.step(m, y), x))(d)

    def collision(d):
        return jax.vmap(lambda x: mjx.collision(m, x))(d)

    def constraint(d):
        return jax.vmap(lambda x: mjx.make_constraint(m, x))(d)

    def solver(d):
        return jax.vmap(lambda x: mjx.solve(m, x))(d)

    def depth(d):
        return jax.vmap(env.render)(d)

    from mjx_biped import sensing

    def rays(d):  # env.depth_rays reads only the state's physics data
        return env.depth_rays(SimpleNamespace(pipeline_state=d))

    def depth_terrain(d):
        def one(x):
            origin, dirs = rays(x)
            return sensing.terrain_ray_distances(env.cfg.depth, env.tables.heights,
                                                 env.tables.cell, env.tables.origin, origin,
                                                 dirs, env.height_blocks)
        return jax.vmap(one)(d)

    def depth_robot(d):
        def one(x):
            origin, dirs = rays(x)
            return sensing.robot_ray_distances(m, x, origin, dirs, env.cfg.depth.robot_groups)
        return jax.vmap(one)(d)

    seeing = wrappers.wrap_for_training(env)  # the same env with its camera on
    # Its warm walk compiles the camera's step (44-57 s on an H200, throughput.py): made when its
    # rows come, so that a run cut short by its limit still has every row before them.
    seen = Later(lambda: jax.block_until_ready(jax.jit(lambda s: jax.lax.fori_loop(
        0, warm_steps, lambda _, x: seeing.step(x, zero), s))(
            jax.jit(seeing.reset)(jax.random.split(jax.random.PRNGKey(0), batch)))))
    everyone = jnp.ones((batch,), bool)  # the budget's worth of envs respawned

    def period(s):  # one image period of wrapper steps: a tick and its off-ticks
        return jax.lax.fori_loop(0, image_period, lambda _, x: seeing.step(x, zero), s)

    parts = [
        ("env step", lambda s: wrapped.step(s, zero), state, 1.0),
        ("physics", physics, data, 1.0),
        ("collision", collision, data, float(substeps)),
        ("constraint", constraint, data, float(substeps)),
        ("solver", solver, data, float(substeps)),
        ("depth image", depth, data, 1.0 / image_period),
        ("depth: terrain march", depth_terrain, data, 1.0 / image_period),
        ("depth: robot rays", depth_robot, data, 1.0 / image_period),
        ("depth: respawn renders", lambda s: seeing._render_respawned(s, everyone), seen,
         (image_period - 1) / image_period),
        ("env step, depth on", period, seen, 1.0 / image_period),
    ]
    for setting in update_settings:
        tcfg = C.with_overrides(TrainConfig(), update_overrides(setting))
        policy, update, update_arg = _network_parts(tcfg, obs_size, env.action_size)
        p = tcfg.ppo
        transitions = _transitions(obs_size, env.action_size, p.batch_size, p.unroll_length)
        # Every collected transition is seen num_updates_per_batch times, in minibatches of
        # batch_size x unroll_length.
        update_per_step = p.num_updates_per_batch * batch / (p.batch_size * p.unroll_length)
        label = setting_label(setting)
        parts += [("policy" + label, policy, obs, 1.0, inner),
                  ("PPO update" + label, update, (*update_arg, transitions), update_per_step,
                   update_inner)]
    step_ms = None
    for name, fn, arg, per_step, *calls in parts:
        arg = arg.get() if isinstance(arg, Later) else arg
        compile_s, sec = _timed(fn, arg, calls[0] if calls else inner, repeats)
        ms = 1e3 * sec * per_step
        step_ms = ms if step_ms is None else step_ms
        yield {"part": name, "batch": batch, "compile_s": compile_s, "ms_per_call": 1e3 * sec,
               "calls_per_control_step": per_step, "ms_per_control_step": ms,
               "share_of_env_step": ms / step_ms}


def build_parser() -> argparse.ArgumentParser:
    """The command line; bad values are one-line errors (exit code 2) before anything compiles."""
    from mjx_biped import evaluation, terrain

    positive = evaluation.arg_positive_int
    p = evaluation.argument_parser(prog="profile_step.py", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=positive, nargs="+", default=[64])
    p.add_argument("--terrain", choices=terrain.TERRAINS, default="stairs")
    p.add_argument("--inner", type=positive, default=10, help="calls per timed loop")
    p.add_argument("--update-inner", type=positive, default=2,
                   help="calls per timed loop of the PPO update (each call is long)")
    p.add_argument("--repeats", type=positive, default=3)
    p.add_argument("--warm-steps", type=evaluation.arg_seed, default=60,
                   help="control steps walked first (an integer >= 0)")
    p.add_argument("--update-setting", action="append", default=None, metavar="OVERRIDES",
                   help="ppo.* overrides (space-separated) for one more policy + PPO "
                        "update row; repeatable; \"\" is the defaults (default: \"\" and "
                        "\"ppo.network_dtype=bfloat16\")")
    p.add_argument("--json", help="write the rows as JSON here")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="EnvConfig overrides for the env and its depth image, e.g. "
                        "depth.march_samples=32 sim.solver_iterations=2")
    return p


def main(argv: list[str] | None = None) -> int:
    from mjx_biped import training

    parser = build_parser()
    args = parser.parse_args(argv)
    settings = args.update_setting if args.update_setting is not None else list(
        DEFAULT_UPDATE_SETTINGS)
    for setting in settings:  # every setting checked before anything compiles
        others = [w for w in update_overrides(setting) if not w.startswith("ppo.")]
        if others:  # the env (and its batch of states) is the same for every setting
            parser.error(f"--update-setting {setting!r}: only ppo.* keys vary the networks "
                         f"and the update, got {' '.join(others)}")
        try:
            training.resolve_config(args.terrain, update_overrides(setting), on_cpu=False)
        except training.UsageError as e:
            parser.error(f"--update-setting {setting!r}: {e}")
    from mjx_biped import config as C

    try:
        C.with_overrides(C.EnvConfig(), args.overrides)
    except ValueError as e:
        parser.error(str(e))
    meta = throughput.run_meta()
    print(json.dumps(meta), flush=True)
    rows = []
    for batch in args.batch:
        for r in profile(args.terrain, batch, args.inner, args.repeats, args.warm_steps,
                         args.update_inner, settings, args.overrides):
            print(f"{r['part']:>22} batch {batch:>6}: {r['ms_per_control_step']:9.3f} ms per "
                  f"control step ({100 * r['share_of_env_step']:5.1f}% of the env step; "
                  f"compile {r['compile_s']:.1f} s)", flush=True)
            rows.append(r)
            if args.json:  # after every row: a run cut off by its limit keeps what it timed
                throughput.write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
