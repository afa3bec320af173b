"""The experiments command's pure parts: tables, rows, the PAPER.md report, bad input.

(Training and evaluating a real run through it is in test_training.py, on that module's run.)
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np
import pytest

from conftest import fake_checkpoint

from mjx_biped import experiments, presets, terrain
from mjx_biped.experiments import PAPER, TABLES, Row


def test_every_table_row_has_a_preset_and_the_papers_numbers() -> None:
    for rows in TABLES.values():
        for row in rows:
            assert row.preset in presets.ABLATIONS, row
            assert set(PAPER[row.label]) == set(terrain.TERRAINS), row.label
            assert 1 <= row.difficulty <= 12
    assert len(PAPER) == 14  # the SPEC table's rows
    assert PAPER["Stages 1, 2 and 3"]["stairs"] == 57.6
    # every paper row is in some table
    assert set(PAPER) == {r.label for rows in TABLES.values() for r in rows}


def test_rows_share_trained_runs() -> None:
    rows = experiments.rows_of(["main", "perturbations", "difficulty"])
    # main's full row and the three full rows at other settings all use one trained preset
    assert experiments.presets_of(rows) == ["full", "stages-1-2", "perturb-large"]
    assert len(rows) == 1 + 3 + 3
    assert len(experiments.presets_of(experiments.rows_of(["ablations"]))) == 8
    with pytest.raises(experiments.ExperimentError, match="unknown table 'table9'.*ablations"):
        experiments.rows_of(["table9"])


def _record(kind: str, preset: str, seed: int, pct: float, label: str = "Stages 1, 2 and 3",
            difficulty: int = 10, perturb: float = 0.0, depth: bool = True) -> dict:
    return {"label": label, "terrain": kind, "preset": preset, "seed": seed,
            "difficulty": difficulty, "perturb": perturb, "trials": 500, "distance_pct": pct,
            "distance_pct_ci95": [pct - 1.0, pct + 1.0], "env_steps": 1_000_000,
            "train_wall_s": 600.0, "train_steps_per_s": 250_000.0, "card": "NVIDIA H100",
            "train_cards": ["NVIDIA H100"], "num_envs": 4096, "depth": depth,
            "commit": "abc1234", "date": "2026-12-14", "command": "python -m x main"}


def test_report_puts_ours_beside_the_papers() -> None:
    records = [_record("stairs", "full", 0, 61.2), _record("flat", "full", 0, 98.0),
               _record("flat", "full", 1, 96.0),
               _record("stairs", "full", 0, 40.0, "Eval with +-1000 N: curriculum 50->1000 N",
                       perturb=1000.0)]
    text = experiments.render_report(records)
    main = text.split("## The row to beat")[1].split("##")[0]
    row = next(line for line in main.splitlines() if line.startswith("| Stages 1, 2 and 3"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    by_kind = dict(zip(terrain.TERRAINS, cells))
    assert by_kind["stairs"] == "61.2 [60.2, 62.2] (57.6)"
    assert by_kind["flat"] == "97.0 +- 1.4 (2 seeds) (99.9)"  # two seeds: mean +- sd
    assert by_kind["gaps"] == "- (72.3)"  # not run yet
    pert = text.split("## Stage 3")[1].split("##")[0]
    assert "40.0 [39.0, 41.0] (45.6)" in pert
    # the d10 record does not leak into the perturbation or difficulty tables
    assert "61.2" not in pert and "61.2" not in text.split("## Stages 1-3 at other")[1].split("##")[0]
    assert text.count("| NVIDIA H100 / NVIDIA H100 | abc1234 |") == 4  # how each was made
    assert text.count("| full | 0 | depth | 4096 | d10 |") == 2


def test_train_curriculum_summarises_the_checkpoints_levels() -> None:
    """Per-env levels -> the fraction of envs per stage and the mean levels."""
    levels = {"stage": np.array([3, 3, 3, 4], np.int32), "difficulty": np.full(4, 10),
              "guide": np.zeros(4, np.float32),
              "perturb": np.array([400.0, 420.0, 416.0, 1000.0], np.float32)}
    got = experiments.train_curriculum(levels)
    assert got == {"stages": {"3": 0.75, "done": 0.25}, "difficulty_mean": 10.0,
                   "guide_mean": 0.0, "perturb_mean": 559.0}
    assert experiments.train_curriculum(None) is None
    assert experiments.train_curriculum({"difficulty": np.ones(2)}) is None


def test_report_marks_cells_whose_curriculum_had_not_ended() -> None:
    """A policy still in stage 3 (412 N) says so beside its number; one whose curriculum
    ended, or a record from before the field, has no mark; several seeds count them."""
    def rec(kind: str, seed: int, pct: float, stages: dict | None,
            perturb_mean: float = 412.2, guide_mean: float = 0.0) -> dict:
        r = _record(kind, "full", seed, pct, "Eval with +-1000 N: curriculum 50->1000 N",
                    perturb=1000.0)
        if stages is not None:
            r["train_curriculum"] = {"stages": stages, "difficulty_mean": 10.0,
                                     "guide_mean": guide_mean, "perturb_mean": perturb_mean}
        return r

    records = [rec("stairs", 0, 8.2, {"3": 1.0}), rec("flat", 0, 80.0, {"done": 1.0}),
               rec("gaps", 0, 30.0, None),
               rec("hurdles", 0, 20.0, {"2": 0.6, "3": 0.4}, guide_mean=0.273),
               rec("steps", 0, 20.0, {"3": 0.5, "done": 0.5}),
               rec("steps", 1, 30.0, {"done": 1.0})]
    pert = experiments.render_report(records).split("## Stage 3")[1].split("##")[0]
    row = next(line for line in pert.splitlines() if "curriculum 50->1000" in line)
    by_kind = dict(zip(terrain.TERRAINS, [c.strip() for c in row.strip("|").split("|")][1:]))
    assert by_kind["stairs"] == "8.2 [7.2, 9.2] stage 3 at 412 N (45.6)"
    assert by_kind["flat"] == "80.0 [79.0, 81.0] (87.1)"
    assert by_kind["gaps"] == "30.0 [29.0, 31.0] (35.7)"
    assert by_kind["hurdles"] == "20.0 [19.0, 21.0] stage 2 at f 0.27 (28.6)"  # mean guide
    assert by_kind["steps"] == "25.0 +- 7.1 (2 seeds) 1 of 2 unfinished (24.5)"
    # the README's policy table says the same of each policy, finished ones as 'done'
    assert experiments.curriculum_state(records[0]["train_curriculum"]) == "stage 3 at 412 N"
    assert experiments.curriculum_state({"stages": {"done": 1.0}}) == "done"
    # stage 1: the mean difficulty (a no-stage-2 policy stopped short of d10)
    assert experiments.curriculum_state({"stages": {"1": 0.9, "done": 0.1},
                                         "difficulty_mean": 6.8125}) == "stage 1 at d6.8"
    assert experiments.curriculum_state({"stages": {"2": 1.0}}) == "stage 2"  # no level saved
    assert experiments.curriculum_state(None) == "-"
    blind = rec("flat", 0, 12.0, {"3": 1.0}, perturb_mean=613.3)
    blind["depth"] = False
    assert "| 12.0 [11.0, 13.0] blind, stage 3 at 613 N (87.1) |" in (
        experiments.render_report([blind]))


def test_report_marks_cells_trained_blind_and_every_card() -> None:
    """A cell trained without the camera says so beside its number (the paper's saw depth),
    and a run resumed on another card names both cards before the evaluating one."""
    blind = _record("flat", "full", 0, 100.0, depth=False)
    blind["train_cards"] = ["NVIDIA H100 80GB HBM3", "NVIDIA H200"]
    blind["card"] = "NVIDIA H200"
    records = [blind, _record("stairs", "full", 0, 50.0, depth=False),
               _record("stairs", "full", 1, 60.0), _record("gaps", "full", 0, 70.0)]
    main = experiments.render_report(records).split("## The row to beat")[1].split("##")[0]
    row = next(line for line in main.splitlines() if line.startswith("| Stages 1, 2 and 3"))
    by_kind = dict(zip(terrain.TERRAINS, [c.strip() for c in row.strip("|").split("|")][1:]))
    assert by_kind["flat"] == "100.0 [99.0, 101.0] blind (99.9)"
    assert by_kind["stairs"] == "55.0 +- 7.1 (2 seeds) 1 of 2 blind (57.6)"
    assert by_kind["gaps"] == "70.0 [69.0, 71.0] (72.3)"  # with the camera: no mark
    text = experiments.render_report(records)
    assert "| flat | full | 0 | blind | 4096 | d10 |" in text
    assert "| NVIDIA H100 80GB HBM3, NVIDIA H200 / NVIDIA H200 |" in text
    old = {k: v for k, v in blind.items() if k not in ("train_cards", "depth", "num_envs")}
    assert "| flat | full | 0 | - | - | d10 |" in experiments.render_report([old])
    assert "| unrecorded / NVIDIA H200 |" in experiments.render_report([old])
    assert "curves/stairs-full-blind-s0.png" in text and "curves/stairs-full-s1.png" in text
    # A seed with both cameras: its depth record is the cell's, the blind one stays listed.
    both = records + [_record("flat", "full", 0, 42.0)]
    main = experiments.render_report(both).split("## The row to beat")[1].split("##")[0]
    assert "| 42.0 [41.0, 43.0] (99.9) |" in main and "blind (99.9)" not in main
    text = experiments.render_report(both)
    assert "| flat | full | 0 | blind |" in text and "| flat | full | 0 | depth |" in text
    assert "![flat full seed 0 blind](curves/flat-full-blind-s0.png)" in text
    assert "![flat full seed 0](curves/flat-full-s0.png)" in text


def test_the_camera_is_in_every_name(tmp_path: pathlib.Path) -> None:
    """A blind and a depth run of one cell live side by side in one results folder."""
    layout = experiments.Layout(tmp_path)
    row = TABLES["main"][0]
    assert layout.run("flat", "full", 0).name == "full-s0"  # the paper's setting: no tag
    assert layout.run("flat", "full", 0, "blind").name == "full-blind-s0"
    assert layout.record("flat", row, 0).name == "flat__full__s0__d10__p0.json"
    assert layout.record("flat", row, 0, "blind").name == "flat__full__s0__d10__p0__blind.json"
    assert layout.curve("flat", "full", 1, "blind").name == "flat-full-blind-s1.png"
    assert experiments.named_camera([]) is None
    assert experiments.named_camera(["ppo.num_envs=8", "env.depth.enabled=false"]) == "blind"
    assert experiments.named_camera(["env.depth.enabled=false", "env.depth.enabled=true"]) \
        == "depth"
    layout.run("flat", "full", 0, "blind").mkdir(parents=True)
    assert layout.cameras("flat", "full", 0) == ["blind"]
    layout.run("flat", "full", 0).mkdir(parents=True)
    assert layout.cameras("flat", "full", 0) == ["depth", "blind"]


def test_no_train_evaluates_every_camera_present(tmp_path: pathlib.Path, monkeypatch) -> None:
    layout = experiments.Layout(tmp_path / "r")
    for camera in ("depth", "blind"):
        layout.run("stairs", "full", 0, camera).mkdir(parents=True)
    calls = []
    monkeypatch.setattr(experiments, "evaluate_row",
                        lambda layout, kind, row, seed, camera, *a: calls.append(camera))
    base = ["main", "--terrain", "stairs", "--no-train", "--results", str(layout.root)]
    assert experiments.main(base) == 0 and calls == ["depth", "blind"]
    calls.clear()
    assert experiments.main(base + ["env.depth.enabled=false"]) == 0 and calls == ["blind"]


def test_presets_pick_the_rows_a_call_trains(tmp_path: pathlib.Path, monkeypatch) -> None:
    # Two processes can share a table: each trains and evaluates only its presets' rows.
    trained, evaluated = [], []
    monkeypatch.setattr(experiments, "train_run",
                        lambda layout, kind, preset, *a: trained.append(preset))
    monkeypatch.setattr(experiments, "evaluate_row",
                        lambda layout, kind, row, *a: evaluated.append(row.label))
    argv = ["ablations", "perturbations", "--terrain", "flat", "--results", str(tmp_path / "r"),
            "--presets", "stages-1-2", "no-link"]
    assert experiments.main(argv) == 0
    assert trained == ["stages-1-2", "no-link"]
    assert evaluated == ["Stage 1 and 2", "Eval with +-1000 N: trained small 50 N",
                         "No link to target"]
    rows = experiments.rows_of(["ablations"])
    assert experiments.rows_with_presets(rows, None) == rows


def test_compiled_functions_are_released_between_cells(tmp_path: pathlib.Path,
                                                        monkeypatch) -> None:
    # JAX keeps every compiled program alive: a table's presets in one process grew 1.2-1.4 GB
    # a cell on the CPU until the eighth died compiling. Each cell's are dropped after its rows.
    from mjx_biped import evaluation, training

    events = []
    monkeypatch.setattr(experiments, "train_run",
                        lambda layout, kind, preset, *a: events.append(("train", preset)))
    monkeypatch.setattr(experiments, "evaluate_row",
                        lambda layout, kind, row, *a: events.append(("eval", row.preset)))
    monkeypatch.setattr(experiments, "release_compiled", lambda: events.append(("release",)))
    argv = ["ablations", "perturbations", "--terrain", "flat", "--results", str(tmp_path / "r"),
            "--presets", "stages-1-2", "no-link"]
    assert experiments.main(argv) == 0
    assert events == [("train", "stages-1-2"), ("eval", "stages-1-2"), ("eval", "stages-1-2"),
                      ("release",), ("train", "no-link"), ("eval", "no-link"), ("release",)]
    # and the real one empties the caches it names
    cfg = training.resolve_config("flat", ["env.depth.enabled=false", "eval_variants=1"], 2,
                                  None, 0, "full")
    env = evaluation.eval_env_for(cfg, difficulty=1)
    evaluation._EVALUATORS.append((env, object()))
    assert evaluation._eval_env.cache_info().currsize >= 1
    monkeypatch.undo()
    experiments.release_compiled()
    assert evaluation._eval_env.cache_info().currsize == 0 and not evaluation._EVALUATORS
    assert training._inference_fn.cache_info().currsize == 0


def test_a_blind_run_under_a_depth_name_is_refused(tmp_path: pathlib.Path, capsys) -> None:
    # A results folder from before the camera was in the name keeps its blind runs under
    # the depth name: resuming one as a depth run would be wrong, so say how to rename it.
    from mjx_biped import training

    layout = experiments.Layout(tmp_path / "r")
    run = layout.run("flat", "full", 0)
    cfg = training.resolve_config("flat", ["env.depth.enabled=false"], 64, None, 0, "full")
    run.mkdir(parents=True)
    training.save_config(cfg, training.RunDir(run).config)
    fake_checkpoint(run / "checkpoints")
    with pytest.raises(SystemExit) as info:
        experiments.main(["main", "--terrain", "flat", "--results", str(layout.root),
                          "env.depth.enabled=true"])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1, err
    assert "holds a blind run under a depth run's name" in err[0] and "full-blind-s0" in err[0]


def _assert_usage_errors(cases: tuple, tmp_path: pathlib.Path, capsys) -> None:
    """Each (argv, words): exit 2 with one stderr line holding every word; no results folder."""
    for argv, words in cases:
        with pytest.raises(SystemExit) as info:
            experiments.main([*argv, "--results", str(tmp_path / "r")])
        assert info.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), err
    assert not (tmp_path / "r").exists()


def test_bad_input_exits_2_and_writes_nothing(tmp_path: pathlib.Path, capsys) -> None:
    _assert_usage_errors(((["table9"], ["unknown table", "ablations"]),
                          ([], ["at least one table", "ablations"]),
                          (["main", "--terrain", "moon"], ["invalid choice", "stairs"]),
                          (["main", "--trials", "0"], ["--trials", "positive integer"]),
                          (["main", "ppo.nope=1"], ["unknown config key"]),
                          (["main", "--terrain", "flat", "ppo.nope=2"], ["unknown config key"]),
                          (["main", "--time-budget", "-1"], ["--time-budget", "> 0"]),
                          (["main", "export"], ["export stands alone", "--no-train"]),
                          (["main", "--presets", "no-link"], ["trains no row", "full"]),
                          (["ablations", "--presets", "nope"], ["'nope'", "no-curriculum"])),
                         tmp_path, capsys)


def test_export_with_nothing_trained_writes_nothing(tmp_path: pathlib.Path, capsys) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(f"{experiments.README_BEGIN}\nold\n{experiments.README_END}\n")
    code = experiments.main(["export", "--terrain", "stairs", "--results", str(tmp_path / "r"),
                             "--policies", str(tmp_path / "p"), "--readme", str(readme)])
    assert code == 1 and "stairs: nothing to export" in capsys.readouterr().err
    assert not (tmp_path / "p" / "stairs").exists()
    # an empty table (header only) replaces the old block
    assert "old" not in readme.read_text() and "| terrain |" in readme.read_text()


def test_report_only_with_no_records(tmp_path: pathlib.Path) -> None:
    assert experiments.main(["report", "--results", str(tmp_path)]) == 0
    text = (tmp_path / "PAPER.md").read_text()
    assert text.count("| Stages 1, 2 and 3 |") == 2 and "(57.6)" in text


def test_an_existing_run_with_other_settings_is_refused(tmp_path: pathlib.Path, capsys) -> None:
    # An existing run resumes with its saved config: overrides for it would be ignored
    # silently, so the command refuses them (exit 2) and trains nothing.
    from mjx_biped import training

    layout = experiments.Layout(tmp_path / "r")
    run = layout.run("flat", "full", 0, "blind")
    run.mkdir(parents=True)
    cfg = training.resolve_config("flat", ["env.depth.enabled=false"], 64, None, 0, "full")
    training.save_config(cfg, training.RunDir(run).config)
    # Without a finished checkpoint there is nothing to resume: no conflict (it restarts).
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind", ["ppo.cnn.pool=none"],
                                        128) == []
    fake_checkpoint(run / "checkpoints")
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind", [], None) == []
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind",
                                        ["env.depth.enabled=false"], 64) == []
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind", ["ppo.cnn.pool=none"],
                                        128) == ["ppo.cnn.pool", "ppo.num_envs"]
    # per-call settings may change on a resume; the total only upward
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind", ["time_budget_s=5"],
                                        None) == []
    assert experiments.config_conflicts(layout, "flat", "full", 0, "blind", [], None,
                                        2 * cfg.ppo.num_timesteps) == []
    for words, steps in (([], 1000), (["ppo.num_timesteps=1000"], None)):
        with pytest.raises(training.UsageError, match="below this run's total"):
            experiments.config_conflicts(layout, "flat", "full", 0, "blind", words, None, steps)
    with pytest.raises(SystemExit) as info:
        experiments.main(["main", "--terrain", "flat", "--results", str(tmp_path / "r"),
                          "ppo.num_envs=128"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists with other settings (ppo.num_envs)" in err[0], err
    assert sorted(p.name for p in run.iterdir()) == ["checkpoints", "config.json"]
    # an unreadable config.json: the same one-line refusal, no traceback
    training.RunDir(run).config.write_text("{not json")
    with pytest.raises(SystemExit) as info:
        experiments.main(["main", "--terrain", "flat", "--results", str(tmp_path / "r"),
                          "ppo.num_envs=128"])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and "cannot resume" in err[0], err


def test_a_run_without_a_finished_checkpoint_starts_afresh(tmp_path: pathlib.Path,
                                                           monkeypatch) -> None:
    """A call that died before its first checkpoint left config.json and logs: the next
    call moves them aside and trains the run anew with the settings it asks for."""
    from mjx_biped import training

    layout = experiments.Layout(tmp_path / "r")
    run = layout.run("flat", "full", 0, "blind")
    run.mkdir(parents=True)
    old = training.resolve_config("flat", ["env.depth.enabled=false"], 64, None, 0, "full")
    training.save_config(old, training.RunDir(run).config)
    calls, said = [], []
    monkeypatch.setattr(training, "train",
                        lambda cfg, run_dir, resume, checkpoint, **kw: calls.append(
                            (cfg, run_dir, resume, checkpoint)))
    experiments.train_run(layout, "flat", "full", 0, "blind", ["env.depth.enabled=false"], None,
                          128, None, said.append)
    (cfg, run_dir, resume, checkpoint), = calls
    assert run_dir == run and not resume and checkpoint is None
    assert cfg.ppo.num_envs == 128  # this call's settings, not the abandoned run's
    aside = [p for p in run.parent.iterdir() if p.name.startswith("full-blind-s0.unfinished-")]
    assert len(aside) == 1 and (aside[0] / "config.json").exists()
    assert "starting the run afresh" in said[-1]


def test_a_new_run_beside_the_other_cameras_says_so(tmp_path: pathlib.Path,
                                                      monkeypatch) -> None:
    """A call without the env.depth.enabled word of an existing blind run starts the depth
    run of that row (a different run, by design) and says which word resumes the blind one."""
    from mjx_biped import training

    layout = experiments.Layout(tmp_path / "r")
    blind = layout.run("flat", "full", 0, "blind")
    blind.mkdir(parents=True)
    training.save_config(training.resolve_config("flat", ["env.depth.enabled=false"], 64, None,
                                                 0, "full"), training.RunDir(blind).config)
    fake_checkpoint(blind / "checkpoints")
    calls, said = [], []
    monkeypatch.setattr(training, "train",
                        lambda cfg, run_dir, resume, checkpoint, **kw: calls.append(run_dir))
    experiments.train_run(layout, "flat", "full", 0, "depth", [], None, 64, None, said.append)
    assert calls == [layout.run("flat", "full", 0, "depth")]
    assert len(said) == 1 and "full-blind-s0" in said[0], said
    assert "env.depth.enabled=false" in said[0], said
    # a first run with nothing beside it (seed 1) says nothing
    said.clear()
    experiments.train_run(layout, "flat", "full", 1, "depth", [], None, 64, None, said.append)
    assert said == []


def test_committed_policies_are_whole() -> None:
    """Every policies/<terrain>/ on main loads as the README says: its checkpoint is the
    step and parameters policy.json names, its config is the terrain's, and the README's
    policy table is the one its policy.json files give."""
    from mjx_biped import training

    repo = pathlib.Path(__file__).resolve().parent.parent
    folders = sorted(p.parent for p in (repo / "policies").glob("*/policy.json"))
    assert folders, "no committed policies"
    for folder in folders:
        policy = json.loads((folder / "policy.json").read_text())
        assert policy["terrain"] == folder.name
        _, levels, meta = training.read_checkpoint(folder)
        assert meta["step"] == policy["env_steps"]
        assert meta["params_digest"] == policy["params_digest"]
        cfg = training.load_config(folder / "config.json")
        assert cfg.env.terrain.kind == folder.name and cfg.env.depth.enabled == policy["depth"]
        main = experiments._main_record(policy["evaluations"])
        assert main is not None and main["trials"] == experiments.PAPER_TRIALS
    text = (repo / "README.md").read_text()
    table = text.split(experiments.README_BEGIN, 1)[1].split(experiments.README_END, 1)[0]
    assert table.strip() == experiments.policies_table(repo / "policies", repo).strip()


def test_the_commit_is_read_once_per_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """A record names the commit the process started with: a tree edited (or committed)
    during an hours-long evaluation does not change what its later records say."""
    experiments.commit_id.cache_clear()
    monkeypatch.setenv("MJX_BIPED_COMMIT", "abc1234")
    try:
        assert experiments.commit_id() == "abc1234"
        monkeypatch.setenv("MJX_BIPED_COMMIT", "def5678")
        assert experiments.commit_id() == "abc1234"
    finally:
        experiments.commit_id.cache_clear()


def test_the_commit_is_dirty_only_where_the_code_differs(tmp_path: pathlib.Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A record written by one evaluation (results/) does not make the next one's commit
    "-dirty"; an edit to the package does, and so does an untracked module in it."""
    import subprocess

    def git(*args: str) -> str:
        return subprocess.check_output(["git", "-c", "user.name=t", "-c", "user.email=t@t",
                                        *args], cwd=tmp_path, text=True).strip()

    (tmp_path / "mjx_biped").mkdir()
    (tmp_path / "mjx_biped" / "env.py").write_text("x = 1\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "PAPER.md").write_text("old\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "c")
    head = git("rev-parse", "--short=7", "HEAD")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MJX_BIPED_COMMIT", raising=False)

    def commit() -> str:
        experiments.commit_id.cache_clear()
        try:
            return experiments.commit_id()
        finally:
            experiments.commit_id.cache_clear()

    assert commit() == head
    (tmp_path / "results" / "PAPER.md").write_text("new\n")
    (tmp_path / "results" / "record.json").write_text("{}\n")
    assert commit() == head
    (tmp_path / "mjx_biped" / "new.py").write_text("")
    assert commit() == head + "-dirty"
    (tmp_path / "mjx_biped" / "new.py").unlink()
    (tmp_path / "mjx_biped" / "env.py").write_text("x = 2\n")
    assert commit() == head + "-dirty"


# ---- variants: policies trained otherwise, beside the row to beat --------------------------

REPO = pathlib.Path(__file__).resolve().parent.parent
PATHCMD = REPO / "benchmarks/policies/steps_pathcmd_32M"


def test_a_variants_lineage_and_changes_from_the_committed_forks() -> None:
    """The committed path-command fork: five runs back to the full preset's, found here
    although their init.path names the device's checkout; and the eight env settings it
    changed from the paper's (the full preset's own run changed none)."""
    from mjx_biped import training

    runs = experiments.lineage(PATHCMD, base=REPO)
    names = ("steps_pathcmd_32M", "steps_linerew_36M", "steps_line_23M", "steps_push_38M",
             "steps_streak2_34M", "steps_43M")
    assert [r["run"] for r in runs] == [f"benchmarks/policies/{n}" for n in names]
    assert [r["steps"] for r in runs] == [31_948_800, 36_208_640, 23_429_120, 38_338_560,
                                          34_078_720, 43_253_760]
    assert not any(r.get("missing") for r in runs) and all(r["wall_s"] > 800 for r in runs)
    # The cards of every run (H100s and H200s both), each named once in the record.
    assert runs[0]["cards"] == ["NVIDIA H200"] and runs[-1]["cards"][0].startswith("NVIDIA H")
    assert {"NVIDIA H200"} < set(experiments._lineage_cards(runs))
    changes = experiments.variant_changes(training.load_config(PATHCMD / "config.json"))
    assert changes["env.path_obs.lookahead"] == [[], [0.0, 0.5, 1.0]]
    assert changes["env.rewards.line_w"] == [0.0, 0.2]
    assert set(changes) == {
        "env.path_obs.lookahead", "env.rewards.line_w", "env.guide.max_push",
        "env.curriculum.successes_to_advance", "env.guide.base_kp_lin", "env.guide.base_kd_lin",
        "env.guide.base_kp_rot", "env.guide.base_kd_rot"}
    full = training.load_config(REPO / "benchmarks/policies/steps_43M/config.json")
    assert experiments.variant_changes(full) == {}


def test_a_lineage_finds_a_moved_source_and_says_when_one_is_missing(
        tmp_path: pathlib.Path) -> None:
    from mjx_biped import training
    from mjx_biped.config import TrainConfig

    def run(name: str, step: int, source: str = "") -> pathlib.Path:
        folder = tmp_path / name
        fake_checkpoint(folder / "checkpoints", step)
        cfg = TrainConfig()
        cfg = dataclasses.replace(cfg, init=dataclasses.replace(cfg.init, path=source))
        training.save_config(cfg, folder / "config.json")
        return folder

    run("src", 5)
    fork = run("fork", 10, "/another/machine/checkout/src/checkpoints/000000000005")
    assert [(r["run"], r["steps"]) for r in experiments.lineage(fork, base=tmp_path)] == [
        ("fork", 10), ("src", 5)]
    lost = run("lost", 7, "/another/machine/gone/checkpoints/000000000003")
    (lost / "init.json").write_text(json.dumps({"from_step": 3}))
    assert experiments.lineage(lost, base=tmp_path)[1] == {
        "run": "/another/machine/gone/checkpoints/000000000003", "steps": 3, "missing": True}


def _variant(pct: float, complete: bool = True) -> dict:
    return dict(_record("steps", "full", 0, pct), variant="path-command", paper_distance_pct=60.5,
                changes={"env.path_obs.lookahead": [[], [0.0, 0.5, 1.0]],
                         "env.depth.enabled": [True, False], "env.rewards.line_w": [0.0, 0.2]},
                run="benchmarks/policies/x", lineage=[
                    {"run": "benchmarks/policies/x", "steps": 30},
                    {"run": "benchmarks/policies/y", "steps": 12 if complete else None}],
                lineage_env_steps=42, lineage_complete=complete,
                train_curriculum={"stages": {"3": 1.0}, "perturb_mean": 64.0})


def test_the_report_lists_variants_apart_from_the_tables() -> None:
    records = [_record("stairs", "full", 0, 61.2)]
    plain = experiments.render_report(records)
    assert "Beyond the paper" not in plain
    text = experiments.render_report(records, [_variant(28.3), _variant(9.0, complete=False)])
    # The tables are as without the variants: the steps cell stays empty.
    assert text.split("## Beyond the paper")[0] == plain.split("## How each number")[0]
    section = text.split("## Beyond the paper")[1].split("## How each number")[0]
    rows = [line for line in section.splitlines() if line.startswith("| steps | path-command")]
    assert rows[0] == ("| steps | path-command | 28.3 [27.3, 29.3] stage 3 at 64 N | 60.5 | "
                       "`env.path_obs.lookahead=0,0.5,1`, `env.depth.enabled=false`, "
                       "`env.rewards.line_w=0.2` | 42 (2) |")
    assert rows[1].endswith("| 42 (2), a source missing |")
    assert "benchmarks/policies/y (12)" in rows[2] and "benchmarks/policies/y (?)" in rows[3]


def test_evaluate_variant_writes_its_record_once(tmp_path: pathlib.Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The record holds the evaluation (as the row to beat is run: d10, no push), the
    changes and the lineage; the same checkpoint and trials again is not re-evaluated."""
    from mjx_biped import evaluation

    calls = []

    def fake_evaluate(policy, env, trials, difficulty, perturb, seed):
        calls.append((trials, difficulty, perturb, seed))
        return {"distance_pct": 40.0, "distance_pct_ci95": [35.0, 45.0], "success_rate": 0.1,
                "fall_rate": 0.9, "fall_pit_rate": 0.5, "fall_leg_rate": 0.1,
                "histogram": [1] * 10}

    monkeypatch.setattr(evaluation, "evaluate", fake_evaluate)
    run_dir = REPO / "benchmarks/policies/flat_cpu_path_command"
    layout = experiments.Layout(tmp_path)
    record = experiments.evaluate_variant(layout, run_dir, "cmd", 3, 8, "python -m x", print)
    assert calls == [(8, 10, 0.0, 3)]
    saved = json.loads(layout.variant("flat", "cmd").read_text())
    assert saved == record and saved["distance_pct"] == 40.0 and saved["paper_distance_pct"] == 99.9
    assert saved["changes"]["env.depth.enabled"] == [True, False]
    assert saved["lineage_env_steps"] == saved["env_steps"] == 3_865_600
    experiments.evaluate_variant(layout, run_dir, "cmd", 3, 8, "python -m x", print)
    assert len(calls) == 1
    experiments.write_report(layout)
    assert "| flat | cmd | 40.0 [35.0, 45.0]" in layout.paper.read_text()
    assert not list((tmp_path / "records").glob("*.json"))  # no table cell reads it


def test_variant_bad_input_exits_2_and_writes_nothing(tmp_path: pathlib.Path, capsys) -> None:
    run = str(PATHCMD)
    _assert_usage_errors((
            (["variant"], ["needs --run DIR"]),
            (["variant", "--run", str(tmp_path / "nowhere"), "--name", "x"],
             ["--run:", "no such run"]),
            (["variant", "--run", run, "--name", "Path Cmd"], ["lower-case"]),
            (["variant", "main", "--run", run, "--name", "x"], ["stands alone"]),
            (["variant", "--run", run, "--name", "x", "env.rewards.line_w=0"], ["drop"]),
            (["variant", "--run", run, "--name", "x", "--terrain", "gaps"],
             ["trains steps, not gaps"]),
            (["variant", "--run", run, "--name", "x", "--seeds", "0", "1"], ["one --seeds"]),
            (["main", "--run", run], ["belong to variant"])), tmp_path, capsys)
