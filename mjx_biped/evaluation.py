"""Evaluation: many trials in parallel at one difficulty -> percentage of the path travelled.

The paper's metric: the mean, over trials, of the distance travelled along the path as a
percentage of the total path length (the env metric `distance_frac` at the episode's end:
the furthest progress along the centreline over the path length, clipped to 0..1).
Trials run on the evaluation layout (seven artifacts), with the deterministic policy and
no guide forces (guide level 0), optionally with perturbations of magnitude p.

All trials run at once: one `vmap` over trials, one jitted loop over the episode (a
`lax.scan` over chunks of control steps inside a `lax.while_loop` that stops as soon as
every trial has ended; a trial that ended is frozen). Depth images are rendered for all
trials on one 20 Hz clock (the env's per-episode schedule, since all trials start together).
The first few trials' poses are recorded on the way, so a video costs no second rollout.

`evaluate(policy, "stairs", trials=500, difficulty=10)` is the library entry point used by
eval.py and by training's periodic evaluation; `load_policy(path)` reads a checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State

from mjx_biped import config as config_lib
from mjx_biped import curriculum, guide, terrain
from mjx_biped.config import CurriculumStage, EnvConfig, TrainConfig
from mjx_biped.env import BipedEnv, check_config

DEFAULT_TRIALS = 500
DEFAULT_DIFFICULTY = 10
MIN_DIFFICULTY, MAX_DIFFICULTY = terrain.MIN_DIFFICULTY, terrain.MAX_DIFFICULTY
RECORD_TRIALS = 3  # the first trials whose poses are kept (for videos)
RECORD_STRIDE = 4  # control steps between kept poses: 120 Hz / 4 = 30 frames per second
CHUNK_STEPS = 60  # control steps between checks that every trial has ended (0.5 s)
HISTOGRAM_BINS = 10
_BARS = " ▁▂▃▄▅▆▇█"
_RECORDED = ("distance_frac", "distance", "success", "fall", "fall_pit", "fall_leg",
             "timeout", "nonfinite")  # each trial's value at its last step
_SUMMED = guide.EFFORT_METRICS  # summed over each trial's steps


class CheckpointError(ValueError):
    """A checkpoint or run directory that is missing, unfinished or unreadable."""


# --------------------------------------------------------------------------------------
# Policies.


@dataclasses.dataclass(frozen=True)
class Policy:
    """A policy `apply(params, obs, key) -> actions` and its parameters (deterministic unless
    made with `deterministic=False`: then `key` draws the actions).

    The parameters travel into the jitted rollout as data, so evaluating new parameters of
    the same network (training's periodic evaluation) reuses one compiled rollout.
    """

    apply: Callable[[Any, dict, jax.Array], jax.Array]
    params: Any = None

    def __call__(self, obs: dict, key: jax.Array) -> jax.Array:
        """Actions in [-1, 1] for a (batched) observation."""
        return self.apply(self.params, obs, key)


# One apply function per wrapped callable, so the rollout (jitted, static on it) compiles once.
_APPLY_CACHE: dict[int, tuple[Callable, Callable]] = {}


def as_policy(policy_fn: Policy | Callable) -> Policy:
    """Wrap a plain `fn(obs, key) -> actions` (or -> (actions, extras), as Brax's) as a Policy."""
    if isinstance(policy_fn, Policy):
        return policy_fn
    hit = _APPLY_CACHE.get(id(policy_fn))
    if hit is not None and hit[0] is policy_fn:
        return Policy(apply=hit[1])

    def apply(_params: Any, obs: dict, key: jax.Array) -> jax.Array:
        out = policy_fn(obs, key)
        return out[0] if isinstance(out, tuple) else out

    _APPLY_CACHE[id(policy_fn)] = (policy_fn, apply)
    return Policy(apply=apply)


def brax_policy(make_policy: Callable, params: Any, deterministic: bool = True) -> Policy:
    """The policy of Brax PPO's `make_policy` at `params`: its mode (the paper's evaluation)
    or, with `deterministic=False`, actions drawn from its distribution as in training.

    The parameters are copied to host arrays of JAX's canonical dtypes: the rollout then
    sees one signature whatever state Brax's buffers are in (and Brax may donate them).
    """
    host = jax.tree_util.tree_map(lambda x: np.asarray(jnp.asarray(x)), params)
    return Policy(apply=_brax_apply(make_policy, deterministic), params=host)


# One apply per (make_policy, deterministic), so each rollout compiles once per network.
_BRAX_APPLY_CACHE: dict[tuple[int, bool], tuple[Callable, Callable]] = {}


def _brax_apply(make_policy: Callable, deterministic: bool) -> Callable:
    hit = _BRAX_APPLY_CACHE.get((id(make_policy), deterministic))
    if hit is not None and hit[0] is make_policy:
        return hit[1]

    def apply(params: Any, obs: dict, key: jax.Array) -> jax.Array:
        return make_policy(params, deterministic=deterministic)(obs, key)[0]

    _BRAX_APPLY_CACHE[(id(make_policy), deterministic)] = (make_policy, apply)
    return apply


def load_policy(path: str, deterministic: bool = True) -> tuple[Policy, TrainConfig]:
    """The policy (deterministic unless asked) and training config of a run directory or
    checkpoint.

    A run directory gives its latest finished checkpoint. Raises CheckpointError.
    """
    from mjx_biped import training  # training imports this module

    return training.load_checkpoint_policy(path, deterministic=deterministic)


# --------------------------------------------------------------------------------------
# The evaluation environment.


def check_difficulty(difficulty: int) -> int:
    """`difficulty` if it is an integer in 1..12, else ValueError."""
    if isinstance(difficulty, bool) or int(difficulty) != difficulty or not (
            MIN_DIFFICULTY <= difficulty <= MAX_DIFFICULTY):
        raise ValueError(f"difficulty must be an integer in {MIN_DIFFICULTY}..{MAX_DIFFICULTY}, "
                         f"got {difficulty!r}")
    return int(difficulty)


def time_limit_for(path_length: float, goal_speed: float) -> float:
    """Seconds an evaluation episode may last: twice the walk at goal speed, plus 5 s."""
    return float(path_length) / goal_speed * 2.0 + 5.0


def make_eval_env(kind: str, difficulty: int, config: EnvConfig | None = None,
                  n_variants: int = 16, time_limit: float = 0.0,
                  layout: str = "eval") -> BipedEnv:
    """The evaluation world: `n_variants` samples of `kind` at one difficulty, seven artifacts.

    The time limit is `time_limit` if positive, else from the longest path of the grid.
    """
    cfg = config or EnvConfig()
    difficulty = check_difficulty(difficulty)
    tcfg = dataclasses.replace(cfg.terrain, kind=kind, layout=layout, n_levels=1,
                               levels=(difficulty,), n_variants=n_variants,
                               initial_difficulty=difficulty)
    # No curriculum runs here; its top level is raised so a d11 or d12 evaluation of a run
    # trained to d10 is a valid config (terrain.initial_difficulty <= max_difficulty).
    curr = dataclasses.replace(cfg.curriculum,
                               max_difficulty=max(cfg.curriculum.max_difficulty, difficulty))
    cfg = dataclasses.replace(cfg, terrain=tcfg, curriculum=curr)
    check_config(cfg)  # kind, n_variants and the rest, before the grid is generated
    if time_limit <= 0 and not cfg.goal_speed > 0:
        raise ValueError("an evaluation at goal_speed 0 needs a time limit (eval_time_limit, "
                         "eval.py --time-limit): its paths are never walked")
    grid = terrain.build_grid(kind, 1, n_variants, tcfg.seed, layout=layout, levels=[difficulty])
    limit = time_limit if time_limit > 0 else time_limit_for(grid.path_length.max(),
                                                              cfg.goal_speed)
    cfg = dataclasses.replace(cfg, termination=dataclasses.replace(cfg.termination,
                                                                   time_limit=limit))
    return BipedEnv(cfg, grid)


def eval_env_for(cfg: TrainConfig, difficulty: int | None = None) -> BipedEnv:
    """The evaluation env of a training config (its terrain, physics and eval settings).

    Equal settings give the same env object (the last few are kept), so that evaluating one
    run twice at a difficulty, e.g. without and with perturbations, compiles its rollout once
    (`evaluator_for` is keyed on the env, the rollout on the policy's network).
    """
    return _eval_env(cfg.env, cfg.eval_difficulty if difficulty is None else difficulty,
                     cfg.eval_variants, cfg.eval_time_limit)


@functools.lru_cache(maxsize=4)
def _eval_env(env_cfg: EnvConfig, difficulty: int, n_variants: int,
              time_limit: float) -> BipedEnv:
    return make_eval_env(env_cfg.terrain.kind, difficulty, env_cfg, n_variants=n_variants,
                         time_limit=time_limit)


def clear_env_cache() -> None:
    """Forget the kept evaluation envs and evaluators (their heightfields and rollouts)."""
    _eval_env.cache_clear()
    _EVALUATORS.clear()


# --------------------------------------------------------------------------------------
# Rollouts.


@dataclasses.dataclass(frozen=True)
class Trials:
    """Per-trial outcomes of one evaluation (numpy arrays of shape (trials,))."""

    distance_frac: np.ndarray  # furthest progress over path length at the episode's end, 0..1
    distance: np.ndarray  # m
    success: np.ndarray  # bool, reached the end of the path
    fall: np.ndarray  # bool
    fall_pit: np.ndarray  # bool, a fall with a sole in a pit (off the path, into a gap)
    fall_leg: np.ndarray  # bool, a fall with a leg inside the terrain (leg_in_terrain)
    timeout: np.ndarray  # bool
    nonfinite: np.ndarray  # bool, the simulation diverged
    steps: np.ndarray  # int, control steps the episode lasted
    variant: np.ndarray  # int, terrain sample of each trial
    poses: np.ndarray  # (RECORD_TRIALS, frames, nq) qpos of the first trials every RECORD_STRIDE
    frames: np.ndarray  # (RECORD_TRIALS,) valid frames of each recorded trial
    # guide.EFFORT_METRICS name -> (trials,) that metric summed over each trial's steps
    effort: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def _freeze(done: jax.Array, old: Any, new: Any) -> Any:
    """Per trial: keep `old` where the trial had already ended."""
    def pick(a: jax.Array, b: jax.Array) -> jax.Array:
        mask = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
        return jnp.where(mask, a, b)
    return jax.tree_util.tree_map(pick, old, new)


class Evaluator:
    """Trials of one env at a fixed batch size; compiled once per policy network."""

    def __init__(self, env: BipedEnv, trials: int):
        if trials < 1:
            raise ValueError(f"trials must be >= 1, got {trials}")
        self.env = env
        self.trials = int(trials)
        self._rollout = jax.jit(self._make_rollout(), static_argnums=0)
        self._compiled: dict[Callable, Any] = {}

    def compile(self, policy_fn: Policy | Callable) -> None:
        """Compile the rollout for this policy's network ahead of time (e.g. in a thread)."""
        policy = as_policy(policy_fn)
        args = (policy.params, jax.random.PRNGKey(0), self.levels(None, 0.0, 0.0))
        self._compiled[policy.apply] = self._rollout.lower(policy.apply, *args).compile()

    def _make_rollout(self) -> Callable:
        env, n = self.env, self.trials
        n_rec = min(RECORD_TRIALS, n)
        max_steps = env.cfg.episode_steps
        n_chunks = math.ceil(max_steps / CHUNK_STEPS)
        n_frames = n_chunks * CHUNK_STEPS // RECORD_STRIDE + 1
        nq = env.mj_model.nq
        depth = env.cfg.depth.enabled

        def rollout(apply: Callable, params: Any, rng: jax.Array, levels: curriculum.Levels):
            k_reset, k_act = jax.random.split(rng)
            state = jax.vmap(env.reset_at)(jax.random.split(k_reset, n), levels)
            poses = jnp.zeros((n_frames, n_rec, nq)).at[0].set(state.pipeline_state.qpos[:n_rec])
            out = {name: jnp.zeros(n) for name in _RECORDED + _SUMMED}
            out["steps"] = jnp.zeros(n, jnp.int32)
            carry = (state, jnp.zeros(n, bool), out, poses, jnp.int32(0), k_act)

            def step(carry, _):
                state, done, out, poses, t, key = carry
                key, k = jax.random.split(key)
                action = apply(params, state.obs, k)
                nstate = jax.vmap(lambda s, a: env.step(s, a, render=False))(state, action)
                if depth:  # all trials start together: one clock is every trial's 20 Hz
                    nstate = jax.lax.cond((t + 1) % env.depth_every == 0,
                                          lambda s: render_all(env, s), lambda s: s, nstate)
                ended = (nstate.done > 0) & ~done
                out = {**{name: jnp.where(ended, nstate.metrics[name], out[name])
                          for name in _RECORDED},
                       **{name: out[name] + jnp.where(done, 0.0, nstate.metrics[name])
                          for name in _SUMMED},
                       "steps": jnp.where(ended, t + 1, out["steps"])}
                state = _freeze(done, state, nstate)
                done = done | ended
                t = t + 1
                frame = jnp.where(t % RECORD_STRIDE == 0, t // RECORD_STRIDE, n_frames)
                poses = poses.at[frame].set(state.pipeline_state.qpos[:n_rec], mode="drop")
                return (state, done, out, poses, t, key), None

            def chunk(carry):
                return jax.lax.scan(step, carry, None, length=CHUNK_STEPS)[0]

            def running(carry):
                return (carry[4] < max_steps) & ~jnp.all(carry[1])

            state, done, out, poses, t, _ = jax.lax.while_loop(running, chunk, carry)
            return out, state.info["env"].variant, poses

        return rollout

    def run(self, policy_fn: Policy | Callable, seed: int = 0, guide: float = 0.0,
            perturb: float = 0.0, difficulty: int | None = None) -> Trials:
        """Run the trials; `difficulty` defaults to the env's first grid row."""
        policy = as_policy(policy_fn)
        args = (policy.params, jax.random.PRNGKey(seed), self.levels(difficulty, guide, perturb))
        compiled = self._compiled.get(policy.apply)
        try:
            out, variant, poses = compiled(*args) if compiled else self._rollout(
                policy.apply, *args)
        except TypeError:  # parameters of other dtypes than the ahead-of-time compile's
            out, variant, poses = self._rollout(policy.apply, *args)
        out = jax.tree_util.tree_map(np.asarray, out)
        steps = out["steps"]
        n_rec = poses.shape[1]
        return Trials(
            distance_frac=out["distance_frac"], distance=out["distance"],
            success=out["success"] > 0, fall=out["fall"] > 0, fall_pit=out["fall_pit"] > 0,
            fall_leg=out["fall_leg"] > 0, timeout=out["timeout"] > 0,
            nonfinite=out["nonfinite"] > 0, steps=steps, variant=np.asarray(variant),
            poses=np.swapaxes(np.asarray(poses), 0, 1),
            frames=steps[:n_rec] // RECORD_STRIDE + 1,
            effort={name: out[name] for name in _SUMMED})

    def levels(self, difficulty: int | None, guide: float, perturb: float) -> curriculum.Levels:
        """Batched levels for the trials: fixed difficulty, guide and perturbation."""
        grid_levels = [int(d) for d in np.asarray(self.env.tables.levels)]
        d = grid_levels[0] if difficulty is None else check_difficulty(difficulty)
        if d not in grid_levels:
            raise ValueError(f"difficulty {d} is not in this env's terrain grid "
                             f"(levels {grid_levels})")
        if not 0.0 <= guide <= 1.0:
            raise ValueError(f"guide must be in 0..1, got {guide}")
        if perturb < 0:
            raise ValueError(f"perturbation must be >= 0 N, got {perturb}")
        return fixed_levels(self.trials, d, guide, perturb)


# --------------------------------------------------------------------------------------
# Summaries.


# Student's t, two-sided 95% (the 0.975 quantile), by degrees of freedom 1..30; beyond, the
# expansion 1.96 + 2.37/df + 2.8/df^2 (within 0.001 of the table at 30 and of the true 2.021
# at 40).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t975(df: int) -> float:
    """The two-sided 95% quantile of Student's t with `df` degrees of freedom."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    return _T975[df - 1] if df <= len(_T975) else 1.96 + 2.37 / df + 2.8 / df ** 2


def mean_ci95(pct: np.ndarray, sample: np.ndarray) -> tuple[float, float, str]:
    """The mean of `pct` and its 95% half-width, clustered by terrain `sample`; how it was got.

    Trials on one terrain sample are not independent: they share its terrain, and without
    a random start (EnvConfig.spawn_lateral, spawn_yaw) or perturbations a deterministic
    policy walks every trial of a sample identically (64 trials over 4 samples were 4 walks).
    With two or more samples the interval comes from the spread of the per-sample
    means (the cluster-robust standard error, Student's t with samples - 1 degrees of
    freedom); with one sample, from the trials (normal approximation), which says nothing
    of other samples.
    """
    pct = np.asarray(pct, np.float64)
    sample = np.asarray(sample)
    mean = float(pct.mean())
    groups = np.unique(sample)
    k = len(groups)
    if k >= 2:
        n_g = np.array([np.sum(sample == g) for g in groups], np.float64)
        m_g = np.array([pct[sample == g].mean() for g in groups])
        se = math.sqrt(np.sum(n_g ** 2 * (m_g - mean) ** 2) * k / (k - 1)) / pct.size
        return mean, t975(k - 1) * se, f"{k} terrain samples"
    std = float(pct.std(ddof=1)) if pct.size > 1 else 0.0
    return mean, 1.96 * std / math.sqrt(pct.size), "trials, one terrain sample"


def summarize(trials: Trials) -> dict:
    """Mean distance percentage with a 95% confidence interval, outcome rates, histogram."""
    pct = 100.0 * np.asarray(trials.distance_frac, np.float64)
    n = pct.size
    mean, half, ci_over = mean_ci95(pct, trials.variant)
    std = float(pct.std(ddof=1)) if n > 1 else 0.0
    # Trials that ended alike (sample, length, distance): how many different walks there were.
    distinct = len({(int(v), int(t), round(float(x), 6))
                    for v, t, x in zip(trials.variant, trials.steps, pct)})
    counts = histogram(pct)
    return {
        "distance_pct": mean,
        "distance_pct_ci95": [max(0.0, mean - half), min(100.0, mean + half)],
        "distance_pct_ci_over": ci_over,
        "distance_pct_std": std,
        "terrain_samples": int(len(np.unique(trials.variant))),
        "distinct_trials": distinct,
        "success_rate": float(np.mean(trials.success)),
        "fall_rate": float(np.mean(trials.fall)),
        "fall_pit_rate": float(np.mean(trials.fall_pit)),
        "fall_leg_rate": float(np.mean(trials.fall_leg)),
        "timeout_rate": float(np.mean(trials.timeout)),
        "nonfinite_rate": float(np.mean(trials.nonfinite)),
        "distance_m": float(np.mean(trials.distance)),
        "episode_steps": float(np.mean(trials.steps)),
        "histogram": counts,
        "histogram_text": histogram_text(counts),
        "per_trial_distance_pct": [round(float(x), 3) for x in pct],
        "per_trial_success": [bool(x) for x in trials.success],
        **effort_summary(trials),
    }


def effort_summary(trials: Trials) -> dict:
    """The guide's effort (guide.effort) per control step, pooled over every trial's steps:
    its share of the joint torque and its lift and push as fractions of the weight (all 0
    with the guide off)."""
    steps = float(np.sum(trials.steps))
    return {name: float(np.sum(total)) / steps if steps > 0 else 0.0
            for name, total in trials.effort.items()}


def histogram(pct: np.ndarray, bins: int = HISTOGRAM_BINS) -> list[int]:
    """Trial counts in `bins` equal bins of 0..100 % (100 % falls in the last)."""
    idx = np.clip((np.asarray(pct) / (100.0 / bins)).astype(int), 0, bins - 1)
    return [int(c) for c in np.bincount(idx, minlength=bins)]


def histogram_text(counts: list[int]) -> str:
    """One line: a bar per bin from 0 % to 100 %, height relative to the fullest bin."""
    top = max(max(counts), 1)
    bars = "".join(_BARS[0 if c == 0 else max(1, round(c / top * (len(_BARS) - 1)))]
                   for c in counts)
    return f"0% |{bars}| 100%"


def format_summary(result: dict) -> str:
    """The lines eval.py prints."""
    lo, hi = result["distance_pct_ci95"]
    head = (f"{result['terrain']} d{result['difficulty']}"
            + (f", perturbation {result['perturb']:g} N" if result["perturb"] else "")
            + (f", guide {result['guide']:g}" if result["guide"] else "")
            + f", {result['trials']} trials")
    return "\n".join([
        head,
        f"distance: {result['distance_pct']:.1f}% of the path (95% CI {lo:.1f}-{hi:.1f}% over "
        f"{result['distance_pct_ci_over']}; "
        f"{result['distinct_trials']} distinct of {result['trials']} trials)",
        f"success: {100 * result['success_rate']:.1f}%   fall: {100 * result['fall_rate']:.1f}%"
        f" ({100 * result['fall_pit_rate']:.1f}% into a pit or off the path,"
        f" {100 * result['fall_leg_rate']:.1f}% a leg inside the terrain)"
        f"   timeout: {100 * result['timeout_rate']:.1f}%",
        f"histogram: {result['histogram_text']}  ({' '.join(map(str, result['histogram']))})",
    ] + ([f"guide's effort per step: {100 * result['guide_joint_share']:.1f}% of the joint "
          f"torque, lift {100 * result['guide_lift']:.1f}% and push "
          f"{100 * result['guide_push']:.1f}% of the weight, righting torque "
          f"{100 * result['guide_righting']:.1f} cm x the weight"]
         if result["guide"] and "guide_joint_share" in result else []))


# --------------------------------------------------------------------------------------
# The entry point.

_EVALUATORS: list[tuple[BipedEnv, Evaluator]] = []
_MAX_CACHED = 4


def render_all(env: BipedEnv, state: State) -> State:
    """A batch of states with a fresh depth image each. A rollout of trials that all started
    together renders on one clock with this (every `env.depth_every` steps, stepping with
    `render=False`): under vmap the env's own per-step schedule would render every step."""
    images = jax.vmap(env.render)(state.pipeline_state)
    return jax.vmap(env.with_depth)(state, images)


def fixed_levels(n: int, difficulty: int, guide: float, perturb: float) -> curriculum.Levels:
    """Levels for `n` envs held at one difficulty, guide level and perturbation, past the
    curriculum (stage DONE: nothing advances): what evaluations and benchmarks reset at."""
    return curriculum.Levels(
        difficulty=jnp.full(n, difficulty, jnp.int32), guide=jnp.full(n, guide, jnp.float32),
        perturb=jnp.full(n, perturb, jnp.float32),
        stage=jnp.full(n, int(CurriculumStage.DONE), jnp.int32),
        streak=jnp.zeros(n, jnp.int32))


def evaluator_for(env: BipedEnv, trials: int) -> Evaluator:
    """A cached Evaluator for (env, trials), so repeated calls reuse the compiled rollout."""
    for cached_env, ev in _EVALUATORS:
        if cached_env is env and ev.trials == trials:
            return ev
    ev = Evaluator(env, trials)
    _EVALUATORS.append((env, ev))
    del _EVALUATORS[:-_MAX_CACHED]
    return ev


def evaluate(policy_fn: Policy | Callable, env_or_kind: BipedEnv | str,
             trials: int = DEFAULT_TRIALS, difficulty: int = DEFAULT_DIFFICULTY,
             perturb: float = 0.0, seed: int = 0, guide: float = 0.0,
             config: EnvConfig | None = None, n_variants: int = 16,
             time_limit: float = 0.0) -> dict:
    """Evaluate a policy: `trials` episodes at `difficulty`, guide level `guide` (0 = off).

    `env_or_kind`: a terrain name (the evaluation layout is built from `config`,
    `n_variants`, `time_limit`) or an env whose grid holds `difficulty`. Returns the
    summary dict (`summarize`) plus the settings; the raw per-trial arrays are under
    "_trials" (not JSON).
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    difficulty = check_difficulty(difficulty)
    if isinstance(env_or_kind, str):
        env = make_eval_env(env_or_kind, difficulty, config, n_variants, time_limit)
    else:
        env = env_or_kind
    start = time.perf_counter()
    result = evaluator_for(env, trials).run(policy_fn, seed=seed, guide=guide, perturb=perturb,
                                            difficulty=difficulty)
    summary = summarize(result)
    return {
        "terrain": env.cfg.terrain.kind, "layout": env.cfg.terrain.layout,
        "difficulty": difficulty, "perturb": float(perturb), "guide": float(guide),
        "trials": int(trials), "seed": int(seed),
        "time_limit_s": env.cfg.termination.time_limit,
        "path_length_m": float(np.mean(np.asarray(env.tables.path_length)[
            np.argmin(np.abs(np.asarray(env.tables.levels) - difficulty))][result.variant])),
        **summary,
        "seconds": time.perf_counter() - start,
        "_trials": result,
    }


def public(result: dict) -> dict:
    """The JSON-ready part of an `evaluate` result."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


# --------------------------------------------------------------------------------------
# The command line (eval.py is a thin shell over this).

EVAL_EPILOG = """\
The metric is the paper's: the mean over trials of the distance travelled along the path,
as a percentage of the path's length (the env's distance_frac at the end of each episode),
with a 95% confidence interval, the success rate (reached the end of the path) and a
histogram of the per-trial percentages in 10% bins. The interval comes from the spread
between the terrain samples' means (Student's t): the trials of one sample share its terrain
and differ only by their random start (env spawn_lateral, spawn_yaw), pushes and drawn
actions, so they are not independent, and the line says how many distinct walks the trials
were. Trials run in parallel on the evaluation layout (seven artifacts, `eval_variants`
random samples of the terrain), deterministic policy (--sample-actions: actions drawn as in
training), no guide forces; --perturb adds random pushes of magnitude p.

env.KEY=VALUE overrides change the evaluation world against the run's own config.json, e.g.
`env.termination.leg_in_terrain=false` to judge a policy without the leg check, or
`env.terrain.kind=stairs` for a policy on another terrain; keys that change what the policy
observes (env.depth.*, env.path_obs.*) are refused, and so are those an evaluation sets
itself (the levels: --difficulty, --guide, --perturb; the samples: --variants; the time
limit: --time-limit; env.curriculum.*, which does not run here; env.terrain.layout).
"""

# Env settings an evaluation may not change: the policy's inputs depend on them.
_OBS_SECTIONS = ("depth", "path_obs")
# Env settings an evaluation sets itself, so an override of one would be silently ignored;
# each with what sets it instead.
_EVAL_SETS = {
    "env.terrain.levels": "--difficulty", "env.terrain.n_levels": "--difficulty",
    "env.terrain.initial_difficulty": "--difficulty", "env.guide.initial_level": "--guide",
    "env.perturb.initial_magnitude": "--perturb", "env.terrain.n_variants": "--variants",
    "env.termination.time_limit": "--time-limit",
    "env.terrain.layout": "the evaluation layout (seven artifacts) always",
}


def check_env_overrides(overrides: list[str]) -> None:
    """ValueError unless each item is an `env.KEY=VALUE` that leaves the observation alone."""
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if "=" not in item or not key.startswith("env."):
            raise ValueError(f"override {item!r} is not an env.KEY=VALUE setting "
                             f"(e.g. env.termination.leg_in_terrain=false)")
        section = key.split(".")[1]  # "env.depth.far" -> "depth"
        if section in _OBS_SECTIONS:
            raise ValueError(f"override {item!r} would change what the policy observes "
                             f"(env.{section}.* is fixed by its training)")
        if section == "curriculum":
            raise ValueError(f"override {item!r} would be ignored: no curriculum runs in an "
                             f"evaluation (the levels are held by --difficulty, --guide, "
                             f"--perturb)")
        if key in _EVAL_SETS:
            raise ValueError(f"override {item!r} would be ignored: the evaluation sets it "
                             f"(use {_EVAL_SETS[key]})")


def with_env_overrides(cfg: TrainConfig, overrides: list[str]) -> TrainConfig:
    """`cfg` with dotted `env.KEY=VALUE` overrides; ValueError naming what is allowed."""
    check_env_overrides(overrides)
    out = config_lib.with_overrides(cfg, overrides)
    check_config(out.env)
    return out


def argument_parser(**kwargs: Any) -> Any:
    """An argparse parser whose errors are one line, `prog: error: ...`, exit code 2."""
    import argparse
    import sys

    class OneLineErrors(argparse.ArgumentParser):
        def error(self, message: str) -> None:  # no usage block: one line on stderr
            sys.stderr.write(f"{self.prog}: error: {message}\n")
            sys.exit(2)

    return OneLineErrors(**kwargs)


def arg_difficulty(text: str) -> int:
    """argparse type: a difficulty 1..12."""
    import argparse

    try:
        return check_difficulty(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer in {MIN_DIFFICULTY}..{MAX_DIFFICULTY}, got {text!r}") from None


def arg_checked(text: str, parse: Callable[[str], Any], ok: Callable[[Any], bool],
                wanted: str) -> Any:
    """argparse type body: `parse(text)` if it parses and passes `ok`, else a one-line error
    "must be <wanted>, got '<text>'"."""
    import argparse

    try:
        value = parse(text)
    except ValueError:
        value = None
    if value is None or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}")
    return value


def arg_positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    return arg_checked(text, int, lambda v: v > 0, "a positive integer")


def arg_seed(text: str) -> int:
    """argparse type: a random seed, an integer >= 0 (the terrain generator's seeds)."""
    return arg_checked(text, int, lambda v: v >= 0, "an integer >= 0")


def arg_newtons(text: str) -> float:
    """argparse type: a finite force >= 0 (N)."""
    return arg_checked(text, float, lambda v: v >= 0 and math.isfinite(v),
                       "a number of newtons >= 0")


def arg_seconds(text: str) -> float:
    """argparse type: a finite duration > 0 (s)."""
    return arg_checked(text, float, lambda v: 0 < v < math.inf, "a number of seconds > 0")


def arg_guide_level(text: str) -> float:
    """argparse type: a guide level in 0..1."""
    return arg_checked(text, float, lambda v: 0.0 <= v <= 1.0, "a guide level in 0..1")


def arg_guide_levels(text: str) -> tuple[float, ...]:
    """argparse type: one guide level in 0..1, or several separated by commas (a ladder)."""
    import argparse

    try:
        return tuple(arg_guide_level(part) for part in text.split(","))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            "must be a guide level in 0..1, or several separated by commas (0,0.05,0.116), "
            f"got {text!r}") from None


def format_ladder(results: list[dict]) -> str:
    """The closing table of an evaluation at several guide levels: one row per level."""
    r0 = results[0]
    rows = [f"guide ladder ({r0['terrain']} d{r0['difficulty']}, {r0['trials']} trials"
            + (f", perturbation {r0['perturb']:g} N" if r0["perturb"] else "") + "):",
            "  guide f   distance % (95% CI)   to the end   fall"]
    for r in results:
        lo, hi = r["distance_pct_ci95"]
        rows.append(f"  {r['guide']:<8g}  {r['distance_pct']:5.1f} ({lo:.1f}-{hi:.1f})"
                    f"{'':<6}{100 * r['success_rate']:5.1f}%     {100 * r['fall_rate']:5.1f}%")
    return "\n".join(rows)


def build_parser(prog: str = "eval.py") -> Any:
    """The eval.py argument parser."""
    import argparse

    parser = argument_parser(
        prog=prog, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Evaluate a trained policy: percentage of the path travelled.",
        epilog=EVAL_EPILOG)
    parser.add_argument("path", metavar="RUN_DIR_OR_CHECKPOINT",
                        help="a run directory (its latest checkpoint) or a checkpoint directory")
    parser.add_argument("--difficulty", type=arg_difficulty, default=DEFAULT_DIFFICULTY,
                        help=f"terrain difficulty {MIN_DIFFICULTY}..{MAX_DIFFICULTY} "
                             f"(default {DEFAULT_DIFFICULTY}; the paper also uses 1, 8, 12)")
    parser.add_argument("--trials", type=arg_positive_int, default=DEFAULT_TRIALS,
                        help=f"episodes, run in parallel (default {DEFAULT_TRIALS})")
    parser.add_argument("--perturb", type=arg_newtons, default=0.0, metavar="NEWTONS",
                        help="perturbation magnitude p: pushes on the base, each of the 6 DOF "
                             "from U(-p, p) (default 0; the paper's test uses 1000)")
    parser.add_argument("--guide", type=arg_guide_levels, default=(0.0,), metavar="LEVEL",
                        help="guide force level f in 0..1 held during the trials (default 0: "
                             "the paper's evaluation; 1 = the full guide of training); "
                             "several separated by commas (0,0.05,0.116) evaluate each in "
                             "turn with one compile and end with a table of them (a ladder: "
                             "how much of the walk the guide still carries)")
    parser.add_argument("--variants", type=arg_positive_int, default=None, metavar="N",
                        help="random terrain samples the trials are spread over (default: "
                             "the run's eval_variants); more samples, a tighter interval, "
                             "about 5 MB of heightfield each at d10")
    parser.add_argument("--time-limit", type=arg_seconds, default=None, metavar="SECONDS",
                        help="seconds per trial (default: the run's eval_time_limit, where "
                             "0 = twice the longest path's walk at the goal speed, plus 5 s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the trials")
    parser.add_argument("--sample-actions", action="store_true",
                        help="draw each action from the policy's distribution, as training "
                             "does (default: its mode, the paper's evaluation); shows how "
                             "much the exploration noise costs the walk")
    parser.add_argument("--json", metavar="OUT.json", default=None,
                        help="also write the result (and per-trial values) as JSON")
    parser.add_argument("--video", metavar="OUT.mp4", default=None,
                        help=f"also render the first {RECORD_TRIALS} trials to an MP4")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                        help="evaluation-world settings changed from the run's config "
                             "(below)")
    return parser


def main(argv: list[str] | None = None, prog: str = "eval.py") -> int:
    """eval.py: check the inputs, evaluate, print; write JSON / video if asked."""
    import json
    import os
    import pathlib
    import sys

    parser = build_parser(prog)
    args = parser.parse_intermixed_args(argv)
    try:
        check_env_overrides(args.overrides)
    except ValueError as e:
        parser.error(str(e))
    if args.video and len(args.guide) > 1:
        parser.error(f"--video films one evaluation: give one --guide level, not "
                     f"{len(args.guide)}")
    for flag, out in (("--json", args.json), ("--video", args.video)):
        if out is not None and not pathlib.Path(out).absolute().parent.is_dir():
            parser.error(f"{flag}: folder {pathlib.Path(out).absolute().parent} does not exist")
    try:
        policy, cfg = load_policy(args.path, deterministic=not args.sample_actions)
        from mjx_biped import training

        _, step = training.find_checkpoint(args.path)
    except CheckpointError as e:
        parser.error(str(e))
    try:
        cfg = with_env_overrides(cfg, args.overrides)
    except ValueError as e:
        parser.error(str(e))
    if args.variants is not None:
        cfg = dataclasses.replace(cfg, eval_variants=args.variants)
    if args.time_limit is not None:
        cfg = dataclasses.replace(cfg, eval_time_limit=args.time_limit)
    if args.video:
        from mjx_biped import render

        try:
            render.check_gl()
        except render.RenderError as e:
            parser.error(f"--video: {e}")
    env = eval_env_for(cfg, args.difficulty)
    print(f"evaluating {args.path} (step {step:,}) on {cfg.env.terrain.kind}: {args.trials} "
          f"trials over {cfg.eval_variants} terrain samples, time limit "
          f"{env.cfg.termination.time_limit:.0f} s"
          + (f", with {' '.join(args.overrides)}" if args.overrides else "")
          + (", actions sampled from the policy" if args.sample_actions else ""),
          file=sys.stderr, flush=True)
    results = []
    for i, level in enumerate(args.guide):  # the levels are traced: one compiled rollout
        results.append(evaluate(policy, env, trials=args.trials, difficulty=args.difficulty,
                                perturb=args.perturb, seed=args.seed, guide=level))
        print(("\n" if i else "") + format_summary(results[-1]), flush=True)
    if len(results) > 1:
        print("\n" + format_ladder(results), flush=True)
    result = results[0]
    if args.json:
        out = pathlib.Path(args.json)
        tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
        head = {"checkpoint": str(args.path), "step": step, "overrides": list(args.overrides),
                "sample_actions": bool(args.sample_actions)}
        body = (public(result) if len(results) == 1 else
                {"guide_levels": list(args.guide), "results": [public(r) for r in results]})
        tmp.write_text(json.dumps({**head, **body}, indent=2) + "\n")
        os.replace(tmp, out)
        print(f"json: {out}")
    if args.video:
        from mjx_biped import render

        try:
            render.video_of_trials(env, result["_trials"], args.video)
        except render.RenderError as e:
            print(f"{prog}: error: {e}", file=sys.stderr)
            return 1
        print(f"video: {args.video}")
    return 0
