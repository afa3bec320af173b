"""Curriculum levels held per environment in its state.

Each env carries its own terrain difficulty d, guide level f (1 = full gains, 0 = none) and
perturbation magnitude p (N), the stage it is in and its streak of successes. The stage
update rule on episode end plugs in here (the curriculum issue); until then levels stay
where the config puts them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjx_biped.config import CurriculumStage, EnvConfig


@struct.dataclass
class Levels:
    """One env's curriculum position."""

    difficulty: jax.Array  # int32, terrain difficulty 1..12
    guide: jax.Array  # float32, guide gain scale f in [0, 1]
    perturb: jax.Array  # float32, perturbation magnitude p (N)
    stage: jax.Array  # int32, a CurriculumStage
    streak: jax.Array  # int32, consecutive successes at the current level


def initial_levels(cfg: EnvConfig) -> Levels:
    """The levels a fresh env starts at."""
    return Levels(
        difficulty=jnp.int32(cfg.terrain.initial_difficulty),
        guide=jnp.float32(cfg.guide.initial_level),
        perturb=jnp.float32(cfg.perturb.initial_magnitude),
        stage=jnp.int32(CurriculumStage.TERRAIN),
        streak=jnp.int32(0),
    )
