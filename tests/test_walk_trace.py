"""benchmarks/walk_trace.py: the base's path in the heading frame of the start, and its CLI."""

from __future__ import annotations

import json
import math
import pathlib
import sys

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))
import walk_trace  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

POLICY = str(REPO / "benchmarks/policies/flat_cpu_path_command")


def _quat_yaw(deg: float) -> np.ndarray:
    h = math.radians(deg) / 2
    return np.array([math.cos(h), 0.0, 0.0, math.sin(h)])


def test_quat_to_rpy_reads_each_axis() -> None:
    h = math.radians(30) / 2
    for axis, col in ((1, 0), (2, 1), (3, 2)):
        q = np.zeros(4)
        q[0], q[axis] = math.cos(h), math.sin(h)
        rpy = walk_trace.quat_to_rpy(q)
        assert rpy[col] == pytest.approx(30.0) and np.abs(np.delete(rpy, col)).max() < 1e-9


def test_trace_is_in_the_starting_heading_frame() -> None:
    # Start facing +y (yaw 90 deg), walk 3 m along +y while drifting 0.6 m to the robot's
    # right (world +x) and turning 20 deg right; z falls to 0.1 at the end.
    n = 31
    s = np.linspace(0.0, 1.0, n)
    qpos = np.zeros((n, 19))
    qpos[:, 0] = 5.0 + 0.6 * s
    qpos[:, 1] = 2.0 + 3.0 * s
    qpos[:, 2] = np.where(s < 1.0, 0.9, 0.1)
    qpos[:, 3:7] = np.stack([_quat_yaw(90.0 - 20.0 * v) for v in s])
    t = walk_trace.trace(qpos, 4)
    np.testing.assert_allclose(t["ahead_m"], [0.0, 1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(t["left_m"], [0.0, -0.2, -0.4, -0.6], atol=1e-9)
    np.testing.assert_allclose(t["yaw_deg"], [0.0, -20 / 3, -40 / 3, -20.0], atol=1e-3)
    assert t["z_m"] == [0.9, 0.9, 0.9, 0.1]
    with pytest.raises(ValueError, match="two points"):
        walk_trace.trace(qpos, 1)


def test_terrain_constants_are_checked_by_name() -> None:
    assert walk_trace.terrain_constant("STONE_FLOOR=-0.05") == ("STONE_FLOOR", -0.05)
    with pytest.raises(Exception, match="valid: .*STONE_FLOOR.*STONE_WIDTH"):
        walk_trace.terrain_constant("STONE_SIZE=1")
    with pytest.raises(Exception, match="must be a number"):
        walk_trace.terrain_constant("STONE_WIDTH=wide")


BAD_INPUT = [([POLICY, "--terrain-constant", "STONE_SIZE=1"], ["STONE_SIZE", "STONE_FLOOR"]),
             ([POLICY, "--points", "1"], ["--points", ">= 2"]),
             ([POLICY, "env.depth.far=3"], ["env.depth.far", "observes"]),
             (["/nonexistent/run"], ["/nonexistent/run"])]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_a_usage_error(tmp_path, args, words, as_script, capsys) -> None:
    out = tmp_path / "x.json"
    assert_benchmark_usage_error("walk_trace.py", args + ["--json", str(out)], words,
                                 [out], None if as_script else capsys)


def test_a_json_in_a_missing_folder_is_refused_first(capsys) -> None:
    # Before the policy loads and the trials run, not after, when the write would fail.
    with pytest.raises(SystemExit) as e:
        walk_trace.main([POLICY, "--json", "/nonexistent/dir/x.json"])
    assert e.value.code == 2
    assert "--json: folder /nonexistent/dir does not exist" in capsys.readouterr().err


def test_the_json_says_how_each_trial_ended(tmp_path, monkeypatch) -> None:
    # Paths differ in length between terrain samples, so the distances alone cannot tell a
    # walk to the path's end from a fall near it: the JSON carries each trial's end.
    from mjx_biped import evaluation

    n, frames = 3, 5
    fake = evaluation.Trials(
        distance_frac=np.array([1.0, 0.5, 0.25]), distance=np.array([24.0, 12.0, 6.0]),
        success=np.array([True, False, False]), fall=np.array([False, True, False]),
        fall_pit=np.array([False, True, False]), fall_leg=np.zeros(n, bool),
        timeout=np.array([False, False, True]), nonfinite=np.zeros(n, bool),
        steps=np.array([3000, 1500, 12000]), variant=np.zeros(n, int),
        poses=np.tile(np.r_[0.0, 0.0, 0.9, 1.0, np.zeros(15)], (n, frames, 1)),
        frames=np.full(n, frames))

    class FakeEvaluator:
        def __init__(self, env, trials):
            pass

        def run(self, policy, **kwargs):
            return fake

    monkeypatch.setattr(evaluation, "Evaluator", FakeEvaluator)
    out = tmp_path / "t.json"
    assert walk_trace.main([POLICY, "--difficulty", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["success"] == [True, False, False]
    assert data["fall"] == [False, True, False] and data["timeout"] == [False, False, True]
    assert data["distance_pct"] == [100.0, 50.0, 25.0]
    assert [t["success"] for t in data["traces"]] == [True, False, False]
    assert [t["fall"] for t in data["traces"]] == [False, True, False]
