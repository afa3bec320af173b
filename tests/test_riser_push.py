"""benchmarks/riser_push.py: bad input is a one-line usage error (exit 2), nothing written."""

from __future__ import annotations

import pathlib

import pytest

from conftest import assert_benchmark_usage_error, first_as_script

BAD_INPUT = [
    (["--force", "-5"], ["--force", "newtons >= 0"]),
    (["--timeconst", "0.001"], ["--timeconst", "2 timesteps"]),
    (["--mass", "0"], ["--mass", "> 0"]),
    (["--riser", "inf"], ["--riser", "> 0"]),
    (["--seconds", "x"], ["--seconds", "> 0"]),
    (["--radius", "0.02", "-1"], ["--radius", "> 0"]),
    (["--json", "{tmp}/missing/out.json"], ["--json", "does not exist"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_and_writes_nothing(args: list[str], words: list[str],
                                                  as_script: bool, tmp_path: pathlib.Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "push.json"
    args = [a.format(tmp=tmp_path) for a in args]
    if "--json" not in args:
        args = ["--json", str(out), *args]
    assert_benchmark_usage_error("riser_push.py", args, words, [out],
                                 None if as_script else capsys)
