"""benchmarks/guide_alone.py: bad input is a one-line usage error (exit 2), nothing written."""

from __future__ import annotations

import pathlib

import pytest

from conftest import assert_benchmark_usage_error, first_as_script

BAD_INPUT = [
    (["termination.leg_in_terrain=maybe"], ["leg_in_terrain", "bool"]),
    (["termination.nope=1"], ["TerminationConfig has"]),
    (["--terrain", "moon"], ["--terrain", "invalid choice"]),
    (["--guide", "1.5"], ["--guide", "0..1"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_and_writes_nothing(args: list[str], words: list[str],
                                                  as_script: bool, tmp_path: pathlib.Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rows.json"
    assert_benchmark_usage_error("guide_alone.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)
