"""benchmarks/train_throughput.py: every batch size's config is checked before anything
compiles, with one-line errors (the training it times is test_training's)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("args, words", [
    # 32 * 8 rollouts per minibatch round divide by 32 envs but not by 4096.
    (["ppo.batch_size=32", "ppo.num_minibatches=8", "--batch", "32", "4096"],
     ["ppo.batch_size * ppo.num_minibatches", "4096"]),
    (["--batch", "0"], ["--batch", "positive integer"]),
    (["--terrain", "ice"], ["--terrain", "stairs"]),
    (["ppo.nope=1"], ["unknown config key"]),
])
def test_bad_input_is_one_line_exit_2(args: list[str], words: list[str],
                                      tmp_path: pathlib.Path) -> None:
    out = tmp_path / "out.json"
    proc = subprocess.run([sys.executable, "benchmarks/train_throughput.py", "--json", str(out),
                           *args], cwd=REPO, capture_output=True, text=True,
                          env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert proc.returncode == 2, proc.stderr
    lines = [x for x in proc.stderr.strip().splitlines() if "warp" not in x]
    assert len(lines) == 1 and all(w in lines[0] for w in words), proc.stderr
    assert not out.exists()
