"""benchmarks/profile_step.py: the PPO-update settings it compares (one-line errors before
anything compiles; each setting's update really is that setting's network and minibatch)."""

from __future__ import annotations

import pathlib
import sys

import jax
import numpy as np
import pytest
from conftest import assert_benchmark_usage_error, first_as_script

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import profile_step  # noqa: E402

from mjx_biped import config as C  # noqa: E402


BAD_INPUT = [
    (["--update-setting", "ppo.cnn.pool=mean"], ["--update-setting", "ppo.cnn.pool",
                                                 "spatial_softmax"]),
    (["--update-setting", "env.depth.march_samples=24"], ["only ppo.* keys", "env.depth"]),
    (["--update-setting", "ppo.nope=1"], ["unknown config key"]),
    (["--batch", "0"], ["--batch", "positive integer"]),
    (["depth.nope=3"], ["unknown config key", "depth.nope"]),
    (["depth.march_samples=many"], ["depth.march_samples", "int"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_one_line_exit_2(args: list[str], words: list[str], as_script: bool,
                                      tmp_path: pathlib.Path, capsys) -> None:
    out = tmp_path / "out.json"
    assert_benchmark_usage_error("profile_step.py", ["--json", str(out), *args], words, [out],
                                 None if as_script else capsys)


def test_settings_and_their_row_names() -> None:
    args = profile_step.build_parser().parse_args([])
    assert args.update_setting is None  # main() then uses the defaults: float32, bfloat16
    assert profile_step.DEFAULT_UPDATE_SETTINGS == ("", "ppo.network_dtype=bfloat16")
    assert profile_step.setting_label("") == ""
    assert profile_step.setting_label("ppo.cnn.pool=none") == " [ppo.cnn.pool=none]"
    assert profile_step.update_overrides("ppo.cnn.strides=2,2,2  ppo.cnn.pool=none") == [
        "ppo.cnn.strides=2,2,2", "ppo.cnn.pool=none"]


def test_update_of_a_setting_uses_its_network_and_minibatch() -> None:
    small = ["ppo.policy_hidden=8", "ppo.value_hidden=8", "ppo.batch_size=2",
             "ppo.unroll_length=3"]
    obs_size = {"state": (51,), "pixels/depth": (48, 48, 1)}
    for extra, conv_shapes in (([], {(5, 5, 1, 16), (3, 3, 16, 32), (3, 3, 32, 32)}),
                               (["ppo.cnn.channels=4", "ppo.cnn.kernels=3",
                                 "ppo.cnn.strides=4", "ppo.cnn.pool=none"], {(3, 3, 1, 4)})):
        tcfg = C.with_overrides(C.TrainConfig(), small + extra)
        _, update, (params, opt_state) = profile_step._network_parts(tcfg, obs_size, 12)
        convs = {v.shape for k, v in jax.tree_util.tree_flatten_with_path(params.policy)[0]
                 if "Conv" in jax.tree_util.keystr(k) and v.ndim == 4}
        assert convs == conv_shapes
        data = profile_step._transitions(obs_size, 12, 2, 3)
        assert data.observation["pixels/depth"].shape == (2, 3, 48, 48, 1)
        new, _ = jax.jit(update)((params, opt_state, data))
        moved = [float(np.max(np.abs(a - b))) for a, b in zip(
            jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(params))]
        assert all(np.isfinite(moved)) and max(moved) > 0  # one finite Adam step was taken


def test_a_later_argument_is_made_once_and_only_when_asked() -> None:
    # The camera's warm walk (about a minute of compile) waits for its rows, so a profile
    # cut short by its limit keeps every row before them.
    made = []
    later = profile_step.Later(lambda: made.append(1) or len(made) * 10)
    assert made == []
    assert (later.get(), later.get(), made) == (10, 10, [1])
