"""Guide forces (a moving gantry on the base, PD on the joints) and random perturbations.

Both are mechanics of the environment, scaled by levels held in each env's state (guide
level f in [0, 1], perturbation magnitude p in N), and never observed by the policy.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from mjx_biped.config import GuideConfig, PerturbConfig
from mjx_biped.paths import wrap_angle
from mjx_biped.sensing import yaw_rotation


def check_guide(guide: GuideConfig, perturb: PerturbConfig, control_hz: float) -> None:
    """Raise ValueError, naming the keys and what is valid, for gains or impulses out of range.

    Negative PD gains would push away from the target; the levels (guide.initial_level,
    perturb.initial_magnitude) are the curriculum's to check.
    """
    problems = []
    for key in ("base_kp_lin", "base_kd_lin", "base_kp_rot", "base_kd_rot"):
        gains = getattr(guide, key)
        if len(gains) != 3 or not all(math.isfinite(g) and g >= 0 for g in gains):
            problems.append(f"guide.{key} must be 3 gains >= 0, got {gains}")
    for key in ("joint_kp", "joint_kd", "max_lift", "max_push", "max_righting"):
        value = getattr(guide, key)
        if not (math.isfinite(value) and value >= 0):
            problems.append(f"guide.{key} must be >= 0, got {value}")
    if not (math.isfinite(guide.base_zero_at) and 0 <= guide.base_zero_at < 1):
        problems.append(f"guide.base_zero_at must be a guide level in [0, 1) (the f at which "
                        f"the gantry's gains reach 0), got {guide.base_zero_at}")
    # An impulse starts with probability rate_hz / control_hz per control step.
    top = control_hz if control_hz > 0 and math.isfinite(control_hz) else math.inf
    if not (math.isfinite(perturb.rate_hz) and 0 <= perturb.rate_hz <= top):
        problems.append(f"perturb.rate_hz must be in 0..sim.control_hz ({top:g}) impulses a "
                        f"second, got {perturb.rate_hz}")
    if perturb.duration_steps < 1:
        problems.append(f"perturb.duration_steps must be >= 1 control step, got "
                        f"{perturb.duration_steps}")
    if not (math.isfinite(perturb.torque_scale) and perturb.torque_scale >= 0):
        problems.append(f"perturb.torque_scale must be >= 0 (a share of p on the torques; "
                        f"1 = the paper's, 0 = forces only), got {perturb.torque_scale}")
    if problems:
        raise ValueError("; ".join(problems))


def base_scale(cfg: GuideConfig, level: jax.Array) -> jax.Array:
    """The factor on the gantry's gains at guide level f: f itself (the paper), or with
    `cfg.base_zero_at` = a > 0 falling linearly from 1 at f 1 to 0 at f a, so the base wrench
    fades ahead of the joint PD (which keeps f); 0 with `cfg.on_base` off."""
    a = cfg.base_zero_at
    scale = level if a == 0 else jnp.clip((level - a) / (1.0 - a), 0.0, 1.0)
    return scale * float(cfg.on_base)


def base_wrench(cfg: GuideConfig, level: jax.Array, pos: jax.Array, lin_vel: jax.Array,
                rpy: jax.Array, ang_vel: jax.Array, path_heading: jax.Array,
                lateral: jax.Array, target_height: jax.Array, goal_speed: float,
                weight: float = 0.0) -> jax.Array:
    """The 6-DOF PD wrench (world force, world torque) of the gantry on the base, (6,).

    Targets: speed `goal_speed` along the path heading, no lateral offset from the centreline,
    z at `target_height`, roll and pitch zero, yaw along the path, all other velocities zero.
    Gains act in the path frame (forward, lateral, up), so a curve turns the gantry with it.
    With `cfg.max_lift` > 0 the upward force is capped at that fraction of `weight` (N), and
    with `cfg.max_push` > 0 the forward one (along the path heading; braking is not capped);
    with `cfg.max_righting` > 0 the righting torque (roll and pitch, as one vector about the
    horizontal) is capped at `max_righting * weight` N m, its direction kept, the yaw torque not.
    """
    to_world = yaw_rotation(path_heading)
    v_path = to_world.T @ lin_vel
    kp_lin, kd_lin = jnp.array(cfg.base_kp_lin), jnp.array(cfg.base_kd_lin)
    pos_err = jnp.array([0.0, -lateral, target_height - pos[2]])  # no target on forward position
    vel_err = jnp.array([goal_speed, 0.0, 0.0]) - v_path
    force = kp_lin * pos_err + kd_lin * vel_err  # path frame until the caps are applied
    # Roll and pitch errors act about the heading frame's x and y; yaw about world z.
    kp_rot, kd_rot = jnp.array(cfg.base_kp_rot), jnp.array(cfg.base_kd_rot)
    heading_to_world = yaw_rotation(rpy[2])
    ang_err = jnp.array([-rpy[0], -rpy[1], wrap_angle(path_heading - rpy[2])])
    torque = kp_rot * ang_err - kd_rot * (heading_to_world.T @ ang_vel)  # heading frame
    scale = base_scale(cfg, level)
    force, torque = scale * force, scale * torque
    if (cfg.max_lift > 0 or cfg.max_push > 0 or cfg.max_righting > 0) and not weight > 0:
        raise ValueError("guide.max_lift, guide.max_push and guide.max_righting cap the gantry "
                         "against the robot's weight: base_wrench needs that weight (N > 0), "
                         f"got {weight}")
    if cfg.max_lift > 0:
        force = force.at[2].set(jnp.minimum(force[2], cfg.max_lift * weight))
    if cfg.max_push > 0:
        force = force.at[0].set(jnp.minimum(force[0], cfg.max_push * weight))
    force = to_world @ force
    if cfg.max_righting > 0:
        tilt = torque[:2]
        norm = jnp.sqrt(jnp.sum(tilt ** 2))
        cap = cfg.max_righting * weight
        # Scale the (roll, pitch) vector down, not each axis: the push keeps its direction.
        torque = torque.at[:2].set(tilt * jnp.minimum(1.0, cap / jnp.maximum(norm, 1e-9)))
    return jnp.concatenate([force, heading_to_world @ torque])


def joint_torques(cfg: GuideConfig, level: jax.Array, q: jax.Array, qd: jax.Array,
                  q_target: jax.Array) -> jax.Array:
    """PD torques (N m) toward the target walk, target velocity zero, (12,)."""
    scale = level * float(cfg.on_joints)
    return scale * (cfg.joint_kp * (q_target - q) - cfg.joint_kd * qd)


@struct.dataclass
class PerturbState:
    """The impulse now acting on the base."""

    wrench: jax.Array  # (6,) world force (N) and torque (N m)
    steps_left: jax.Array  # int32, control steps it still acts


def no_perturbation() -> PerturbState:
    """No impulse acting."""
    return PerturbState(wrench=jnp.zeros(6), steps_left=jnp.int32(0))


def perturb_step(cfg: PerturbConfig, state: PerturbState, magnitude: jax.Array,
                 control_hz: float, rng: jax.Array) -> PerturbState:
    """Advance the impulse process one control step.

    A new impulse starts with probability rate/control_hz per step (random intervals, about
    `rate_hz` a second), each of the 6 DOF drawn from U(-p, p) (the torques from
    U(-s p, s p), s = `torque_scale`), and lasts `duration_steps`.
    """
    k_start, k_draw = jax.random.split(rng)
    start = (state.steps_left <= 0) & (jax.random.uniform(k_start) < cfg.rate_hz / control_hz)
    scale = jnp.array([1.0, 1.0, 1.0] + [cfg.torque_scale] * 3, jnp.float32)
    draw = jax.random.uniform(k_draw, (6,), minval=-1.0, maxval=1.0) * magnitude * scale
    active = state.steps_left > 0
    wrench = jnp.where(start, draw, jnp.where(active, state.wrench, 0.0))
    left = jnp.where(start, cfg.duration_steps, jnp.maximum(state.steps_left - 1, 0))
    return PerturbState(wrench=wrench, steps_left=left.astype(jnp.int32))


def perturb_wrench(state: PerturbState) -> jax.Array:
    """The wrench to apply this step (zero when none acts)."""
    return jnp.where(state.steps_left > 0, state.wrench, 0.0)


# Per-step metrics of how much of the walk the guide does (env.step; never observed). On the
# obstacle terrains the CPU runs stall in stage 2 with a policy that walks guided and falls
# unguided (RESULTS.md): these say whether, as f falls, the policy takes the guide's work over.
EFFORT_METRICS = ("guide_joint_share", "guide_lift", "guide_push", "guide_righting")


def effort(tau_guide: jax.Array, tau_policy: jax.Array, wrench: jax.Array,
           heading: jax.Array, weight: float) -> dict[str, jax.Array]:
    """The guide's part of this step's work, by `EFFORT_METRICS` name.

    guide_joint_share: the guide's share of the summed absolute joint torque (guide PD
    against policy actuators), 0..1; guide_lift: the gantry's upward force, and guide_push:
    its force along the path heading, both as fractions of the robot's weight (N / N);
    guide_righting: its roll and pitch torque (the norm about the horizontal) over the weight
    (N m / N = m), the offset of the centre of mass from its support that torque would hold
    up. The wrench is the guide's alone (no perturbation).
    """
    g, p = jnp.sum(jnp.abs(tau_guide)), jnp.sum(jnp.abs(tau_policy))
    share = jnp.where(g + p > 0, g / jnp.maximum(g + p, 1e-9), 0.0)
    forward = jnp.cos(heading) * wrench[0] + jnp.sin(heading) * wrench[1]
    out = {"guide_joint_share": share, "guide_lift": wrench[2] / weight,
           "guide_push": forward / weight,
           "guide_righting": jnp.sqrt(wrench[3] ** 2 + wrench[4] ** 2) / weight}
    # A non-finite state is reset by the caller; its metrics must not carry a NaN.
    return {k: jnp.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0).astype(jnp.float32)
            for k, v in out.items()}
