"""benchmarks/guide_alone.py: bad input is a one-line usage error (exit 2), nothing written;
its two layouts are stage 2's world and eval.py's."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

from conftest import assert_benchmark_usage_error, first_as_script

BAD_INPUT = [
    (["termination.leg_in_terrain=maybe"], ["leg_in_terrain", "bool"]),
    (["termination.nope=1"], ["TerminationConfig has"]),
    (["--terrain", "moon"], ["--terrain", "invalid choice"]),
    (["--guide", "1.5"], ["--guide", "0..1"]),
    (["--layout", "moon"], ["--layout", "invalid choice"]),
    (["--variants", "0"], ["--variants"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_and_writes_nothing(args: list[str], words: list[str],
                                                  as_script: bool, tmp_path: pathlib.Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rows.json"
    assert_benchmark_usage_error("guide_alone.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)


def test_layouts_are_stage2s_world_and_evals_world() -> None:
    """--layout train is the world stage 2 runs on; --layout eval is eval.py's, so the guide
    alone can stand beside a checkpoint's guided evaluation on the same paths."""
    benchmarks = str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks")
    if benchmarks not in sys.path:  # the script imports its siblings from there
        sys.path.insert(0, benchmarks)
    import guide_alone

    from mjx_biped import evaluation
    from mjx_biped.config import EnvConfig, TrainConfig

    cfg = EnvConfig()
    train = guide_alone.world("steps", 5, cfg, "train")
    ev = guide_alone.world("steps", 5, cfg, "eval")
    reference = evaluation.make_eval_env("steps", 5, cfg, n_variants=TrainConfig().eval_variants)
    assert train.cfg.terrain.layout == "train" and ev.cfg.terrain.layout == "eval"
    assert train.cfg.termination.time_limit == cfg.termination.time_limit
    assert train.cfg.terrain.n_variants == 4
    # eval.py's world: its samples, its time limit from the longest path, the same paths.
    assert ev.cfg.terrain.n_variants == TrainConfig().eval_variants == 16
    assert ev.cfg.termination.time_limit == reference.cfg.termination.time_limit
    assert ev.cfg.termination.time_limit > cfg.termination.time_limit
    np.testing.assert_array_equal(np.asarray(ev.tables.path_length),
                                  np.asarray(reference.tables.path_length))
    assert float(np.max(ev.tables.path_length)) > float(np.max(train.tables.path_length))
    # --variants N: the first N of eval.py's samples, as `eval.py --variants N` builds them.
    few = guide_alone.world("steps", 5, cfg, "eval", variants=4)
    few_ref = evaluation.make_eval_env("steps", 5, cfg, n_variants=4)
    assert few.cfg.terrain.n_variants == 4
    assert few.cfg.termination.time_limit == few_ref.cfg.termination.time_limit
    np.testing.assert_array_equal(np.asarray(few.tables.path_length)[:, :4],
                                  np.asarray(ev.tables.path_length)[:, :4])
    # Pushes: training's lowest level on stage 2's world, none (eval.py's default) on eval's.
    assert guide_alone.default_perturb(cfg, "train") == cfg.perturb.initial_magnitude > 0
    assert guide_alone.default_perturb(cfg, "eval") == 0.0
