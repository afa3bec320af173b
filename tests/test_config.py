"""Config trees: dotted overrides, their errors, and the JSON round trip."""

from __future__ import annotations

import dataclasses
import json

import pytest

from mjx_biped import config as C


def test_defaults_and_derived_values() -> None:
    cfg = C.EnvConfig()
    assert cfg.sim.control_hz == 120.0
    assert cfg.sim.control_dt == pytest.approx(1 / 120)
    assert cfg.sim.timestep == pytest.approx(1 / 240)
    assert cfg.gait.speed == pytest.approx(1.0)
    assert cfg.episode_steps == 2400
    assert cfg.rewards.act_w < 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.goal_speed = 2.0  # type: ignore[misc]


def test_valid_overrides_change_the_field() -> None:
    cfg = C.with_overrides(C.EnvConfig(), [
        "sim.substeps=4", "gait.link=false", "goal_speed=0.8", "terrain.kind=stairs",
        "guide.base_kp_lin=1,2,3", "terrain.levels=(10,)", "rewards.act_w = -0.01"])
    assert cfg.sim.substeps == 4 and isinstance(cfg.sim.substeps, int)
    assert cfg.sim.timestep == pytest.approx(1 / 480)
    assert cfg.gait.link is False
    assert cfg.goal_speed == pytest.approx(0.8)
    assert cfg.terrain.kind == "stairs"
    assert cfg.guide.base_kp_lin == (1.0, 2.0, 3.0)
    assert cfg.terrain.levels == (10,)
    assert cfg.rewards.act_w == pytest.approx(-0.01)
    # Untouched fields keep their defaults; the input tree is not mutated.
    assert cfg.sim.control_hz == 120.0
    assert C.EnvConfig().sim.substeps == 2
    t = C.with_overrides(C.TrainConfig(), ["ppo.num_envs=64", "env.terrain.n_variants=3"])
    assert t.ppo.num_envs == 64 and t.env.terrain.n_variants == 3


@pytest.mark.parametrize("value, truth", [("1", True), ("True", True), ("yes", True),
                                          ("on", True), ("0", False), ("off", False)])
def test_bool_spellings(value: str, truth: bool) -> None:
    assert C.with_overrides(C.EnvConfig(), [f"gait.link={value}"]).gait.link is truth


def test_unknown_key_names_the_valid_ones() -> None:
    with pytest.raises(ValueError) as e:
        C.with_overrides(C.EnvConfig(), ["sim.substep=3"])
    msg = str(e.value)
    assert "sim.substep" in msg
    for name in (f.name for f in dataclasses.fields(C.SimConfig)):
        assert name in msg
    with pytest.raises(ValueError) as e:
        C.with_overrides(C.EnvConfig(), ["nope=1"])
    for name in (f.name for f in dataclasses.fields(C.EnvConfig)):
        assert name in str(e.value)


@pytest.mark.parametrize("item", [
    "sim.substeps=abc",  # not an int
    "sim.substeps=2.5",  # not an int either
    "gait.link=maybe",  # not a bool
    "sim.control_hz=fast",  # not a float
    "guide.base_kp_lin=1,x,3",  # a bad tuple element
    "sim=3",  # a section, not a field
    "goal_speed.x=1",  # a field, not a section
    "sim.substeps",  # no '='
])
def test_bad_values_raise(item: str) -> None:
    with pytest.raises(ValueError):
        C.with_overrides(C.EnvConfig(), [item])


@pytest.mark.parametrize("cls", [C.EnvConfig, C.TrainConfig])
def test_dict_and_json_round_trip(cls: type, tmp_path) -> None:
    cfg = C.with_overrides(cls(), ["env.terrain.levels=8,10,12", "ppo.policy_hidden=64,32",
                                   "env.gait.link=false"] if cls is C.TrainConfig else
                           ["terrain.levels=8,10,12", "guide.base_kd_rot=1,2,3"])
    d = C.to_dict(cfg)
    back = C.from_dict(cls, json.loads(json.dumps(d)))
    assert back == cfg
    assert type(back) is cls
    path = tmp_path / "config.json"
    C.save_json(cfg, str(path))
    loaded = C.load_json(cls, str(path))
    assert loaded == cfg
    assert hash(loaded) == hash(cfg)  # tuples came back as tuples (lists would not hash)
    assert C.to_dict(loaded) == d


def test_from_dict_rejects_unknown_keys() -> None:
    d = C.to_dict(C.EnvConfig())
    d["sim"]["warp_speed"] = 9
    with pytest.raises(ValueError, match="warp_speed"):
        C.from_dict(C.EnvConfig, d)


def test_stages_are_ordered_enums() -> None:
    assert [int(s) for s in C.CurriculumStage] == [1, 2, 3, 4]
    assert C.CurriculumStage.TERRAIN < C.CurriculumStage.GUIDE < C.CurriculumStage.PERTURB


def test_a_resumed_old_run_keeps_its_rules_an_evaluation_takes_todays(tmp_path) -> None:
    """A config.json saved before the leg check and the random start existed: resuming reads
    the missing keys as the values runs had then; evaluating (the plain load), as today's
    defaults. Keys the file holds win either way."""
    from mjx_biped import training

    today = C.TrainConfig()
    assert today.env.termination.leg_in_terrain and today.env.termination.leg_depth == 0.04
    assert today.env.spawn_lateral == 0.05 and today.env.spawn_yaw == 0.1
    data = C.to_dict(today)
    for section, key in (("termination", "leg_in_terrain"), ("termination", "leg_depth")):
        del data["env"][section][key]
    del data["env"]["spawn_lateral"], data["env"]["spawn_yaw"], data["env"]["height_from"]
    old = tmp_path / "config.json"
    old.write_text(json.dumps(data))
    resumed = training.load_config(old, legacy=True)
    assert resumed.env.termination.leg_in_terrain is False
    assert resumed.env.termination.leg_depth == 0.0
    assert resumed.env.spawn_lateral == 0.0 and resumed.env.spawn_yaw == 0.0
    assert resumed.env.height_from == "terrain" and today.env.height_from == "walkway"
    assert resumed.ppo == today.ppo and resumed.env.rewards == today.env.rewards
    assert training.load_config(old) == today
    assert set(C.LEGACY_DEFAULTS) == {"env.termination.leg_in_terrain",
                                      "env.termination.leg_depth", "env.spawn_lateral",
                                      "env.spawn_yaw", "env.height_from"}
    # Saved explicitly (e.g. at 55f1ece: the check off, depth 0), the file's values hold.
    data["env"]["termination"].update(leg_in_terrain=True, leg_depth=0.02)
    data["env"]["spawn_yaw"] = 0.3
    old.write_text(json.dumps(data))
    resumed = training.load_config(old, legacy=True)
    assert resumed.env.termination.leg_in_terrain and resumed.env.termination.leg_depth == 0.02
    assert resumed.env.spawn_yaw == 0.3 and resumed.env.spawn_lateral == 0.0
