"""The reward r = goal + pos + vel + base + step + act: one pure function per term.

Each term but act is w * exp(-c * e) for its error e; act is w_act * sum(a^2) with w_act < 0.
Weights and sharpness live in `RewardWeights` (config.py), one set for every terrain. A
seventh term, line (the path's line held), and an eighth, foothold (no sole corner over an
edge), are not in the paper and are off (w = 0) by default.
Rewards read the quantities in `RewardInputs`; they never write state.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from mjx_biped.config import RewardWeights


@struct.dataclass
class RewardInputs:
    """What the reward terms read, computed once per control step by the env."""

    heading_vel: jax.Array  # m/s, base velocity along the path direction
    goal_speed: jax.Array  # m/s
    joint_pos: jax.Array  # (12,) rad
    target_pos: jax.Array  # (12,) rad, the target walk's row for this step
    joint_vel: jax.Array  # (12,) rad/s
    height_error: jax.Array  # m, base height above the surface minus nominal
    roll: jax.Array  # rad, world frame
    pitch: jax.Array  # rad, world frame
    landed: jax.Array  # bool, a swing foot touched down this step
    step_lengths: jax.Array  # (2,) m, last right and left step lengths
    action: jax.Array  # (12,) policy output in [-1, 1]
    lateral: jax.Array  # m, base offset from the path centreline (left +)
    yaw_error: jax.Array  # rad, base yaw minus the path heading, wrapped to [-pi, pi)
    over_edge: jax.Array  # (2, 4) bool, each sole corner over an edge (right foot, then left)


def _shaped(w: float, c: float, error: jax.Array) -> jax.Array:
    return w * jnp.exp(-c * error)


def goal(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Heading velocity against the goal speed along the path."""
    return _shaped(w.goal_w, w.goal_c, (x.heading_vel - x.goal_speed) ** 2)


def pos(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Joint positions against the target walk."""
    return _shaped(w.pos_w, w.pos_c, jnp.sum((x.joint_pos - x.target_pos) ** 2))


def vel(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Joint velocities against zero."""
    return _shaped(w.vel_w, w.vel_c, jnp.sum(x.joint_vel**2))


def base(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Base height against nominal, roll and pitch against zero."""
    return _shaped(w.base_w, w.base_c, x.height_error**2 + x.roll**2 + x.pitch**2)


def step(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Equal left and right step lengths, paid at each touchdown (zero between).

    Paying it only when a foot lands (when the lengths are measured) rewards stepping;
    paying the stored error every step would reward standing still with equal lengths.
    """
    error = (x.step_lengths[0] - x.step_lengths[1]) ** 2
    return jnp.where(x.landed, _shaped(w.step_w, w.step_c, error), 0.0)


def act(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Torque penalty: w_act * sum(a^2), w_act < 0."""
    return w.act_w * jnp.sum(x.action**2)


def line(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Lateral offset from the path and yaw against its heading, both against zero (not in
    the paper: w = 0 by default, so the reward is its six terms)."""
    return _shaped(w.line_w, w.line_c, x.lateral**2 + x.yaw_error**2)


def foothold(x: RewardInputs, w: RewardWeights) -> jax.Array:
    """Sole corners over an edge, a cost (w <= 0): w times each foot's share of its four
    corners over one, summed over both feet (not in the paper: w = 0 by default). Paid every
    step a foot stands so, not only at its touchdown, so that it is on the scale of the
    per-step terms and a foot shuffled back on to the stone stops paying."""
    return w.foothold_w * jnp.sum(jnp.mean(x.over_edge.astype(jnp.float32), axis=-1))


def check_weights(w: RewardWeights) -> None:
    """Raise ValueError, naming the keys, for weights that are not finite, a negative
    sharpness (exp(-c e) would grow with the error) or a positive act weight (a reward for
    torque)."""
    problems = []
    for f in dataclasses.fields(w):
        value = getattr(w, f.name)
        if not math.isfinite(value):
            problems.append(f"rewards.{f.name} must be finite, got {value}")
        elif f.name.endswith("_c") and value < 0:
            problems.append(f"rewards.{f.name} must be >= 0, got {value}")
    for name in ("act_w", "foothold_w"):
        value = getattr(w, name)
        if math.isfinite(value) and value > 0:
            problems.append(f"rewards.{name} must be <= 0 (a cost), got {value}")
    if problems:
        raise ValueError("; ".join(problems))


REWARD_TERMS: dict[str, Callable[[RewardInputs, RewardWeights], jax.Array]] = {
    "goal": goal,
    "pos": pos,
    "vel": vel,
    "base": base,
    "step": step,
    "act": act,
    "line": line,
    "foothold": foothold,
}


def compute(x: RewardInputs, w: RewardWeights) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Total reward and each term, keyed `reward/<name>` for logging."""
    terms = {name: fn(x, w) for name, fn in REWARD_TERMS.items()}
    total = sum(terms.values())
    return total, {f"reward/{name}": value for name, value in terms.items()}
