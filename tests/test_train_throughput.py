"""benchmarks/train_throughput.py: every batch size's config is checked before anything
compiles, with one-line errors (the training it times is test_training's)."""

from __future__ import annotations

import pathlib

import pytest
from conftest import assert_benchmark_usage_error, first_as_script


BAD_INPUT = [
    # 32 * 8 rollouts per minibatch round divide by 32 envs but not by 4096.
    (["ppo.batch_size=32", "ppo.num_minibatches=8", "--batch", "32", "4096"],
     ["ppo.batch_size * ppo.num_minibatches", "4096"]),
    (["--batch", "0"], ["--batch", "positive integer"]),
    (["--terrain", "ice"], ["--terrain", "stairs"]),
    (["ppo.nope=1"], ["unknown config key"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_exit_2(args: list[str], words: list[str], as_script: bool,
                                      tmp_path: pathlib.Path, capsys) -> None:
    out = tmp_path / "out.json"
    assert_benchmark_usage_error("train_throughput.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)
