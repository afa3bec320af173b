"""benchmarks/sole_depth.py: bad input is a one-line usage error (exit 2), nothing written."""

from __future__ import annotations

import pathlib

import pytest

from conftest import assert_benchmark_usage_error, first_as_script

POLICY = str(pathlib.Path(__file__).resolve().parent.parent
             / "benchmarks/policies/flat_cpu_path_command")

BAD_INPUT = [
    ([POLICY, "env.depth.enabled=true"], ["observes", "env.depth"]),
    ([POLICY, "ppo.num_envs=8"], ["env.KEY=VALUE"]),
    ([POLICY, "env.termination.nope=1"], ["TerminationConfig has"]),
    (["{tmp}/no-such-run"], ["no such run directory"]),
    ([POLICY, "--trials", "0"], ["--trials", "positive integer"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_and_writes_nothing(args: list[str], words: list[str],
                                                  as_script: bool, tmp_path: pathlib.Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "depth.json"
    args = [a.format(tmp=tmp_path) for a in args]
    assert_benchmark_usage_error("sole_depth.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)
