"""Bad input to train.py and eval.py: one line `prog: error: ...` naming what is valid,
exit code 2, no traceback, nothing written.

Most cases call the CLIs' `main` in-process (the same code path, without paying for a Python
start and the imports each time); three run the real scripts in subprocesses.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from mjx_biped import config as config_lib
from mjx_biped import evaluation, render, training
from mjx_biped.config import TrainConfig
from conftest import fake_checkpoint

REPO = pathlib.Path(__file__).resolve().parent.parent




@pytest.fixture()
def places(tmp_path: pathlib.Path) -> dict[str, pathlib.Path]:
    """An existing run directory (config, no checkpoint), a corrupt one, an empty folder."""
    existing = tmp_path / "existing"
    (existing / "checkpoints").mkdir(parents=True)
    training.save_config(TrainConfig(), existing / "config.json")
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    training.save_config(TrainConfig(), corrupt / "config.json")
    step = fake_checkpoint(corrupt / "checkpoints")
    for f in (step / "params").rglob("*"):
        if f.is_file():
            f.write_bytes(b"\x00not an array")
    return {"tmp": tmp_path, "existing": existing, "corrupt": corrupt, "new": tmp_path / "new",
            "policy": REPO / "benchmarks/policies/flat_cpu_path_command"}


def _tree(root: pathlib.Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*"))


TRAIN_CASES = [
    # (arguments, words the one-line message must contain)
    (["--terrain", "moon"], ["invalid choice", "flat", "stairs"]),
    (["--terrain", "flat", "--ablation", "sideways"], ["unknown ablation", "full", "no-stage-2"]),
    (["--terrain", "flat", "--num-envs", "0"], ["--num-envs", "> 0"]),
    (["--terrain", "flat", "--timesteps", "-5"], ["--timesteps", "> 0"]),
    (["--terrain", "flat", "--num-envs", "48"], ["multiple of ppo.num_envs"]),
    (["--terrain", "flat", "ppo.nope=1"], ["unknown config key", "num_envs"]),
    (["--terrain", "flat", "--set", "ppo.num_envs=many"], ["ppo.num_envs", "int"]),
    (["--terrain", "flat", "seed"], ["KEY=VALUE"]),
    # Overrides on both sides of an option are all read (the last one is the bad one).
    (["--terrain", "flat", "seed=1", "--num-envs", "8", "ppo.nope=1"],
     ["unknown config key", "num_envs"]),
    (["--terrain", "flat", "eval_difficulty=13"], ["eval_difficulty", "1..12"]),
    (["--terrain", "flat", "--run-dir", "{existing}"], ["exists", "--resume"]),
    (["--resume", "--run-dir", "{new}"], ["nothing to resume"]),
    (["--resume", "--run-dir", "{existing}"], ["no finished checkpoint"]),
    (["--resume", "--run-dir", "{corrupt}"], ["cannot read checkpoint"]),
    (["--resume", "--run-dir", "{existing}", "--num-envs", "8"], ["--num-envs", "config.json"]),
    # A smaller total would be saved while the run trained on to its old one: refused.
    (["--resume", "--run-dir", "{existing}", "--timesteps", "1000"],
     ["--timesteps 1,000", "below", "only extend", "--time-budget"]),
    (["--num-envs", "8"], ["--terrain is required", "flat"]),
    (["--terrain", "flat", "--time-budget", "0"], ["--time-budget", "> 0"]),
    (["--terrain", "flat", "time_budget_s=-1"], ["time_budget_s", ">= 0"]),
    (["--terrain", "flat", "--stop-at", "0"], ["--stop-at", "(0, 100]"]),
    (["--terrain", "flat", "--stop-at", "101"], ["--stop-at", "(0, 100]"]),
    (["--terrain", "flat", "stop_at_pct=nan"], ["stop_at_pct", "0..100"]),
    (["--terrain", "flat", "env.sim.substeps=0"], ["sim.substeps must be >= 1"]),
    (["--terrain", "flat", "env.gait.hip_height=2"], ["out of reach", "gait.hip_height"]),
    (["--terrain", "flat", "eval_time_limit=-1"], ["eval_time_limit", ">= 0"]),
]

EVAL_CASES = [
    (["{corrupt}", "--difficulty", "0"], ["--difficulty", "1..12"]),
    (["{corrupt}", "--difficulty", "13"], ["--difficulty", "1..12"]),
    (["{corrupt}", "--difficulty", "ten"], ["--difficulty", "1..12"]),
    (["{corrupt}", "--trials", "0"], ["--trials", "positive integer"]),
    (["{corrupt}", "--trials", "-3"], ["--trials", "positive integer"]),
    (["{corrupt}", "--perturb", "-5"], ["--perturb", ">= 0"]),
    (["{corrupt}", "--guide", "1.5"], ["--guide", "0..1"]),
    (["{corrupt}", "--guide", "0,0.05,2"], ["--guide", "0..1", "separated by commas", "'0,0.05,2'"]),
    (["{corrupt}", "--guide", "0,", "--trials", "2"], ["--guide", "0..1", "'0,'"]),
    (["{corrupt}", "--guide", "0,0.5", "--video", "{tmp}/w.mp4"], ["--video", "one --guide level, not 2"]),
    (["{corrupt}", "--variants", "0"], ["--variants", "positive integer"]),
    (["{corrupt}", "--time-limit", "-2"], ["--time-limit", "seconds > 0"]),
    (["{corrupt}", "env.perturb.initial_magnitude=500"], ["ignored", "--perturb"]),
    (["{new}"], ["no such run directory or checkpoint"]),
    (["{existing}"], ["no finished checkpoint"]),
    (["{corrupt}", "--json", "{tmp}/out.json"], ["cannot read checkpoint"]),
    (["{corrupt}", "--json", "{tmp}/missing/out.json"], ["--json", "does not exist"]),
    (["{corrupt}", "ppo.num_envs=8"], ["env.KEY=VALUE", "leg_in_terrain=false"]),
    (["{corrupt}", "--trials", "4", "env.termination"], ["env.KEY=VALUE"]),
    (["{corrupt}", "env.depth.enabled=false"], ["observes", "env.depth"]),
    (["{corrupt}", "env.path_obs.lookahead=()"], ["observes", "env.path_obs"]),
    (["{policy}", "env.spawn_lateral=-0.1"], ["spawn_lateral must be in 0..0.2 m"]),
    (["{policy}", "env.termination.max_tilt=0"], ["termination.max_tilt must be in (0, pi]"]),
]


def _fill(args: list[str], places: dict) -> list[str]:
    return [a.format(**{k: str(v) for k, v in places.items()}) for a in args]


def _check_one_line(err: str, prog: str, words: list[str]) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{prog}: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "Traceback" not in err


@pytest.mark.parametrize("args,words", TRAIN_CASES, ids=lambda x: " ".join(x)[:40])
def test_train_bad_input(args, words, places, capsys, monkeypatch) -> None:
    monkeypatch.chdir(places["tmp"])  # a default runs/ folder would land here
    before = _tree(places["tmp"])
    with pytest.raises(SystemExit) as exit_info:
        training.main(_fill(args, places))
    assert exit_info.value.code == 2
    _check_one_line(capsys.readouterr().err, "train.py", words)
    assert _tree(places["tmp"]) == before  # nothing created or changed


@pytest.mark.parametrize("args,words", EVAL_CASES, ids=lambda x: " ".join(x)[:40])
def test_eval_bad_input(args, words, places, capsys) -> None:
    before = _tree(places["tmp"])
    with pytest.raises(SystemExit) as exit_info:
        evaluation.main(_fill(args, places))
    assert exit_info.value.code == 2
    _check_one_line(capsys.readouterr().err, "eval.py", words)
    assert _tree(places["tmp"]) == before


@pytest.mark.parametrize("args,words", [
    (["video", "{new}", "--out", "{tmp}/walk.mp4"], ["no such run directory"]),
    (["video", "{corrupt}", "--out", "{tmp}/missing/walk.mp4"], ["does not exist"]),
    (["video", "{corrupt}", "--out", "{tmp}/walk.mp4", "--difficulty", "99"], ["1..12"]),
    (["pictures"], ["invalid choice", "video"]),
    (["terrain", "--terrain", "stairs", "--seed", "-1", "-o", "{tmp}/t.png"], ["--seed", ">= 0"]),
])
def test_render_bad_input(args, words, places, capsys) -> None:
    before = _tree(places["tmp"])
    with pytest.raises(SystemExit) as exit_info:
        render.main(_fill(args, places))
    assert exit_info.value.code == 2
    prog = "python -m mjx_biped.render" + (f" {args[0]}" if args[0] in ("video", "terrain") else "")
    _check_one_line(capsys.readouterr().err, prog, words)
    assert _tree(places["tmp"]) == before


@pytest.mark.parametrize("script,args,words", [
    ("train.py", ["--terrain", "moon"], ["invalid choice", "gaps"]),
    ("eval.py", ["{corrupt}", "--difficulty", "13"], ["1..12"]),
    ("eval.py", ["{new}", "--trials", "5"], ["no such run directory"]),
])
def test_real_scripts_exit_2(script, args, words, places) -> None:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    res = subprocess.run([sys.executable, script, *_fill(args, places)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    _check_one_line(res.stderr, script, words)
    assert res.stdout == ""  # not even mujoco's note about its optional Warp backend


def test_help_explains_the_options(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        training.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for word in ("--terrain", "--num-envs", "--timesteps", "--seed", "--run-dir", "--resume",
                 "--ablation", "--time-budget", "--set", "key=value", "ppo.num_envs=32",
                 "Brax PPO cannot", '"env.path_obs.lookahead=(0.0,0.5,1.0)"',
                 '"ppo.cnn.channels=(8,)"'):  # tuples quoted, as a shell needs them
        assert word in out, word
    with pytest.raises(SystemExit):
        evaluation.main(["--help"])
    out = capsys.readouterr().out
    for word in ("--difficulty", "--trials", "--perturb", "--guide", "--seed", "--json",
                 "--video", "95%"):
        assert word in out, word
