"""benchmarks/foot_placement.py: touchdowns, the labels of the corners over an edge, and
bad input as a one-line usage error (exit 2) that writes nothing."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))
import foot_placement as fp  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

POLICY = str(REPO / "benchmarks/policies/flat_cpu_path_command")

# SOLE_CORNERS order: front_left, front_right, back_left, back_right
LABELS = [
    ([0, 0, 0, 0], "right", "on"),
    ([1, 1, 0, 0], "right", "toe"),
    ([0, 0, 1, 1], "left", "heel"),
    ([1, 0, 1, 0], "right", "inner"),  # the right foot's left side faces the left foot
    ([1, 0, 1, 0], "left", "outer"),
    ([0, 1, 0, 1], "left", "inner"),
    ([0, 0, 0, 1], "right", "heel outer corner"),
    ([1, 0, 0, 0], "left", "toe outer corner"),
    ([1, 0, 0, 1], "left", "diagonal corners"),
    ([1, 1, 1, 0], "left", "only the heel inner corner on"),  # the left foot's right back
    ([0, 1, 1, 1], "right", "only the toe inner corner on"),
]


@pytest.mark.parametrize("over, foot, expected", LABELS)
def test_labels_name_the_corners_over_an_edge(over, foot, expected) -> None:
    assert fp.label(np.array(over, bool), foot) == expected


def test_a_touchdown_needs_a_swing_first() -> None:
    # One foot over 12 steps: stands 3, swings 7 (>= MIN_AIR_STEPS 6), lands, swings 2, lands.
    touching = [1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1, 1] + [0, 0, 1]
    air = np.zeros((1, 1), int)
    downs = []
    for t, now in enumerate(touching):
        down, air = fp.touchdowns(np.array([[bool(now)]]), air)
        if down[0, 0]:
            downs.append(t)
    assert downs == [10]  # the standing start and the 2-step hop are not touchdowns


def test_summary_counts_labels_and_the_last_touchdown_before_a_fall() -> None:
    result = {"touchdowns": [{"label": "on"}, {"label": "on"}, {"label": "toe"}],
              "trials": [{"end": "fall", "last_touchdown": "toe"},
                         {"end": "success", "last_touchdown": "on"}]}
    s = fp.summary(result)
    assert s == {"touchdowns": 3, "labels": {"on": 2, "toe": 1}, "falls": 1,
                 "last_before_fall": {"toe": 1}}


BAD_INPUT = [
    ([POLICY, "env.depth.enabled=true"], ["observes", "env.depth"]),
    ([POLICY, "--guide", "2"], ["--guide"]),
    (["{tmp}/no-such-run"], ["no such run directory"]),
    ([POLICY, "--trials", "0"], ["--trials", "positive integer"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_and_writes_nothing(args: list[str], words: list[str],
                                                  as_script: bool, tmp_path: pathlib.Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "feet.json"
    args = [a.format(tmp=tmp_path) for a in args]
    assert_benchmark_usage_error("foot_placement.py", ["--json", str(out), *args], words,
                                 [out], None if as_script else capsys)
