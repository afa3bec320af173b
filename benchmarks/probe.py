"""A policy's evaluation rollout, stepped from Python so that a benchmark can look at every
control step: what `eval.py` runs (the same reset, levels, deterministic actions and the
depth image's one 20 Hz clock), with a probe of the state (a brax State: its
pipeline_state, its info) after each step.

    for t, metrics, live, probed in probe.rollout(policy, env, trials, difficulty, seed, fn):
        ...  # numpy: metrics[name] (trials,), live (trials,) bool, probed: fn's outputs

The env does not reset a trial that has ended: `live` says which trials were still running
at this step (the step that ends one included); an ended trial's later values are to be
ignored.
"""

from __future__ import annotations

import pathlib
from typing import Any, Callable, Iterator

import jax
import numpy as np

from mjx_biped import evaluation


def argument_parser(prog: str, description: str, trials: int = 16) -> Any:
    """A probing benchmark's command line: a run or checkpoint, --difficulty, --trials,
    --seed, --json and env.KEY=VALUE overrides (a benchmark adds its own options)."""
    parser = evaluation.argument_parser(prog=prog, description=description)
    parser.add_argument("path", metavar="RUN_DIR_OR_CHECKPOINT")
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, default=10)
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=trials)
    parser.add_argument("--seed", type=evaluation.arg_seed, default=0)
    parser.add_argument("--json", default=None, help="write the result here (atomically)")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE")
    return parser


def load(parser: Any, path: str, overrides: list[str], difficulty: int,
         json_out: str | None) -> tuple[evaluation.Policy, evaluation.BipedEnv]:
    """A probing benchmark's policy and evaluation env from its command line, every bad
    input a one-line `parser.error` (exit 2) before anything runs: the --json folder, the
    env.KEY=VALUE overrides, the run or checkpoint."""
    if json_out and not pathlib.Path(json_out).absolute().parent.is_dir():
        parser.error(f"--json: folder {pathlib.Path(json_out).absolute().parent} does not exist")
    try:
        evaluation.check_env_overrides(overrides)
        policy, cfg = evaluation.load_policy(path)
        cfg = evaluation.with_env_overrides(cfg, overrides)
    except (evaluation.CheckpointError, ValueError) as e:
        parser.error(str(e))
    return policy, evaluation.eval_env_for(cfg, difficulty)


def rollout(policy: evaluation.Policy, env: evaluation.BipedEnv, trials: int, difficulty: int,
            seed: int, probe: Callable[[Any], Any], guide: float = 0.0
            ) -> Iterator[tuple[int, dict[str, np.ndarray], np.ndarray, Any]]:
    """Yields (step, metrics, live, probe(state) per trial) until every trial has
    ended or the episode's step limit is reached."""
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    levels = evaluation.fixed_levels(trials, difficulty, guide, 0.0)
    state = jax.jit(jax.vmap(env.reset_at))(jax.random.split(k_reset, trials), levels)
    depth = env.cfg.depth.enabled

    @jax.jit
    def step(s, key, t):
        s = jax.vmap(lambda s, a: env.step(s, a, render=False))(
            s, policy.apply(policy.params, s.obs, key))
        if depth:
            s = jax.lax.cond((t + 1) % env.depth_every == 0,
                             lambda s: evaluation.render_all(env, s), lambda s: s, s)
        return s, jax.vmap(probe)(s)

    done = np.zeros(trials, bool)
    key = k_act
    for t in range(env.cfg.episode_steps):
        key, k = jax.random.split(key)
        state, probed = step(state, k, t)
        live = ~done
        done = done | (np.asarray(state.done) > 0)
        yield (t, {k: np.asarray(v) for k, v in state.metrics.items()}, live,
               jax.tree_util.tree_map(np.asarray, probed))
        if done.all():
            return
