"""benchmarks/stage2_episodes.py: the stage-2 episodes per env of a run, and the rate like it."""

from __future__ import annotations

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import stage2_episodes  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent


def test_stage2_episodes_weight_each_report_by_its_stage2_share() -> None:
    rows = [{"step": 0},
            {"step": 1000, "train/length": 50.0, "levels/stage_guide": 0.0},
            {"step": 2000, "train/length": 50.0, "levels/stage_guide": 1.0},
            {"step": 4000, "train/length": 100.0, "levels/stage_guide": 0.5},
            {"step": 5000, "train/length": 100.0, "levels/stage_guide": 0.0}]
    # 10 envs: 100 steps per env = 2 episodes of 50, all in stage 2; then 200 per env = 2 of
    # 100, half the envs in stage 2 = 1; the first and last reports have none there
    episodes, length, first, last = stage2_episodes.stage2_episodes(rows, 10)
    assert episodes == pytest.approx(3.0)
    assert length == pytest.approx((100 + 100) / 3.0)  # stage-2 steps per env / episodes
    assert (first, last) == (2000, 5000)
    assert stage2_episodes.stage2_episodes(rows[:4], 10)[3] is None  # never emptied


def test_a_committed_run_gives_its_matched_rate(tmp_path) -> None:
    """policies/flat's success-based decay emptied stage 2 in about 27 episodes per env, so
    the continuous rate like it is 0.05^(1/27) ~ 0.89, against the paper's 598 at x0.995."""
    out = tmp_path / "s2.json"
    assert stage2_episodes.main([str(REPO / "policies/flat"), "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["num_envs"] == 256 and row["paper_rate_episodes"] == 598
    assert 20 < row["stage2_episodes_per_env"] < 35
    assert row["matched_rate"] == pytest.approx(0.05 ** (1 / row["stage2_episodes_per_env"]),
                                                abs=1e-3)  # of the rounded count
    assert row["stage2_empty_report"] is not None


@pytest.mark.parametrize("args, words, as_script", first_as_script([
    (["/nonexistent-run"], ["/nonexistent-run", "metrics.jsonl", "config.json"]),
]))
def test_bad_input_is_a_usage_error(tmp_path, capsys, args, words, as_script) -> None:
    assert_benchmark_usage_error("stage2_episodes.py", args, words, [],
                                 None if as_script else capsys)
