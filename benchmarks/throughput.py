"""Environment throughput: control steps per second (summed over envs) and compile time.

Times our BipedEnv (raw vmapped step, and through the auto-reset training wrapper) and, in
the same process, Brax's own MJX humanoid at the same batch sizes, and prints the ratios
ours / humanoid per control step and per physics substep.

    python benchmarks/throughput.py                      # CPU: 1, 16, 64 envs
    python benchmarks/throughput.py --batch 1024 4096 8192 --json out.json   # GPU

Each figure is the median of `--repeats` timed rollouts of `--steps` control steps inside
one jitted lax.scan, after two warm-up calls; compile time is the first call's wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import shlex
import statistics
import sys
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp


def _rollout_fn(step: Callable, n_steps: int, action_size: int, batch: int, random: bool):
    """A jitted scan of `n_steps` batched steps with zero or uniform random actions."""

    def body(carry, _):
        state, key = carry
        key, k = jax.random.split(key)
        if random:
            action = jax.random.uniform(k, (batch, action_size), minval=-1.0, maxval=1.0)
        else:
            action = jnp.zeros((batch, action_size))
        return (step(state, action), key), ()

    @jax.jit
    def run(state, key):
        (state, key), _ = jax.lax.scan(body, (state, key), (), length=n_steps)
        return state

    return run


def _time(run: Callable, state: Any, repeats: int) -> tuple[float, list[float], Any]:
    """Compile time (first call), then `repeats` timed calls.

    A second, untimed call comes between them: a rollout's output state can differ from the
    reset state in weak types alone (Brax's humanoid returns `done` and a metric as weakly
    typed floats after a step but not after reset), and jit then compiles again for the new
    input types. Without it the first timed repeat paid that second compile (13 s against
    0.38 s on an H100)."""
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    state = run(state, key)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    state = run(state, jax.random.PRNGKey(repeats + 1))
    jax.block_until_ready(state)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state = run(state, jax.random.PRNGKey(i + 1))
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    return compile_s, times, state


def bench_ours(kind: str, batch: int, n_steps: int, repeats: int, random: bool,
               wrapped: bool, overrides: list[str], depth: bool) -> dict:
    """Our env on `kind`, `batch` envs, with or without the 20 Hz depth camera."""
    from mjx_biped import config as C
    from mjx_biped import make_env, wrappers

    cfg = C.with_overrides(C.EnvConfig(), overrides + [f"depth.enabled={depth}"])
    env = make_env(kind, cfg)
    if wrapped:
        benv = wrappers.wrap_for_training(env)
        step, reset = benv.step, benv.reset
    else:
        step, reset = jax.vmap(env.step), jax.vmap(env.reset)
    state = jax.jit(reset)(jax.random.split(jax.random.PRNGKey(0), batch))
    run = _rollout_fn(step, n_steps, env.action_size, batch, random)
    compile_s, times, state = _time(run, state, repeats)
    med = statistics.median(times)
    return {
        "env": f"biped-{kind}" + ("-autoreset" if wrapped else "-step")
               + ("+depth" if depth else ""),
        "batch": batch,
        "substeps": env.cfg.sim.substeps,
        "compile_s": compile_s,
        "steps_per_s": batch * n_steps / med,
        "times_s": times,
        "ncon": int(state.pipeline_state._impl.contact.dist.shape[-1]),
    }


def bench_humanoid(batch: int, n_steps: int, repeats: int, random: bool) -> dict:
    """Brax's MJX humanoid (its own pipeline and n_frames substeps)."""
    from brax import envs

    env = envs.get_environment("humanoid", backend="mjx")
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    run = _rollout_fn(jax.vmap(env.step), n_steps, env.action_size, batch, random)
    compile_s, times, _ = _time(run, state, repeats)
    med = statistics.median(times)
    return {
        "env": "brax-humanoid-mjx",
        "batch": batch,
        "substeps": int(env._n_frames),
        "compile_s": compile_s,
        "steps_per_s": batch * n_steps / med,
        "times_s": times,
    }


