"""The device-call scripts (benchmarks/gpu_*.sh), run here with a stand-in `python` that
records its arguments: every command they would run on the GPU must parse with the real
command lines and configs (a typo there costs a scarce device call), and what they pack
for the trip back must hold each stage's logs and only the latest checkpoint of a run."""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import tarfile

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))
import depth_march  # noqa: E402
import experiments_memory  # noqa: E402
import noise_scale  # noqa: E402
import physics_settings  # noqa: E402
import profile_step  # noqa: E402
import throughput  # noqa: E402
import time_to_score  # noqa: E402
import train_throughput  # noqa: E402

from mjx_biped import config as C  # noqa: E402
from mjx_biped import evaluation, experiments, training  # noqa: E402
from mjx_biped.env import check_config  # noqa: E402

# Records argv (unit-separated) and, like train.py, makes two checkpoints in any --run-dir.
FAKE_PYTHON = """#!/usr/bin/env bash
# One write per call, so that two scripts running side by side keep whole lines.
line=$(printf '%s\\037' "$@"); printf '%s\\n' "$line" >> "$FAKE_LOG"
prev=""
for a in "$@"; do
  [ "$prev" = "--run-dir" ] && mkdir -p "$a/checkpoints/000000001000" "$a/checkpoints/000000002000"
  prev=$a
done
echo "stand-in python: $*"
"""
FAKE_SMI = "#!/usr/bin/env bash\necho 'name, memory.total'; echo 'stand-in GPU, 1 MiB'\n"


@pytest.fixture()
def fake_bin(tmp_path: pathlib.Path) -> dict[str, str]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("python", FAKE_PYTHON), ("nvidia-smi", FAKE_SMI)):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    out = tmp_path / "out"
    out.mkdir()
    return {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OUT": str(out),
            "FAKE_LOG": str(tmp_path / "calls.log"), "MJX_BIPED_COMMIT": "test",
            "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jaxcache")}


