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
  policy         the policy network's forward pass (state MLP + depth CNN) per step

The rest of a control step (observation, reward, guide, termination, auto-reset) is the env
step minus physics. PPO's update cost is training throughput (train_throughput.py) against
the env step: not a part that can be run alone without Brax's training loop.

    python benchmarks/profile_step.py --batch 64              # CPU
    python benchmarks/profile_step.py --batch 8192 --json out.json   # GPU
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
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


def profile(kind: str, batch: int, inner: int, repeats: int, warm_steps: int) -> list[dict]:
    from mjx_biped import config as C
    from mjx_biped import make_env, wrappers

    env = make_env(kind, C.EnvConfig())
    m = env.mjx_model
    wrapped = wrappers.wrap_for_training(
        make_env(kind, C.with_overrides(C.EnvConfig(), ["depth.enabled=false"])))
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), batch))
    zero = jnp.zeros((batch, env.action_size))
    # Walk a little (guide on, zero policy) so contacts and constraints are the usual ones.
    walk = jax.jit(lambda s: jax.lax.fori_loop(0, warm_steps, lambda _, x: wrapped.step(x, zero), s))
    state = jax.block_until_ready(walk(state))
    data = state.pipeline_state
    substeps = env.cfg.sim.substeps
    image_period = max(1, round(env.cfg.sim.control_hz / env.cfg.depth.rate_hz))

    from mjx_biped import training
    from mjx_biped.config import TrainConfig

    tcfg = TrainConfig()
    obs_size = {k: tuple(v) for k, v in env.observation_size.items()}
    net = training.make_ppo_network(tcfg, obs_size, env.action_size)
    normalizer, params, _ = training._params_template(tcfg, obs_size, env.action_size)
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

    def policy(o):
        return net.policy_network.apply(normalizer, params, o)

    parts = [
        ("env step", lambda s: wrapped.step(s, zero), state, 1.0),
        ("physics", physics, data, 1.0),
        ("collision", collision, data, float(substeps)),
        ("constraint", constraint, data, float(substeps)),
        ("solver", solver, data, float(substeps)),
        ("depth image", depth, data, 1.0 / image_period),
        ("policy", policy, obs, 1.0),
    ]
    rows = []
    for name, fn, arg, per_step in parts:
        compile_s, sec = _timed(fn, arg, inner, repeats)
        rows.append({"part": name, "batch": batch, "compile_s": compile_s,
                     "ms_per_call": 1e3 * sec, "calls_per_control_step": per_step,
                     "ms_per_control_step": 1e3 * sec * per_step})
    step_ms = rows[0]["ms_per_control_step"]
    for r in rows:
        r["share_of_env_step"] = r["ms_per_control_step"] / step_ms
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, nargs="+", default=[64])
    p.add_argument("--terrain", default="stairs")
    p.add_argument("--inner", type=int, default=10, help="calls per timed loop")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warm-steps", type=int, default=60, help="control steps walked first")
    p.add_argument("--json", help="write the rows as JSON here")
    args = p.parse_args(argv)
    meta = throughput.run_meta()
    print(json.dumps(meta), flush=True)
    rows = []
    for batch in args.batch:
        group = profile(args.terrain, batch, args.inner, args.repeats, args.warm_steps)
        for r in group:
            print(f"{r['part']:>12} batch {batch:>6}: {r['ms_per_control_step']:9.3f} ms per "
                  f"control step ({100 * r['share_of_env_step']:5.1f}% of the env step; "
                  f"compile {r['compile_s']:.1f} s)", flush=True)
        rows += group
        if args.json:
            throughput.write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
