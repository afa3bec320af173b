"""The paper's ablations as named config presets: one place, config values only.

`apply(name, cfg)` returns `cfg` (an EnvConfig) with the preset's curriculum and guide
settings; nothing else in the package branches on a preset's name.
"""

from __future__ import annotations

import dataclasses

from mjx_biped.config import EnvConfig

# name -> {section: {field: value}}; each row of SPEC's training tables is one preset.
PRESETS: dict[str, dict[str, dict]] = {
    # Stages 1, 2 and 3 (the default): terrain, then guide decay x0.65, then 50 -> 1000 N.
    "full": {},
    # Stages 1 and 2, perturbation 50 N throughout ("perturb small").
    "stages-1-2": {"curriculum": {"stage3": False}},
    # No stage 1, stage 2: start at d10 with the guide curriculum.
    "no-stage-1": {"curriculum": {"stage1": False, "stage3": False}},
    # Stage 1, no stage 2: terrain curriculum with no guide forces at all.
    "no-stage-2": {"curriculum": {"stage2": False, "stage3": False}},
    # No stage 1, no stage 2: d10 from the start, no guide.
    "no-curriculum": {"curriculum": {"stage1": False, "stage2": False, "stage3": False}},
    # Guide gains x0.995 every stage-2 episode whatever the outcome.
    "continuous-decay": {"curriculum": {"continuous_decay": 0.995, "stage3": False}},
    # Guide on the base only, no joint PD.
    "guide-base-only": {"curriculum": {"stage3": False}, "guide": {"on_joints": False}},
    # Target walk not relinked on touchdown.
    "no-link": {"curriculum": {"stage3": False}, "gait": {"link": False}},
    # Perturbation 1000 N throughout.
    "perturb-large": {"curriculum": {"stage3": False}, "perturb": {"initial_magnitude": 1000.0}},
    # Not a paper row: the guide held at full strength all run (terrain curriculum, no
    # stage 3), the first learning result's baseline (does PPO learn with help at all?).
    "guide-held": {"curriculum": {"hold_guide": True, "stage3": False}},
}
ABLATIONS = tuple(PRESETS)


def apply(name: str, cfg: EnvConfig) -> EnvConfig:
    """`cfg` with preset `name` applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown ablation {name!r}; valid: {', '.join(ABLATIONS)}")
    for section, values in PRESETS[name].items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section),
                                                                       **values)})
    return cfg
