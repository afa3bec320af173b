"""benchmarks/physics_settings.py: its setting parser, the episode and drift arithmetic, and
its bad-input errors (the rollouts are env.step's, tested in test_env)."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import physics_settings  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402


def test_settings_parse_into_checked_overrides() -> None:
    assert physics_settings.parse_setting("") == []
    assert physics_settings.parse_setting(" sim.solver_iterations=2  sim.ls_iterations=4 ") == [
        "sim.solver_iterations=2", "sim.ls_iterations=4"]
    assert physics_settings.label([]) == "defaults"
    assert physics_settings.label(["sim.substeps=3"]) == "sim.substeps=3"
    for setting in physics_settings.DEFAULT_SETTINGS + (physics_settings.DEFAULT_REFERENCE,):
        physics_settings.parse_setting(setting)  # the shipped sweep is all valid keys
    with pytest.raises(ValueError, match="KEY=VALUE"):
        physics_settings.parse_setting("sim.substeps")
    with pytest.raises(ValueError, match="sim.nope"):
        physics_settings.parse_setting("sim.nope=3")


def test_episode_summary_and_drift() -> None:
    s = physics_settings.episode_summary(
        success=np.array([1.0, 0.0, 1.0, 1.0]), fall=np.array([0.0, 1.0, 0.0, 0.0]),
        frac=np.array([1.0, 0.2, 1.0, 1.0]), depth_sum=np.array([0.02, 0.01, 0.0, 0.03]),
        depth_steps=np.array([10, 5, 10, 15]), depth_max=np.array([0.004, 0.021, 0.0, 0.003]))
    assert s["success_rate"] == 0.75 and s["fall_rate"] == 0.25
    assert s["distance_pct"] == pytest.approx(80.0)
    # Per step, not per env: 60 mm over 40 steps (the fallen env's short episode weighs less).
    assert s["penetration_mean_m"] == pytest.approx(0.06 / 40)
    assert s["penetration_max_m"] == pytest.approx(0.021)
    a = np.zeros((2, 3))
    b = np.array([[0.3, 0.4, 0.0], [0.0, 0.0, 1.0]])
    assert physics_settings.drift(a, b) == pytest.approx((0.5 + 1.0) / 2)
    assert physics_settings.drift(b, b) == 0.0


BAD_INPUT = [
    (["--setting", "sim.nope=1"], ["unknown config key", "sim.nope"]),
    (["--setting", "sim.substeps"], ["KEY=VALUE"]),
    (["--reference", "sim.solver_iterations=x"], ["sim.solver_iterations"]),
    (["--terrain", "ice"], ["--terrain", "stairs"]),
    (["--batch", "0"], ["--batch"]),
    (["--difficulty", "13"], ["--difficulty", "1..12"]),
    (["--drift-steps", "100000"], ["--drift-steps", "the episode"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_exit_2(args: list[str], words: list[str], as_script: bool,
                                      tmp_path: pathlib.Path, capsys) -> None:
    out = tmp_path / "out.json"
    assert_benchmark_usage_error("physics_settings.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)
