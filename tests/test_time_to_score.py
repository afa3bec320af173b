"""benchmarks/time_to_score.py: reading the hit, the epoch times and the compile estimate off
a run's metrics lines, and its bad-input errors (the training itself is train.py's, tested in
test_training; `stop_at_pct` ends a run there)."""

from __future__ import annotations

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import time_to_score  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

# Written as _Run writes them: the step-0 line lands when the first epoch ends (same wall).
ROWS = [
    {"step": 0, "wall_s": 70.0, "sps": 0.0, "eval/distance_pct": 0.0, "eval/trials": 128},
    {"step": 1000, "wall_s": 70.0, "sps": 15.0, "eval/distance_pct": 20.0, "eval/trials": 128},
    {"step": 2000, "wall_s": 80.0, "sps": 100.0, "eval/distance_pct": 58.0, "eval/trials": 128},
    {"step": 3000, "wall_s": 91.0, "sps": 90.0, "eval/distance_pct": 62.0, "eval/trials": 128},
    {"step": 4000, "wall_s": 100.0, "sps": 110.0, "eval/distance_pct": 50.0, "eval/trials": 128},
]


def test_first_hit_skips_the_initial_policy() -> None:
    assert time_to_score.first_hit(ROWS, 57.6)["step"] == 2000
    assert time_to_score.first_hit(ROWS, 60.0)["step"] == 3000
    assert time_to_score.first_hit(ROWS, 0.0)["step"] == 1000  # step 0 never counts
    assert time_to_score.first_hit(ROWS, 70.0) is None


def test_epochs_count_from_the_start_and_compile_is_the_excess_of_the_first() -> None:
    assert time_to_score.epoch_seconds(ROWS) == [70.0, 10.0, 11.0, 9.0]
    assert time_to_score.compile_estimate(ROWS) == pytest.approx(60.0)  # 70 - median(10,11,9)
    assert time_to_score.compile_estimate(ROWS[:2]) is None  # one epoch: nothing to compare


def test_summary_of_a_run() -> None:
    s = time_to_score.summarize_run(ROWS, 57.6)
    assert s["reached"] and (s["steps_to_target"], s["wall_s_to_target"]) == (2000, 80.0)
    assert (s["periodic_eval_pct"], s["periodic_eval_trials"]) == (58.0, 128)
    assert (s["best_periodic_pct"], s["best_step"]) == (62.0, 3000)
    assert s["train_steps_per_s_median"] == 100.0  # median of the epochs after the first
    assert (s["last_step"], s["last_wall_s"]) == (4000, 100.0) and len(s["curve"]) == 5
    miss = time_to_score.summarize_run(ROWS, 99.0)
    assert not miss["reached"] and miss["steps_to_target"] is None


BAD_INPUT = [
    (["--target", "0"], ["--target", "(0, 100]"]),
    (["--target", "150"], ["--target", "(0, 100]"]),
    (["--budget", "-5"], ["--budget", "> 0"]),
    (["--trials", "0"], ["--trials", "positive integer"]),
    (["--terrain", "ice"], ["--terrain", "stairs"]),
    (["ppo.num_envs"], ["KEY=VALUE"]),
    (["ppo.nope=3"], ["unknown config key"]),
    (["--results", "results"], ["--results", "not allowed with", "--run-dir"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_exit_2(args: list[str], words: list[str], as_script: bool,
                                      tmp_path: pathlib.Path, capsys) -> None:
    run, out = tmp_path / "run", tmp_path / "out.json"  # neither may be created
    assert_benchmark_usage_error("time_to_score.py",
                                 ["--run-dir", str(run), "--json", str(out), *args], words,
                                 [run, out], None if as_script else capsys)