def run_meta() -> dict:
    """What every benchmark's JSON records about the run: card, date, commit, command."""
    from mjx_biped.experiments import commit_id
    from mjx_biped.training import device_kind

    return {
        "device": device_kind(),
        "backend": jax.default_backend(),
        "date": time.strftime("%Y-%m-%d"),
        "commit": commit_id(),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "command": shlex.join(["python"] + sys.argv),  # quoted: "" settings survive
    }


def write_rows(path: str, meta: dict, rows: list[dict]) -> None:
    """Rewrite the JSON file atomically (after every batch size, so a run cut short keeps
    what it measured)."""
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    os.replace(tmp, path)


def write_json(path: str | pathlib.Path, data: dict) -> None:
    """Write one JSON document atomically (a temporary file beside it, then a rename), so a
    run killed mid-write leaves the old file or none, never half of one."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def build_parser() -> argparse.ArgumentParser:
    """The command line (the GPU scripts' calls are checked against it in the tests)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    on_gpu = jax.default_backend() != "cpu"
    p.add_argument("--batch", type=int, nargs="+", default=[1024, 4096, 8192] if on_gpu else [1, 16, 64])
    p.add_argument("--steps", type=int, default=120, help="control steps per timed rollout "
                   "(a multiple of 6 keeps the 20 Hz depth share exact)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--terrain", default="stairs")
    p.add_argument("--actions", choices=["zero", "random"], default="zero",
                   help="zero: the guide walks the robot (early training); random: U(-1, 1)")
    p.add_argument("--no-humanoid", action="store_true", help="skip Brax's humanoid")
    p.add_argument("--no-raw", action="store_true", help="skip the raw (no auto-reset) step")
    p.add_argument("--no-depth", action="store_true", help="skip the run with the depth camera")
    p.add_argument("--json", help="write all rows as JSON here")
    p.add_argument("overrides", nargs="*", help="EnvConfig key=value overrides, e.g. sim.substeps=2")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a table (and JSON with --json)."""
    args = build_parser().parse_args(argv)
    random = args.actions == "random"

    meta = run_meta()
    print(json.dumps(meta))
    rows = []

    def emit(r: dict) -> None:
        """Print a row and rewrite the JSON as soon as it is measured: a run cut off at its
        time limit (a device call) keeps every row it finished."""
        print(f"{r['env']:>26} batch {r['batch']:>6}: {r['steps_per_s']:>11,.0f} control steps/s "
              f"(substeps {r['substeps']}, compile {r['compile_s']:.1f} s)", flush=True)
        rows.append(r)
        if args.json:
            write_rows(args.json, meta, rows)

    for batch in args.batch:
        group_start = len(rows)
        # Raw vmapped step (no auto-reset) and the training wrapper, physics only; then the
        # wrapper with the depth camera on its 20 Hz batch clock (what training runs).
        if not args.no_raw:
            emit(bench_ours(args.terrain, batch, args.steps, args.repeats, random, False,
                            args.overrides, depth=False))
        emit(bench_ours(args.terrain, batch, args.steps, args.repeats, random, True,
                        args.overrides, depth=False))
        if not args.no_depth:
            emit(bench_ours(args.terrain, batch, args.steps, args.repeats, random, True,
                            args.overrides, depth=True))
        if args.no_humanoid:
            continue
        hum = bench_humanoid(batch, args.steps, args.repeats, random)
        emit(hum)
        for r in rows[group_start:-1]:
            r["ratio_per_control_step"] = r["steps_per_s"] / hum["steps_per_s"]
            r["ratio_per_substep"] = (r["steps_per_s"] * r["substeps"]) / (
                hum["steps_per_s"] * hum["substeps"])
            print(f"{r['env']:>26} batch {batch:>6}: ours/humanoid "
                  f"{r['ratio_per_control_step']:.2f} per control step, "
                  f"{r['ratio_per_substep']:.2f} per substep", flush=True)
        if args.json:
            write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
