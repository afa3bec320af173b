"""benchmarks/curriculum_floor.py: the env steps a per-env curriculum needs, and runs' episodes."""

from __future__ import annotations

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import curriculum_floor  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent


def test_episodes_per_env_sums_each_report_over_its_own_episode_length() -> None:
    rows = [{"step": 0}, {"step": 1000, "train/length": 50.0},
            {"step": 3000, "train/length": 100.0}]
    # 10 envs: 1000 steps = 100 per env = 2 episodes of 50, then 200 per env = 2 of 100
    assert curriculum_floor.episodes_per_env(rows, 10) == pytest.approx(4.0)


def test_floor_table_and_a_committed_run(tmp_path) -> None:
    """The floor scales with the envs (26 advances x 3 episodes at success 1), and a
    committed policy's metrics give its episodes per env."""
    out = tmp_path / "floor.json"
    assert curriculum_floor.main(["--envs", "256", "1024", "--success", "1.0", "0.5",
                                  "--episode-steps", "600", "--runs", str(REPO / "policies/flat"),
                                  "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    floor = {(r["num_envs"], r["success_rate"]): r for r in rows if r["kind"] == "floor"}
    assert floor[(256, 1.0)]["env_steps"] == 26 * 3 * 600 * 256
    assert floor[(256, 1.0)]["minutes"] == pytest.approx(26 * 3 * 600 * 256 / 42_000 / 60)
    assert floor[(1024, 0.5)]["env_steps"] == pytest.approx(4 * 14 / 3 * floor[(256, 1.0)]["env_steps"])
    assert floor[(1024, 1.0)]["minutes"] is None  # no measured rate at 1024
    (run,) = [r for r in rows if r["kind"] == "run"]
    assert run["terrain"] == "flat" and run["num_envs"] == 256
    assert run["env_steps"] == json.loads((REPO / "policies/flat/policy.json").read_text())["env_steps"]
    assert 50 < run["episodes_per_env"] < 500 and run["advances_to_finish"] == 26


BAD_INPUT = [(["--success", "0"], ["--success", "(0, 1]"]),
             (["--episode-steps", "-5"], ["--episode-steps", "> 0"]),
             (["--runs", "/nonexistent/run"], ["/nonexistent/run", "metrics.jsonl"]),
             (["--preset", "nope"], ["--preset", "full"])]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_a_usage_error(tmp_path, args, words, as_script, capsys) -> None:
    out = tmp_path / "x.json"
    assert_benchmark_usage_error("curriculum_floor.py", args + ["--json", str(out)], words,
                                 [out], None if as_script else capsys)