def _run(script: str, env: dict[str, str], args: list[str], cwd: pathlib.Path,
         **extra: str) -> list[list[str]]:
    shutil.copytree(REPO / "benchmarks", cwd / "benchmarks", dirs_exist_ok=True)
    proc = subprocess.run(["bash", f"benchmarks/{script}", *args], cwd=cwd, capture_output=True,
                          text=True, env={**env, **extra}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    log = pathlib.Path(env["FAKE_LOG"])
    lines = log.read_text().splitlines() if log.exists() else []  # no python call at all
    return [line.split("\x1f")[:-1] for line in lines]


def _check_train(argv: list[str]) -> None:
    args = training.build_parser().parse_intermixed_args(argv)
    ablation = args.ablation or "full"  # train.py's default (None: not given)
    assert ablation in training.ABLATIONS
    training.resolve_config(args.terrain, args.overrides, args.num_envs, args.timesteps,
                            args.seed, ablation, on_cpu=False)


def _check_experiments(argv: list[str]) -> None:
    overrides = [w for w in argv if "=" in w and not w.startswith("-")]
    args = experiments.build_parser().parse_args([w for w in argv if w not in overrides])
    assert args.tables and all(t in experiments.TABLE_NAMES for t in args.tables), args.tables
    C.with_overrides(C.TrainConfig(), overrides)


def _members(tgz: pathlib.Path) -> list[str]:
    with tarfile.open(tgz) as t:
        return t.getnames()


def test_first_learning_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    work = tmp_path / "work"
    calls = _run("gpu_first_learning.sh", fake_bin, ["ppo.action_std_scale=0.5"], tmp_path,
                 WORK=str(work))
    assert [c[0] for c in calls] == ["train.py"] + ["eval.py"] * 2
    _check_train(calls[0][1:])
    assert calls[0][-1] == "ppo.action_std_scale=0.5"  # the script's words reach train.py
    for c in calls[1:]:
        evaluation.build_parser().parse_args(c[1:])
    stages = (work / "stages.txt").read_text().splitlines()
    assert [s.split(" rc=")[0] for s in stages if " rc=" in s] == [
        "train", "eval guide 0", "eval guide 1"]
    assert all(" rc=0 " in s for s in stages if " rc=" in s)
    budget = int(next(s for s in stages if s.startswith("train budget")).split()[2])
    assert 360 <= budget <= 570 - 2 * 90 - 20  # what the instant stand-ins leave of TOTAL
    assert calls[0][calls[0].index("--time-budget") + 1] == str(budget)
    names = _members(pathlib.Path(fake_bin["OUT"]) / "gpu_first_learning.tgz")
    assert {"work/flat_train.log", "work/flat_eval_guide1.log", "work/stages.txt"} <= set(names)
    ckpts = [n for n in names if "/checkpoints/0" in n]
    assert ckpts and all(n.endswith("000000002000") or "000000002000/" in n for n in ckpts)


def test_time_to_score_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # The call planned for stairs (issue 8's benchmark into issue 7's experiments layout).
    for step in ("000000001000", "000000002000"):  # as the training would leave them
        (tmp_path / "results/runs/stairs/full-s0/checkpoints" / step).mkdir(parents=True)
    calls = _run("gpu_time_to_score.sh", fake_bin,
                 ["--keep-training", "--no-confirm", "ppo.num_envs=1024",
                  "env.curriculum.successes_to_advance=2", "num_evals=30"], tmp_path,
                 TERRAIN="stairs", BUDGET="440", RESULTS="results")
    assert [c[0] for c in calls] == ["benchmarks/time_to_score.py", "-m"]
    args = time_to_score.build_parser().parse_args(calls[0][1:])
    assert (args.terrain, args.budget, args.results) == ("stairs", 440.0, "results")
    cfg = training.resolve_config(args.terrain, args.overrides, ablation=args.ablation,
                                  on_cpu=False)
    assert time_to_score.run_dir_of(args, cfg) == pathlib.Path("results/runs/stairs/full-s0")
    assert calls[1][1] == "mjx_biped.experiments"
    _check_experiments(calls[1][2:])
    names = _members(pathlib.Path(fake_bin["OUT"]) / "results.tgz")
    ckpts = {n.split("/checkpoints/")[1].split("/")[0] for n in names if "/checkpoints/" in n}
    assert ckpts == {"000000002000"}  # the latest only



def test_a_blind_time_to_score_call_trains_the_blind_run(fake_bin: dict[str, str],
                                                         tmp_path: pathlib.Path) -> None:
    # The run folder the experiments layout gives a run without the camera, whatever the
    # override's spelling ("0" as well as "false"), and a seed other than 0.
    calls = _run("gpu_time_to_score.sh", fake_bin,
                 ["--no-confirm", "env.depth.enabled=0", "seed=3"],
                 tmp_path, TERRAIN="flat", BUDGET="440", RESULTS="results")
    args = time_to_score.build_parser().parse_args(calls[0][1:])
    cfg = training.resolve_config(args.terrain, args.overrides, ablation=args.ablation,
                                  on_cpu=False)
    run_dir = time_to_score.run_dir_of(args, cfg)
    assert run_dir == pathlib.Path("results/runs/flat/full-blind-s3")
    assert run_dir == experiments.Layout(pathlib.Path("results")).run(
        "flat", "full", 3, experiments.BLIND)


def test_experiment_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    old = tmp_path / "results/runs/stairs/full-s0/checkpoints"
    for step in ("000000000500", "000000000900"):
        (old / step).mkdir(parents=True)
    calls = _run("gpu_experiment.sh", fake_bin, ["ppo.num_envs=2048"], tmp_path,
                 TERRAIN="stairs", BUDGET="480", TABLES="main")
    assert [c[:2] for c in calls] == [["-m", "mjx_biped.experiments"]]
    _check_experiments(calls[0][2:])
    names = _members(pathlib.Path(fake_bin["OUT"]) / "results.tgz")
    assert any(n.endswith("000000000900") for n in names)
    assert not any("000000000500" in n for n in names)


def test_a_snapshot_packs_the_latest_finished_checkpoint_and_deletes_nothing(
        tmp_path: pathlib.Path) -> None:
    ck = tmp_path / "results/runs/steps/full-s0/checkpoints"
    for step in ("000000001000", "000000002000", "000000003000.orbax-checkpoint-tmp-7"):
        (ck / step).mkdir(parents=True)
        (ck / step / "x").write_text("x")
    (tmp_path / "results/experiment-steps.log").write_text("log\n")
    out = tmp_path / "out.tgz"
    subprocess.run(["bash", str(REPO / "benchmarks/pack_results.sh"), "--snapshot", "results",
                    str(out)], cwd=tmp_path, check=True, timeout=60)
    names = _members(out)
    steps = {n.split("/checkpoints/")[1].split("/")[0] for n in names if "/checkpoints/" in n}
    assert steps == {"000000002000"} and "results/experiment-steps.log" in names
    assert len(list(ck.iterdir())) == 3  # nothing deleted: the training is still running
    assert not list(tmp_path.glob("out.tgz.*"))  # no partial archive left beside it


def test_train_call_forks_then_packs_the_latest_checkpoint(
        fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # A fork of a committed run under a changed rule, then its evaluation, into RESULTS.
    words = ["--terrain", "steps", "--init-from", "benchmarks/policies/steps_43M",
             "init.levels=true", "env.curriculum.successes_to_advance=2", "--timesteps",
             "60000000", "ppo.num_envs=256", "num_evals=30"]
    calls = _run("gpu_train.sh", fake_bin, words, tmp_path, RESULTS="results-fork",
                 RUN="steps/streak2-s0", BUDGET="440", TRIALS="128")
    assert [c[0] for c in calls] == ["train.py", "eval.py"]
    train, ev = calls
    args = training.build_parser().parse_intermixed_args(train[1:])
    assert args.run_dir == "results-fork/runs/steps/streak2-s0" and args.no_progress
    assert args.time_budget == 440 and args.init_from == "benchmarks/policies/steps_43M"
    cfg = training.resolve_config(args.terrain, ["init.path=x"] + args.overrides,
                                  args.num_envs, args.timesteps, args.seed,
                                  args.ablation or "full", on_cpu=False)
    assert cfg.env.curriculum.successes_to_advance == 2 and cfg.init.levels
    eargs = evaluation.build_parser().parse_args(ev[1:])
    assert eargs.trials == 128 and ev[1] == "results-fork/runs/steps/streak2-s0"
    names = _members(pathlib.Path(fake_bin["OUT"]) / "results-fork.tgz")
    assert "results-fork/train-steps-streak2-s0.log" in names
    ckpts = [n for n in names if "/checkpoints/0" in n]
    assert ckpts and all("000000002000" in n for n in ckpts)  # only the latest travels
    log = (tmp_path / "results-fork/train-steps-streak2-s0.log").read_text()
    assert "train rc=0" in log and "eval rc=0" in log


def test_train_call_resumes(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    calls = _run("gpu_train.sh", fake_bin, ["--resume"], tmp_path, RESULTS="results-fork",
                 RUN="steps/streak2-s0", BUDGET="480")
    args = training.build_parser().parse_intermixed_args(calls[0][1:])
    assert args.resume and args.run_dir == "results-fork/runs/steps/streak2-s0"
    assert args.time_budget == 480


def test_train_call_resumes_a_committed_run_without_its_results_folder(
        fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # A later session's checkout has the run under benchmarks/policies, not its results
    # folder: SEED_FROM copies it into place once, and a carried folder is never replaced.
    committed = tmp_path / "policy"
    (committed / "checkpoints/000000002000").mkdir(parents=True)
    (committed / "config.json").write_text("{}")
    calls = _run("gpu_train.sh", fake_bin, ["--resume"], tmp_path, RESULTS="results-fork",
                 RUN="steps/streak2-s0", BUDGET="480", SEED_FROM=str(committed))
    run = tmp_path / "results-fork/runs/steps/streak2-s0"
    assert (run / "config.json").exists() and (run / "checkpoints/000000002000").is_dir()
    assert training.build_parser().parse_intermixed_args(calls[0][1:]).resume
    (run / "config.json").write_text('{"carried": true}')
    _run("gpu_train.sh", fake_bin, ["--resume"], tmp_path, RESULTS="results-fork",
         RUN="steps/streak2-s0", BUDGET="480", SEED_FROM=str(committed))
    assert (run / "config.json").read_text() == '{"carried": true}'
    # Not a run folder: a one-line error and exit 2, before any training.
    shutil.copytree(REPO / "benchmarks", tmp_path / "benchmarks", dirs_exist_ok=True)
    proc = subprocess.run(["bash", "benchmarks/gpu_train.sh", "--resume"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60,
                          env={**fake_bin, "RESULTS": "results-new", "RUN": "steps/x-s0",
                               "SEED_FROM": str(tmp_path / "nothing")})
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    assert not (tmp_path / "results-new").exists()  # nothing written
    assert proc.stderr.count("\n") == 1


def test_an_experiment_call_killed_at_its_limit_returns_its_last_checkpoint(
        fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # The device tool kills a call at its limit (which the machine's start-up can bring
    # before BUDGET): the snapshots taken meanwhile are what comes back.
    slow = tmp_path / "slowbin"
    slow.mkdir()
    (slow / "python").write_text(
        "#!/usr/bin/env bash\nmkdir -p results/runs/steps/full-s0/checkpoints/000000001000\n"
        "echo 'report at 1000'\nexec sleep 10\n")
    (slow / "python").chmod(0o755)
    shutil.copytree(REPO / "benchmarks", tmp_path / "benchmarks")
    env = {**fake_bin, "PATH": f"{slow}:{fake_bin['PATH']}", "TERRAIN": "steps",
           "BUDGET": "400", "SNAP_EVERY": "1"}
    proc = subprocess.run(["timeout", "5", "bash", "benchmarks/gpu_experiment.sh"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 124  # killed, as the device tool would
    names = _members(pathlib.Path(fake_bin["OUT"]) / "results.tgz")
    assert "results/runs/steps/full-s0/checkpoints/000000001000" in names
    assert "results/experiment-steps.log" in names


def test_experiment_pair_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # Two cells at once, each with its own results folder, overrides and packed archive.
    a = "ppo.num_envs=1024 env.depth.enabled=false"
    calls = _run("gpu_experiment_pair.sh", fake_bin, [], tmp_path, TERRAIN="flat",
                 BUDGET="430", TABLES="main", A=a, B=a + " ppo.obs_clip=5")
    assert len(calls) == 2 and all(c[:2] == ["-m", "mjx_biped.experiments"] for c in calls)
    for c in calls:
        _check_experiments(c[2:])
    by_folder = {c[c.index("--results") + 1]: c for c in calls}
    assert set(by_folder) == {"results-a", "results-b"}
    assert "ppo.obs_clip=5" in by_folder["results-b"]
    assert "ppo.obs_clip=5" not in by_folder["results-a"]
    out = pathlib.Path(fake_bin["OUT"])
    for side in ("a", "b"):
        names = _members(out / f"results-{side}.tgz")
        assert f"results-{side}/experiment-flat.log" in names
    assert not (out / "results.tgz").exists()


def test_experiment_terrains_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # One cell per terrain at once, each into results-<terrain>/ and its own packed archive.
    calls = _run("gpu_experiment_terrains.sh", fake_bin, ["ppo.num_envs=256", "num_evals=40"],
                 tmp_path, TERRAINS="gaps stairs", BUDGET="420", TABLES="main", TRIALS="128")
    assert len(calls) == 2 and all(c[:2] == ["-m", "mjx_biped.experiments"] for c in calls)
    for c in calls:
        _check_experiments(c[2:])
        assert c[-2:] == ["ppo.num_envs=256", "num_evals=40"]
        assert c[c.index("--trials") + 1] == "128"
    by_folder = {c[c.index("--results") + 1]: c for c in calls}
    assert set(by_folder) == {"results-gaps", "results-stairs"}
    for kind in ("gaps", "stairs"):
        c = by_folder[f"results-{kind}"]
        assert c[c.index("--terrain") + 1] == kind
        names = _members(pathlib.Path(fake_bin["OUT"]) / f"results-{kind}.tgz")
        assert f"results-{kind}/experiment-{kind}.log" in names



def test_experiment_presets_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    # With PRESETS, one cell per terrain and preset: `--presets P` into results-T-P/.
    presets = ["no-curriculum", "stages-1-2", "perturb-large"]
    calls = _run("gpu_experiment_terrains.sh", fake_bin, ["ppo.num_envs=256"], tmp_path,
                 TERRAINS="flat", PRESETS=" ".join(presets),
                 TABLES="ablations perturbations", BUDGET="380", TRIALS="64")
    assert len(calls) == 3
    by_folder = {c[c.index("--results") + 1]: c for c in calls}
    assert set(by_folder) == {f"results-flat-{p}" for p in presets}
    for p in presets:
        c = by_folder[f"results-flat-{p}"]
        _check_experiments(c[2:])
        assert c[c.index("--presets") + 1] == p and c[-1] == "ppo.num_envs=256"
        assert c[2:4] == ["ablations", "perturbations"]
        # the rows the cell trains: the ablation row and, for stages-1-2, the 50 N row too
        rows = experiments.rows_with_presets(
            experiments.rows_of(["ablations", "perturbations"]), [p])
        assert len(rows) == {"no-curriculum": 1, "stages-1-2": 2, "perturb-large": 1}[p]
        names = _members(pathlib.Path(fake_bin["OUT"]) / f"results-flat-{p}.tgz")
        assert f"results-flat-{p}/experiment-flat.log" in names

def test_the_compile_cache_travels_with_the_call(fake_bin: dict[str, str],
                                                 tmp_path: pathlib.Path) -> None:
    # A cache carried in is unpacked once for all cells and packed back once, grown by
    # what the call compiled (here: one entry the stand-in "compiles" into it).
    carried = tmp_path / "carried"
    carried.mkdir()
    (carried / "jit_old-cache").write_text("x")
    with tarfile.open(tmp_path / "jaxcache.tgz", "w:gz") as t:
        t.add(carried / "jit_old-cache", arcname="./jit_old-cache")
    (pathlib.Path(fake_bin["JAX_COMPILATION_CACHE_DIR"])).mkdir()
    (pathlib.Path(fake_bin["JAX_COMPILATION_CACHE_DIR"]) / "jit_new-cache").write_text("y")
    _run("gpu_experiment_terrains.sh", fake_bin, [], tmp_path, TERRAINS="gaps stairs",
         BUDGET="420", JAX_CACHE_IN=str(tmp_path / "jaxcache.tgz"))
    out = pathlib.Path(fake_bin["OUT"])
    assert sorted(n.lstrip("./") for n in _members(out / "jaxcache.tgz") if "cache" in n) == [
        "jit_new-cache", "jit_old-cache"]
    assert sorted(p.name for p in out.iterdir()) == [
        "jaxcache.tgz", "results-gaps.tgz", "results-stairs.tgz"]


def test_a_compile_cache_over_the_limit_keeps_its_newest_entries(tmp_path: pathlib.Path) -> None:
    # Eight 40 kB entries of random bytes (they do not compress), oldest first, under a
    # 150 kB limit: the pack holds the newest that fit, not nothing (the whole cache was lost
    # once it outgrew what a call returns, session 51).
    cache, out = tmp_path / "jaxcache", tmp_path / "out"
    cache.mkdir(), out.mkdir()
    for i in range(8):
        entry = cache / f"jit_f{i}-cache"
        entry.write_bytes(os.urandom(40_000))
        os.utime(entry, (1_700_000_000 + i, 1_700_000_000 + i))
    env = {**os.environ, "OUT": str(out), "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_CACHE_OUT_LIMIT": "150000"}
    script = REPO / "benchmarks" / "jax_cache.sh"
    res = subprocess.run(["bash", "-c", f". {script}; jax_cache_out"], env=env,
                         capture_output=True, text=True, check=True)
    kept = sorted(n.lstrip("./") for n in _members(out / "jaxcache.tgz"))
    assert (out / "jaxcache.tgz").stat().st_size <= 150_000
    assert 1 <= len(kept) <= 3
    assert kept == [f"jit_f{i}-cache" for i in range(8 - len(kept), 8)]  # the newest
    assert f"the newest {len(kept)} of 8 entries" in res.stdout
    # Under the limit everything goes, as before.
    res = subprocess.run(["bash", "-c", f". {script}; jax_cache_out"],
                         env={**env, "JAX_CACHE_OUT_LIMIT": "1000000"},
                         capture_output=True, text=True, check=True)
    assert len([n for n in _members(out / "jaxcache.tgz") if "jit_" in n]) == 8
    assert "8 entries ->" in res.stdout


def test_an_empty_compile_cache_is_not_packed(fake_bin: dict[str, str],
                                              tmp_path: pathlib.Path) -> None:
    _run("gpu_experiment.sh", fake_bin, [], tmp_path, TERRAIN="stairs", BUDGET="480")
    assert sorted(p.name for p in pathlib.Path(fake_bin["OUT"]).iterdir()) == ["results.tgz"]


def test_a_short_first_learning_call_skips_training(fake_bin: dict[str, str],
                                                    tmp_path: pathlib.Path) -> None:
    # 300 s of device time: a training run would be compile only, so none starts.
    work = tmp_path / "work"
    calls = _run("gpu_first_learning.sh", fake_bin, [], tmp_path, WORK=str(work), TOTAL="300")
    assert calls == []
    stages = (work / "stages.txt").read_text()
    assert "training skipped" in stages and "skip train rc=0" in stages
    names = _members(pathlib.Path(fake_bin["OUT"]) / "gpu_first_learning.tgz")
    assert "work/gpu.txt" in names


def _check_speed_call(call: list[str]) -> str:
    """Parse one gpu_speed.sh command with its benchmark's parser; the stage it belongs to."""
    script, argv = pathlib.Path(call[0]).name, call[1:]
    if script == "train_throughput.py":
        args = train_throughput.build_parser().parse_args(argv)
        for batch in args.batch:
            training.resolve_config(args.terrain, args.overrides, num_envs=batch, on_cpu=False)
        return "bf16" if "ppo.network_dtype=bfloat16" in args.overrides else "train"
    if script == "throughput.py":
        args = throughput.build_parser().parse_args(argv)
        check_config(C.with_overrides(C.EnvConfig(), args.overrides))
        if args.no_humanoid:  # the depth stage's second half: with and without depth
            assert args.batch == [8192] and not args.no_depth
            return "depth"
        assert args.batch in ([8192, 4096, 1024], [1024]) and not args.no_humanoid  # issue 2's
        return "env"
    if script == "profile_step.py":
        args = profile_step.build_parser().parse_args(argv)
        assert args.batch == [8192] and "" in args.update_setting  # the defaults' row too
        for setting in args.update_setting:
            words = profile_step.update_overrides(setting)
            assert all(w.startswith("ppo.") for w in words), setting
            training.resolve_config(args.terrain, words, on_cpu=False)
        return "profile"
    if script == "depth_march.py":
        args = depth_march.build_parser().parse_args(argv)
        assert args.batch == 8192
        for k in args.segments:
            check_config(C.with_overrides(C.EnvConfig(), [f"depth.march_segments={k}"]))
        return "depth"
    assert script == "physics_settings.py", call
    args = physics_settings.build_parser().parse_args(argv)
    for setting in [*args.setting, args.reference]:
        C.with_overrides(C.EnvConfig(), physics_settings.parse_setting(setting))
    return "physics"


def test_speed_call(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    work = tmp_path / "work"
    calls = _run("gpu_speed.sh", fake_bin, [], tmp_path, WORK=str(work))
    assert [_check_speed_call(c) for c in calls] == [
        "train", "profile", "depth", "depth", "depth", "bf16", "physics", "env"]
    train = train_throughput.build_parser().parse_args(calls[0][1:])
    assert train.batch == [8192, 4096] and not train.no_compare  # beside raw env and humanoid
    # the depth stage: the wrapper at the default march, then at 32 samples (the crossing
    # window, slower on an H100, is timed only in the image benchmark before them)
    assert [throughput.build_parser().parse_args(c[1:]).overrides for c in calls[3:5]] == [
        [], ["depth.march_samples=32"]]
    assert depth_march.build_parser().parse_args(calls[2][1:]).segments == [0, 8]
    assert physics_settings.build_parser().parse_args(calls[6][1:]).setting == [
        "", "sim.solver_iterations=2", "sim.solver_iterations=1"]
    stages = (work / "stages.txt").read_text().splitlines()
    assert [s.split(" rc=")[0] for s in stages if " rc=" in s] == [
        "train", "profile", "depth", "bf16", "physics", "env"]
    names = _members(pathlib.Path(fake_bin["OUT"]) / "gpu_speed.tgz")
    assert {"work/train.log", "work/physics.log", "work/gpu.txt", "work/stages.txt"} <= set(names)


def test_speed_call_runs_the_stages_asked_for_and_skips_what_time_does_not_allow(
        fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    work = tmp_path / "work"
    calls = _run("gpu_speed.sh", fake_bin, [], tmp_path, WORK=str(work),
                 STAGES="physics profile")
    assert [_check_speed_call(c) for c in calls] == ["profile", "physics"]  # script order
    pathlib.Path(fake_bin["FAKE_LOG"]).unlink()
    calls = _run("gpu_speed.sh", fake_bin, [], tmp_path, WORK=str(work), TOTAL="50")
    assert calls == []  # under MIN_STAGE (60 s) left: nothing starts
    stages = (work / "stages.txt").read_text()
    assert all(f"{name} skipped" in stages for name in ("train", "profile", "depth", "bf16", "physics", "env"))


def test_speed_call_env_batches(fake_bin: dict[str, str], tmp_path: pathlib.Path) -> None:
    calls = _run("gpu_speed.sh", fake_bin, [], tmp_path, WORK=str(tmp_path / "work"),
                 STAGES="env", ENV_BATCHES="1024")
    assert [_check_speed_call(c) for c in calls] == ["env"]
    assert throughput.build_parser().parse_args(calls[0][1:]).batch == [1024]


def test_noise_scale_refuses_bad_input_in_one_line(tmp_path: pathlib.Path, capsys) -> None:
    for argv, words in (([str(tmp_path / "nope")], ["no such run directory"]),
                        ([str(tmp_path), "--guide", "2"], ["--guide must be in 0..1"]),
                        ([str(tmp_path), "--difficulty", "13"], ["difficulty", "1..12"])):
        with pytest.raises(SystemExit) as info:
            noise_scale.main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1 and all(w in err[0] for w in words), err


def test_experiments_memory_parses_and_measures(capsys) -> None:
    # The memory benchmark names a bad preset in one line and reads this process's RSS.
    with pytest.raises(SystemExit) as info:
        experiments_memory.build_parser().parse_args(["--presets", "moon"])
    assert info.value.code == 2 and "invalid choice: 'moon'" in capsys.readouterr().err
    args = experiments_memory.build_parser().parse_args([])
    assert args.presets == ["no-curriculum", "no-stage-2", "no-stage-1"] and not args.keep_compiled
    assert 10 < experiments_memory.resident_mb() < 1e6
