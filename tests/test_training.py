"""Training end to end on the CPU: a tiny train.py run killed after its first checkpoint and
resumed, the run directory it leaves, eval.py on it; plan/config/network units.

The real runs happen in subprocesses (a SIGKILL needs one). Brax's training epoch holds
host callbacks, so JAX cannot cache its compilation on disk: each train.py process compiles
it (~30-60 s here). One killed-and-resumed run therefore serves the smoke, resume and eval
tests. A persistent compilation cache shared by the subprocesses saves the evaluation's
compile in the resumed run and in eval.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shlex
import signal
import struct
import subprocess
import sys
import time

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import matplotlib.image
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs

from mjx_biped import config as config_lib
from mjx_biped import curriculum, evaluation, networks, rewards, training
from mjx_biped.config import CNNConfig, PPOConfig, TrainConfig
from conftest import subprocess_env

REPO = pathlib.Path(__file__).resolve().parent.parent
# subprocess from a process that has JAX threads: fork+exec at once, which is safe
pytestmark = pytest.mark.filterwarnings("ignore:os.fork.. was called:RuntimeWarning")
# 4 envs, 40 env steps per PPO update round, 50 rounds per report: 3 reports of 2000 steps.
TIMESTEPS = 6000
PER_EPOCH = 2000
TINY = [
    "ppo.num_envs=4", "ppo.batch_size=4", "ppo.num_minibatches=2", "ppo.unroll_length=5",
    "ppo.num_updates_per_batch=2", "ppo.policy_hidden=16,16", "ppo.value_hidden=16,16",
    "num_evals=4", "env.terrain.n_levels=2", "env.terrain.n_variants=2",
    "env.termination.time_limit=0.5", "env.depth.enabled=false",
    "eval_variants=2", "eval_trials=2", "eval_time_limit=2",
]
TRAIN = [sys.executable, "train.py", "--terrain", "flat", "--timesteps", str(TIMESTEPS),
         "--no-progress", *TINY]


def _metrics(run: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def _tb_scalars(folder: pathlib.Path) -> list[tuple[str, int, float]]:
    """(tag, step, value) of every scalar in the TFRecord event files under `folder`."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        pos = 0
        while pos + 12 <= len(data):
            (length,) = struct.unpack("<Q", data[pos:pos + 8])
            record = data[pos + 12:pos + 12 + length]
            pos += 12 + length + 4
            event = event_pb2.Event.FromString(record)
            for value in event.summary.value:
                out.append((value.tag, int(event.step), float(value.simple_value)))
    return out


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return tmp_path_factory.mktemp("jax_cache")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, cache: pathlib.Path) -> dict:
    """train.py killed (SIGKILL) right after its first checkpoint, then --resume'd to the end."""
    root = tmp_path_factory.mktemp("train")
    run_dir = root / "flat-run"
    log = open(root / "first.log", "w")
    proc = subprocess.Popen([*TRAIN, "--run-dir", str(run_dir)], cwd=REPO,
                            env=subprocess_env(cache),
                            stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + 600
    steps: list[int] = []
    while time.time() < deadline and proc.poll() is None:
        steps = training._finished_steps(run_dir / "checkpoints")
        if steps:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    log.close()
    assert steps, (root / "first.log").read_text()[-3000:]
    killed = {"steps": training._finished_steps(run_dir / "checkpoints"),
              "rows": _metrics(run_dir), "returncode": proc.returncode}
    resumed = subprocess.run([*TRAIN[:2], "--resume", "--run-dir", str(run_dir), "--no-progress"],
                             cwd=REPO, env=subprocess_env(cache), capture_output=True,
                             text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    return {"dir": run_dir, "killed": killed, "resumed": resumed}


def test_smoke_run_directory(run: dict) -> None:
    """config.json, orbax checkpoints, metrics.jsonl, TensorBoard and curve.png, with numbers."""
    d = run["dir"]
    expected = training.resolve_config("flat", TINY, timesteps=TIMESTEPS, on_cpu=True)
    assert training.load_config(d / "config.json") == expected
    assert expected.ppo.num_envs == 4 and expected.env.terrain.n_levels == 2

    assert training._finished_steps(d / "checkpoints") == [2000, 4000, 6000]
    assert not list((d / "checkpoints").glob("*tmp*"))

    rows = _metrics(d)
    assert [r["step"] for r in rows] == [0, 2000, 4000, 6000]
    for r in rows:
        assert 0.0 <= r["eval/distance_pct"] <= 100.0
        lo, hi = r["eval/distance_pct_ci95"]
        assert lo <= r["eval/distance_pct"] <= hi
        assert r["eval/trials"] == 2
    for r in rows[1:]:
        for term in rewards.REWARD_TERMS:
            assert np.isfinite(r[f"train/reward/{term}"])
        # 0.5 s episodes of 60 control steps, guided (no falls), no success in 0.5 s
        assert r["train/length"] == pytest.approx(60.0)
        assert r["train/timeout"] == pytest.approx(1.0)
        assert r["train/fall"] == pytest.approx(0.0) and r["train/success"] == pytest.approx(0.0)
        assert r["train/sum_reward"] > 0
        assert r["levels/difficulty"] == 1.0 and r["levels/guide"] == 1.0
        assert r["levels/perturb"] == 50.0
        assert r["sps"] > 0
        # every Brax loss metric we keep arrives under its name (a rename in Brax would
        # drop a column silently), finite and consistent with its siblings
        for name in training._LOSSES:
            assert np.isfinite(r[f"loss/{name}"]), name
        assert r["loss/policy_dist_min_std"] <= r["loss/policy_dist_mean_std"]
        assert r["loss/policy_dist_mean_std"] <= r["loss/policy_dist_max_std"]
        assert r["loss/policy_dist_min_loc"] < r["loss/policy_dist_max_loc"]

    image = matplotlib.image.imread(d / "curve.png")
    assert image.shape[:2] == (800, 700)  # 7 x 8 in at 100 dpi: distance, reward, levels
    assert float(image[..., :3].std()) > 0.05  # not a blank canvas

    scalars = _tb_scalars(d / "tb")
    dist = {step: v for tag, step, v in scalars if tag == "eval/distance_pct"}
    assert set(dist) == {0, 2000, 4000, 6000}
    assert dist[6000] == pytest.approx(rows[-1]["eval/distance_pct"], rel=1e-5, abs=1e-6)
    assert {"train/sum_reward", "train/reward/goal", "levels/difficulty", "sps"} <= {
        tag for tag, _, _ in scalars}


def test_a_run_names_every_card_it_trained_on() -> None:
    """A resume on another card adds it; the same card is not repeated; an old checkpoint
    without the list says its earlier calls went unrecorded rather than guess."""
    assert training.trained_on(None, "NVIDIA H100") == ["NVIDIA H100"]
    h100 = {"cards": ["NVIDIA H100"]}
    assert training.trained_on(h100, "NVIDIA H100") == ["NVIDIA H100"]
    assert training.trained_on(h100, "NVIDIA H200") == ["NVIDIA H100", "NVIDIA H200"]
    both = {"cards": ["NVIDIA H100", "NVIDIA H200"]}
    assert training.trained_on(both, "NVIDIA H100") == ["NVIDIA H100", "NVIDIA H200"]
    assert training.trained_on({}, "cpu") == [training.UNRECORDED_CARD, "cpu"]


def test_kill_and_resume_continues(run: dict) -> None:
    """After a SIGKILL: the step count continues from the checkpoint, params restored exactly."""
    d, killed = run["dir"], run["killed"]
    assert killed["returncode"] == -signal.SIGKILL
    last = killed["steps"][-1]
    assert 2000 <= last < TIMESTEPS  # killed mid-run, after at least one checkpoint
    assert f"resuming at step {last:,}" in run["resumed"].stderr

    resumes = [json.loads(x) for x in (d / "resumes.jsonl").read_text().splitlines()]
    assert len(resumes) == 1 and resumes[0]["step"] == last
    raw, levels, meta = training.read_checkpoint(d / "checkpoints" / f"{last:012d}")
    assert meta["step"] == last and meta["total_steps"] == TIMESTEPS
    cfg = training.load_config(d / "config.json")
    ours = training.params_digest(training.params_from_checkpoint(raw, cfg, meta))
    assert resumes[0]["restored_digest"] == ours == meta["params_digest"]
    assert resumes[0]["equal"] is True
    # Both calls ran here, so the run names this one card, once; the resume line names it.
    assert meta["cards"] == [training.device_kind()] == [resumes[0]["card"]]

    # Metrics continue from the checkpoint: each report once, in order, to the same total.
    steps = [r["step"] for r in _metrics(d)]
    assert steps == sorted(set(steps)) and steps[-1] == TIMESTEPS
    assert steps[steps.index(last) + 1] == last + PER_EPOCH
    assert max(r["wall_s"] for r in _metrics(d)) >= meta["wall_s"]
    # The step-0 line (written when the first epoch ends) carries the time training
    # started: the first report comes at least that epoch's duration (steps / sps) later.
    first = _metrics(d)[:2]
    assert first[0]["step"] == 0 and first[1]["step"] == PER_EPOCH
    assert first[1]["wall_s"] - first[0]["wall_s"] >= 0.99 * PER_EPOCH / first[1]["sps"]

    # The checkpoint's curriculum slot holds every env's levels, reported by the wrapper.
    assert meta["curriculum_levels"]["source"] == "captured"
    assert meta["curriculum_levels"]["num_envs"] == 4
    assert set(levels) == {"difficulty", "guide", "perturb", "stage", "streak"}
    assert np.asarray(levels["difficulty"]).tolist() == [1, 1, 1, 1]
    assert np.allclose(levels["guide"], 1.0) and np.allclose(levels["perturb"], 50.0)


def test_eval_cli_on_the_checkpoint(run: dict, cache: pathlib.Path,
                                    tmp_path: pathlib.Path) -> None:
    """eval.py prints the distance percentage and writes the JSON and an MP4."""
    out_json, out_mp4 = tmp_path / "result.json", tmp_path / "walk.mp4"
    env = {k: v for k, v in subprocess_env(cache).items() if k != "MUJOCO_GL"}
    res = subprocess.run([sys.executable, "eval.py", str(run["dir"]), "--trials", "2",
                          "--variants", "1", "--time-limit", "4",
                          "--json", str(out_json), "--video", str(out_mp4)],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    result = json.loads(out_json.read_text())
    assert result["step"] == TIMESTEPS and result["trials"] == 2
    assert result["difficulty"] == 10 and result["layout"] == "eval" and result["perturb"] == 0
    assert result["sample_actions"] is False  # the policy's mode, the paper's evaluation
    # --variants 1: both trials on one sample (the run's eval_variants is 4); --time-limit 4.
    assert result["terrain_samples"] == 1 and result["time_limit_s"] == 4.0
    assert 0.0 <= result["distance_pct"] <= 100.0
    assert sum(result["histogram"]) == 2
    assert np.mean(result["per_trial_distance_pct"]) == pytest.approx(result["distance_pct"],
                                                                       abs=1e-3)
    assert f"distance: {result['distance_pct']:.1f}% of the path" in res.stdout
    assert "histogram: 0% |" in res.stdout

    frames = imageio.mimread(out_mp4, memtest=False)
    assert len(frames) >= 4 and frames[0].shape == (360, 640, 3)
    assert float(np.std(frames[0])) > 1.0  # the scene, not a black frame


def test_load_policy_of_a_step_directory(run: dict) -> None:
    """A single checkpoint directory loads: the run's config and a deterministic policy."""
    policy, cfg = training.load_checkpoint_policy(run["dir"] / "checkpoints" / "000000002000")
    assert cfg == training.load_config(run["dir"] / "config.json")
    assert cfg.env.path_obs.lookahead  # the CPU profile's path command: 51 + 6 numbers
    obs = {"state": jnp.zeros((3, 51 + cfg.env.path_obs.size))}
    action = policy(obs, jax.random.PRNGKey(0))
    assert action.shape == (3, 12)
    assert np.all(np.abs(np.asarray(action)) <= 1.0)
    assert np.allclose(action, policy(obs, jax.random.PRNGKey(1)))  # deterministic


def test_sampled_actions_of_a_checkpoint(run: dict, tmp_path: pathlib.Path,
                                         capsys: pytest.CaptureFixture) -> None:
    """deterministic=False draws actions as training does; eval.py --sample-actions uses it."""
    policy, cfg = training.load_checkpoint_policy(run["dir"], deterministic=False)
    obs = {"state": jnp.zeros((3, 51 + cfg.env.path_obs.size))}
    a0, a1 = (np.asarray(policy(obs, jax.random.PRNGKey(k))) for k in (0, 1))
    assert a0.shape == (3, 12) and np.all(np.abs(a0) <= 1.0)
    assert np.allclose(a0, policy(obs, jax.random.PRNGKey(0)))  # the key decides the draw
    assert not np.allclose(a0, a1)
    assert not np.allclose(a0[0], a0[1])  # each env of a batch draws its own noise
    # A tiny std multiplier draws (almost) the mode; the config returned carries it.
    mode, _ = training.load_checkpoint_policy(run["dir"])
    near, near_cfg = training.load_checkpoint_policy(run["dir"], deterministic=False,
                                                     action_std_scale=1e-4)
    key = jax.random.PRNGKey(0)
    assert near_cfg.ppo.action_std_scale == 1e-4 and cfg.ppo.action_std_scale == 1.0
    assert np.allclose(near(obs, key), mode(obs, key), atol=1e-3)
    with pytest.raises(ValueError, match="action_std_scale must be a finite number > 0"):
        training.load_checkpoint_policy(run["dir"], action_std_scale=0.0)

    out = tmp_path / "sampled.json"
    assert evaluation.main([str(run["dir"]), "--trials", "2", "--variants", "1",
                            "--time-limit", "1", "--sample-actions", "--json", str(out)]) == 0
    assert "actions sampled from the policy" in capsys.readouterr().err
    result = json.loads(out.read_text())
    assert result["sample_actions"] is True and result["trials"] == 2
    assert 0.0 <= result["distance_pct"] <= 100.0


def test_eval_at_several_guide_levels(run: dict, tmp_path: pathlib.Path,
                                      capsys: pytest.CaptureFixture) -> None:
    """eval.py --guide 0,1: each level in turn, with the numbers it gives alone, then a table
    of them; the JSON holds one result per level."""
    common = [str(run["dir"]), "--trials", "2", "--variants", "1", "--time-limit", "1"]
    ladder, one = tmp_path / "ladder.json", tmp_path / "one.json"
    assert evaluation.main(common + ["--guide", "0,1", "--json", str(ladder)]) == 0
    printed = capsys.readouterr().out
    got = json.loads(ladder.read_text())
    assert got["guide_levels"] == [0.0, 1.0] and got["step"] == TIMESTEPS
    assert [r["guide"] for r in got["results"]] == [0.0, 1.0]
    assert evaluation.main(common + ["--guide", "1", "--json", str(one)]) == 0
    alone = json.loads(one.read_text())
    assert alone["guide"] == 1.0 and "results" not in alone  # one level: the usual JSON
    for key in ("distance_pct", "fall_rate", "per_trial_distance_pct", "guide_joint_share"):
        assert alone[key] == got["results"][1][key], key
    assert got["results"][1]["guide_joint_share"] > 0 == got["results"][0]["guide_joint_share"]
    table = printed[printed.index("guide ladder (flat d10, 2 trials):"):].splitlines()[:4]
    assert table[1].split()[:2] == ["guide", "f"] and table[3].split()[0] == "1"
    for row, r in zip(table[2:], got["results"]):
        assert row.split()[:2] == [f"{r['guide']:g}", f"{r['distance_pct']:.1f}"], row


# ---- units ------------------------------------------------------------------------------


def test_budget_note_says_the_first_epoch_must_fit() -> None:
    assert training.budget_note(2_293_760, 0.0) is None  # no budget, nothing to say
    note = training.budget_note(2_293_760, 400.0)
    assert note is not None and "400 s" in note and "2,293,760 steps" in note
    assert "num_evals" in note  # the lever


def test_decay_note_says_how_long_a_continuous_decay_takes() -> None:
    """The paper's x0.995 per episode needs 598 stage-2 episodes per env to take f from 1
    under 0.05; at 256 envs a 25.6M-step run ends stage 2 only with episodes under 167 steps."""
    cfg = training.resolve_config("flat", ["ppo.num_envs=256"], on_cpu=False)
    assert training.decay_note(cfg, 25_559_040) is None  # the full curriculum decays on success
    decay = training.resolve_config("flat", ["ppo.num_envs=256"], ablation="continuous-decay",
                                    on_cpu=False)
    assert curriculum.continuous_decay_episodes(decay.env) == 598  # 0.995^598 = 0.0499
    assert 0.995 ** 597 >= 0.05 > 0.995 ** 598
    note = training.decay_note(decay, 25_559_040)
    assert note is not None and "598 episodes per env" in note
    assert "under 167 steps" in note  # 25,559,040 / 256 / 598 = 167.0
    assert "continuous_decay=R" in note  # the lever
    fast = training.resolve_config("flat", ["env.curriculum.continuous_decay=0.9"],
                                   ablation="continuous-decay", on_cpu=False)
    assert curriculum.continuous_decay_episodes(fast.env) == 29  # 0.9^28 = 0.052, 0.9^29 = 0.047
    held = training.resolve_config("flat", ["env.curriculum.hold_guide=true"],
                                   ablation="continuous-decay", on_cpu=False)
    assert curriculum.continuous_decay_episodes(held.env) is None  # a held guide never decays


def test_time_budget_stops_before_an_overrunning_epoch() -> None:
    assert not training.over_budget(100.0, 50.0, 0.0)  # 0 = no budget
    assert not training.over_budget(100.0, 50.0, 150.0)  # the next epoch ends on time
    assert training.over_budget(100.0, 50.1, 150.0)  # it would end past the budget
    assert training.over_budget(200.0, 1.0, 150.0)


def test_the_compile_clock_counts_xla_compiles_once() -> None:
    """What the time budget takes out of an epoch before taking it as the next one's."""
    import time

    clock = training.CompileClock()
    for span in ((0.0, 10.0), (5.0, 12.0), (20.0, 25.0)):  # two compiles overlapping
        clock._listen(clock.EVENT, *span)
    clock._listen("/jax/some/other_event", 0.0, 30.0)  # not a compile: ignored
    assert clock.seconds_between(0.0, 30.0) == 17.0  # the union: 12 + 5
    assert clock.seconds_between(6.0, 22.0) == 8.0  # clipped to the window: 6 + 2
    assert clock.seconds_between(13.0, 19.0) == 0.0
    assert clock.seconds_between(21.0, 30.0) == 4.0  # the spans before 21 are forgotten
    assert clock._spans == [(20.0, 25.0)]
    # JAX's own event, under this JAX: a fresh program compiled inside the window counts.
    with training.CompileClock() as clock:
        start = time.time()
        jax.jit(lambda x: jnp.sin(x) * 3.25 + jnp.cos(x))(jnp.arange(7.0)).block_until_ready()
        inside = clock.seconds_between(start, time.time())
    assert 0.0 < inside < time.time() - start + 1e-6
    assert clock._listen not in jax._src.monitoring.get_event_time_span_listeners()


def test_stop_at_target_after_the_first_evaluation_reaching_it() -> None:
    assert not training.reached_target(99.0, 0.0)  # 0 = no target
    assert not training.reached_target(57.5, 57.6)
    assert training.reached_target(57.6, 57.6) and training.reached_target(80.0, 57.6)


def test_plan_matches_brax_arithmetic() -> None:
    """Env steps per update round, per report and in total, as ppo.train computes them."""
    cfg = TrainConfig()
    plan = training.make_plan(cfg)
    assert plan.steps_per_training_step == 256 * 20 * 32 == 163_840
    assert plan.epochs == 19
    assert plan.steps_per_epoch == 33 * 163_840  # ceil(1e8 / (19 * 163840)) = 33
    assert plan.total == 19 * 33 * 163_840 >= cfg.ppo.num_timesteps
    small = config_lib.with_overrides(cfg, TINY + [f"ppo.num_timesteps={TIMESTEPS}"])
    plan = training.make_plan(small)
    assert (plan.steps_per_training_step, plan.steps_per_epoch, plan.epochs) == (40, 2000, 3)
    assert plan.remaining_epochs(2000) == 2 and plan.remaining_epochs(6000) == 0


def test_resolve_config_layers() -> None:
    """CPU profile only on CPU; preset, then overrides, then flags, later winning."""
    gpu = training.resolve_config("stairs", on_cpu=False)
    assert gpu.ppo == PPOConfig() and gpu.env.terrain.kind == "stairs"
    cpu = training.resolve_config("stairs", on_cpu=True)
    assert (cpu.ppo.num_envs, cpu.ppo.num_timesteps, cpu.eval_trials) == (32, 300_000, 16)
    cfg = training.resolve_config("gaps", ["ppo.num_envs=64", "env.curriculum.stage3=true"],
                                  num_envs=16, seed=3, ablation="no-stage-2", on_cpu=True)
    assert cfg.ppo.num_envs == 16 and cfg.seed == 3 and cfg.ablation == "no-stage-2"
    assert cfg.env.curriculum.stage2 is False  # from the preset
    assert cfg.env.curriculum.stage3 is True  # the override beats the preset
    with pytest.raises(training.UsageError, match="multiple of ppo.num_envs"):
        training.resolve_config("flat", num_envs=48, on_cpu=True)  # 32 * 8 = 256 % 48


def test_cpu_depth_notice_names_a_cnn_that_parses() -> None:
    """Depth on a CPU with the default CNN gets a one-line note whose overrides, typed as it
    prints them, give the one-layer CNN (and then no note); no note otherwise."""
    depth = training.resolve_config("flat", ["env.depth.enabled=true"], on_cpu=True)
    notice = training.cpu_depth_notice(depth, on_cpu=True)
    assert notice is not None and "\n" not in notice
    assert training.cpu_depth_notice(depth, on_cpu=False) is None
    blind = training.resolve_config("flat", on_cpu=True)  # the CPU profile: depth off
    assert training.cpu_depth_notice(blind, on_cpu=True) is None
    typed = shlex.split(notice.split(": ")[-1])
    assert typed == list(training.CPU_DEPTH_CNN)
    small = training.resolve_config("flat", ["env.depth.enabled=true", *typed], on_cpu=True)
    assert small.ppo.cnn == config_lib.CNNConfig(channels=(8,), kernels=(8,), strides=(8,),
                                                 pool="none")
    assert training.cpu_depth_notice(small, on_cpu=True) is None


class _Captured(Exception):
    pass


@pytest.fixture
def brax_kwargs(monkeypatch: pytest.MonkeyPatch) -> list[dict]:
    """Brax's ppo.train replaced by one that records its keyword arguments and stops.

    The evaluation rollout's ahead-of-time compile is skipped too: training.train starts it
    in a thread, which would go on compiling (~30 s of both cores) through the next tests.
    """
    from brax.training.agents.ppo import train as brax_ppo

    seen: list[dict] = []

    def fake_train(**kwargs):
        seen.append(kwargs)
        raise _Captured

    monkeypatch.setattr(brax_ppo, "train", fake_train)
    monkeypatch.setattr(evaluation.Evaluator, "compile", lambda self, policy_fn: None)
    return seen


def test_learning_rate_schedule_reaches_brax_ppo(tmp_path: pathlib.Path,
                                                 brax_kwargs: list[dict]) -> None:
    """ppo.learning_rate_schedule / ppo.desired_kl arrive in Brax's ppo.train as its own
    values (ADAPTIVE_KL or None), and a bad one is a one-line usage error."""
    from brax.training.agents.ppo import optimizer as ppo_optimizer

    for name, brax_name in training.LR_SCHEDULES.items():
        ppo_optimizer.LRSchedule(brax_name or "NONE")  # every value is one Brax knows
    seen = brax_kwargs
    for overrides, expected in (([], (None, 0.01)),
                                (["ppo.learning_rate_schedule=adaptive_kl", "ppo.desired_kl=0.02"],
                                 ("ADAPTIVE_KL", 0.02))):
        cfg = training.resolve_config("flat", TINY + overrides, timesteps=TIMESTEPS, on_cpu=True)
        with pytest.raises(_Captured):
            training.train(cfg, tmp_path / f"run{len(seen)}")
        assert (seen[-1]["learning_rate_schedule"], seen[-1]["desired_kl"]) == expected
    for bad, fragment in (("ppo.learning_rate_schedule=cosine", "one of none, adaptive_kl"),
                          ("ppo.desired_kl=0", "ppo.desired_kl must be > 0"),
                          ("ppo.learning_rate=-1", "ppo.learning_rate must be > 0")):
        with pytest.raises(training.UsageError, match=fragment):
            training.resolve_config("flat", [bad], on_cpu=True)


def test_obs_std_floor_reaches_brax_ppo(tmp_path: pathlib.Path,
                                        brax_kwargs: list[dict]) -> None:
    """ppo.obs_std_floor arrives as Brax's normalize_observations_std_eps (its square), and
    the normaliser then floors a constant dimension's std at it."""
    seen = brax_kwargs
    for overrides, eps in (([], 0.0), (["ppo.obs_std_floor=0.05"], 0.0025)):
        cfg = training.resolve_config("flat", TINY + overrides, timesteps=TIMESTEPS, on_cpu=True)
        with pytest.raises(_Captured):
            training.train(cfg, tmp_path / f"run{len(seen)}")
        assert seen[-1]["normalize_observations_std_eps"] == pytest.approx(eps)
    state = running_statistics.init_state({"state": specs.Array((2,), jnp.float32)},
                                          std_eps=0.0025)
    batch = {"state": jnp.stack([jnp.zeros(64), jnp.linspace(-1.0, 1.0, 64)], axis=-1)}
    std = running_statistics.update(state, batch).std["state"]
    assert float(std[0]) == pytest.approx(0.05, rel=1e-4)  # constant: the floor, not 1e-6
    for bad in ("-0.1", "nan"):
        with pytest.raises(training.UsageError, match="ppo.obs_std_floor: must be >= 0"):
            training.resolve_config("flat", [f"ppo.obs_std_floor={bad}"], on_cpu=True)


def test_network_factory_state_mlp_and_pixel_cnn() -> None:
    """An MLP on the normalised state; with a "pixels/" key, a CNN on it beside the state."""
    factory = networks.network_factory(PPOConfig(policy_hidden=(8,), value_hidden=(8,)))
    norm = running_statistics.init_state({"state": specs.Array((51,), jnp.float32)})
    obs = {"state": jnp.ones((3, 51)), "pixels/depth": jnp.full((3, 48, 48, 1), 0.5)}
    shapes = {"state": (51,), "pixels/depth": (48, 48, 1)}
    for size in ({"state": (51,)}, shapes):
        net = factory(size, 12, preprocess_observations_fn=running_statistics.normalize)
        key = jax.random.PRNGKey(0)
        p, v = net.policy_network.init(key), net.value_network.init(key)
        logits = net.policy_network.apply(norm, p, obs)
        value = net.value_network.apply(norm, v, obs)
        assert logits.shape == (3, 24) and value.shape == (3,)  # loc and scale per joint
        convs = [k for k in jax.tree_util.tree_flatten_with_path(p)[0]
                 if "Conv" in jax.tree_util.keystr(k[0])]
        assert bool(convs) == ("pixels/depth" in size)
        if "pixels/depth" in size:  # the image changes the output: the CNN reads it
            blank = {**obs, "pixels/depth": jnp.zeros_like(obs["pixels/depth"])}
            other = net.policy_network.apply(norm, p, blank)
            assert float(jnp.max(jnp.abs(other - logits))) > 1e-6
    with pytest.raises(ValueError, match="activation"):
        networks.network_factory(PPOConfig(activation="nope"))


def test_cnn_layout_follows_ppo_cnn() -> None:
    """ppo.cnn sets the convolutions (kernel shapes and strides) and the pooling; a bad
    layout is a ValueError from the factory and a one-line UsageError naming the key."""
    norm = running_statistics.init_state({"state": specs.Array((51,), jnp.float32)})
    shapes = {"state": (51,), "pixels/depth": (48, 48, 1)}
    obs = {"state": jnp.zeros((2, 51)), "pixels/depth": jnp.full((2, 48, 48, 1), 0.5)}

    def policy_params(cnn: config_lib.CNNConfig) -> tuple[dict, dict]:
        net = networks.network_factory(PPOConfig(policy_hidden=(8,), value_hidden=(8,),
                                                 cnn=cnn))(
            shapes, 12, preprocess_observations_fn=running_statistics.normalize)
        p = net.policy_network.init(jax.random.PRNGKey(0))
        assert net.policy_network.apply(norm, p, obs).shape == (2, 24)
        flat = {jax.tree_util.keystr(k): v.shape
                for k, v in jax.tree_util.tree_flatten_with_path(p)[0]}
        return ({k: v for k, v in flat.items() if "Conv" in k and "kernel" in k},
                {k: v for k, v in flat.items() if "hidden_0" in k and "kernel" in k})

    convs, dense = policy_params(config_lib.CNNConfig())
    assert sorted(convs.values()) == sorted([(5, 5, 1, 16), (3, 3, 16, 32), (3, 3, 32, 32)])
    assert list(dense.values()) == [(32 + 51, 8)]  # average-pooled: one number per channel
    # Two convolutions, strides 4 and 2, flattened: 48 / 4 / 2 = 6, so 6 x 6 x 8 features.
    convs, dense = policy_params(config_lib.CNNConfig(channels=(4, 8), kernels=(3, 3),
                                                      strides=(4, 2), pool="none"))
    assert sorted(convs.values()) == sorted([(3, 3, 1, 4), (3, 3, 4, 8)])
    assert list(dense.values()) == [(6 * 6 * 8 + 51, 8)]
    for bad, words in ((dict(channels=(16, 32)), "one entry per convolution"),
                       (dict(strides=(2, 0, 1)), "ppo.cnn.strides"),
                       (dict(channels=()), "ppo.cnn.channels"),
                       (dict(pool="mean"), "spatial_softmax")):
        with pytest.raises(ValueError, match=words):
            networks.network_factory(PPOConfig(cnn=config_lib.CNNConfig(**bad)))
    with pytest.raises(training.UsageError, match="ppo.cnn.pool"):
        training.resolve_config("flat", ["ppo.cnn.pool=mean"], on_cpu=True)
    cfg = training.resolve_config("flat", ["ppo.cnn.strides=2,2,2"], on_cpu=True)
    assert cfg.ppo.cnn.strides == (2, 2, 2)


def test_action_std_scale_multiplies_the_exploration_std_only() -> None:
    """ppo.action_std_scale scales the Gaussian's std; the mean (evaluation's action) is kept."""
    shapes = {"state": (51,), "pixels/depth": (48, 48, 1)}
    norm = running_statistics.init_state({"state": specs.Array((51,), jnp.float32)})
    obs = {"state": jnp.ones((2, 51)), "pixels/depth": jnp.full((2, 48, 48, 1), 0.5)}
    for size in ({"state": (51,)}, shapes):
        nets = [networks.network_factory(PPOConfig(policy_hidden=(8,), value_hidden=(8,),
                                                   action_std_scale=s))(
            size, 12, preprocess_observations_fn=running_statistics.normalize)
            for s in (1.0, 0.25)]
        p = nets[0].policy_network.init(jax.random.PRNGKey(0))
        logits = nets[0].policy_network.apply(norm, p, obs)
        dists = [n.parametric_action_distribution.create_dist(logits) for n in nets]
        assert np.allclose(dists[1].scale, 0.25 * dists[0].scale)
        assert 0.6 < float(jnp.mean(dists[0].scale)) < 0.8  # Brax's softplus(~0) = 0.69
        modes = [n.parametric_action_distribution.mode(logits) for n in nets]
        assert np.array_equal(modes[0], modes[1])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="action_std_scale must be a finite number > 0"):
            networks.network_factory(PPOConfig(action_std_scale=bad))
    with pytest.raises(training.UsageError, match="ppo.action_std_scale"):
        training.resolve_config("flat", ["ppo.action_std_scale=0"], on_cpu=True)


def test_obs_clip_bounds_the_normalised_state_the_networks_see() -> None:
    """ppo.obs_clip=c: a state c' > c running stds out reads as c; inside +-c nothing changes;
    the same for the state-only and the vision networks, the policy and the value."""
    norm = running_statistics.init_state({"state": specs.Array((51,), jnp.float32)})
    far, edge, inside = (jnp.full((2, 51), v) for v in (30.0, 5.0, 2.0))
    pixels = {"pixels/depth": jnp.full((2, 48, 48, 1), 0.5)}
    for size in ({"state": (51,)}, {"state": (51,), "pixels/depth": (48, 48, 1)}):
        extra = pixels if len(size) > 1 else {}
        nets = [networks.network_factory(PPOConfig(policy_hidden=(8,), value_hidden=(8,),
                                                   obs_clip=c))(
            size, 12, preprocess_observations_fn=running_statistics.normalize)
            for c in (0.0, 5.0)]
        p = nets[0].policy_network.init(jax.random.PRNGKey(0))
        v = nets[0].value_network.init(jax.random.PRNGKey(1))

        def out(net, state):
            obs = {"state": state, **extra}
            return (net.policy_network.apply(norm, p, obs), net.value_network.apply(norm, v, obs))

        for a, b in zip(out(nets[1], far), out(nets[0], edge)):
            np.testing.assert_allclose(a, b, rtol=1e-6)  # clipped to the edge
        for a, b in zip(out(nets[1], inside), out(nets[0], inside)):
            np.testing.assert_allclose(a, b, rtol=1e-6)  # untouched inside
        assert not np.allclose(out(nets[0], far)[0], out(nets[0], edge)[0])  # off by default
    with pytest.raises(training.UsageError, match="ppo.obs_clip: must be >= 0"):
        training.resolve_config("flat", ["ppo.obs_clip=-1"], on_cpu=True)


def test_bfloat16_networks_compute_in_bfloat16_on_float32_parameters() -> None:
    """Mixed precision: the same float32 parameters, bfloat16 matmuls, float32 out and grads."""
    # A one-layer CNN exercises the same bfloat16 convolution path as the default's three
    # (8 s here against 14 s alone; the 110-135 s this test took in the whole file came from
    # the compile threads that brax_kwargs now stops leaking).
    small = dict(policy_hidden=(32,), value_hidden=(32,),
                 cnn=CNNConfig(channels=(4,), kernels=(8,), strides=(8,)))
    shapes = {"state": (51,), "pixels/depth": (48, 48, 1)}
    norm = running_statistics.init_state({"state": specs.Array((51,), jnp.float32)})
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    obs = {"state": jax.random.normal(keys[0], (3, 51)),
           "pixels/depth": jax.random.uniform(keys[1], (3, 48, 48, 1))}
    for size in ({"state": (51,)}, shapes):
        full, half = (networks.network_factory(PPOConfig(**small, network_dtype=d))(
            size, 12, preprocess_observations_fn=running_statistics.normalize)
            for d in ("float32", "bfloat16"))
        p = full.policy_network.init(jax.random.PRNGKey(0))
        # the parameters (so checkpoints, the optimiser and export) are float32 either way
        same = jax.tree_util.tree_map(lambda a, b: a.dtype == b.dtype == jnp.float32
                                      and bool(jnp.all(a == b)), p,
                                      half.policy_network.init(jax.random.PRNGKey(0)))
        assert all(jax.tree_util.tree_leaves(same))
        ref = full.policy_network.apply(norm, p, obs)
        out = half.policy_network.apply(norm, p, obs)
        assert out.dtype == jnp.float32
        # bfloat16 keeps 8 mantissa bits: outputs of order 1 agree to about 1e-2, not 1e-6
        err = float(jnp.max(jnp.abs(out - ref)))
        assert 1e-6 < err < 0.05 * float(jnp.max(jnp.abs(ref))), err
        jaxpr = str(jax.make_jaxpr(lambda q: half.policy_network.apply(norm, q, obs))(p))
        assert "bf16[3,32]" in jaxpr  # the hidden layer runs in bfloat16
        if "pixels/depth" in size:  # and so does the convolution (48 / stride 8 = 6)
            assert "bf16[3,6,6,4]" in jaxpr
        v = half.value_network.init(jax.random.PRNGKey(0))
        grads = jax.grad(lambda q: jnp.sum(half.value_network.apply(norm, q, obs)))(v)
        leaves = jax.tree_util.tree_leaves(grads)
        assert all(g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g))) for g in leaves)
        assert any(float(jnp.max(jnp.abs(g))) > 0 for g in leaves)
    with pytest.raises(ValueError, match="valid: float32, bfloat16"):
        networks.network_factory(PPOConfig(network_dtype="float16"))
    with pytest.raises(training.UsageError, match="ppo.network_dtype"):
        training.resolve_config("flat", ["ppo.network_dtype=fp8"], on_cpu=True)


def test_experiments_extend_a_finished_run_by_its_per_call_settings(
        run: dict, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """ppo.num_timesteps=N on a resumed run extends it, as --timesteps does: the saved
    config would otherwise drop it without a word and report the run complete."""
    import shutil

    from mjx_biped import experiments

    layout = experiments.Layout(tmp_path / "results")
    shutil.copytree(run["dir"], layout.run("flat", "full", 0, "blind"))
    calls: list = []
    monkeypatch.setattr(training, "train", lambda cfg, run_dir, resume, checkpoint, **kw:
                        calls.append((cfg, resume, checkpoint["step"])))
    experiments.train_run(layout, "flat", "full", 0, "blind",
                          [f"ppo.num_timesteps={3 * TIMESTEPS}", "stop_at_pct=50"], None, None,
                          None, lambda line: None)
    (cfg, resume, step), = calls
    assert resume and step == TIMESTEPS
    assert cfg.ppo.num_timesteps == 3 * TIMESTEPS and cfg.stop_at_pct == 50.0
    saved = training.load_config(run["dir"] / "config.json")
    assert cfg.ppo.num_envs == saved.ppo.num_envs and cfg.env == saved.env  # the rest: saved
    # both ways of naming the length at once: refused, nothing trained
    with pytest.raises(SystemExit) as info:
        experiments.main(["main", "--terrain", "flat", "--results", str(tmp_path / "results"),
                          "--timesteps", "10", f"ppo.num_timesteps={3 * TIMESTEPS}"])
    assert info.value.code == 2 and len(calls) == 1


def test_experiments_evaluate_and_report_a_finished_run(run: dict, tmp_path: pathlib.Path
                                                        ) -> None:
    """The experiments command on a complete run: no retraining, a record, PAPER.md."""
    import shutil

    from mjx_biped import experiments

    layout = experiments.Layout(tmp_path / "results")
    shutil.copytree(run["dir"], layout.run("flat", "full", 0, "blind"))
    said: list[str] = []
    before = training._finished_steps(layout.run("flat", "full", 0, "blind") / "checkpoints")
    experiments.train_run(layout, "flat", "full", 0, "blind", [], None, None, None, said.append)
    assert "complete" in said[-1]
    assert training._finished_steps(layout.run("flat", "full", 0, "blind")
                                    / "checkpoints") == before
    row = experiments.TABLES["main"][0]
    # As many trials as the export's walk picture runs: it reuses this evaluation's compile.
    trials = experiments.WALK_TRIALS
    rec = experiments.evaluate_row(layout, "flat", row, 0, "blind", trials, "test", said.append)
    assert rec["env_steps"] == TIMESTEPS and rec["trials"] == trials and rec["preset"] == "full"
    assert 0.0 <= rec["distance_pct"] <= 100.0 and rec["paper_distance_pct"] == 99.9
    assert layout.curve("flat", "full", 0, "blind").stat().st_size > 0
    # where its curriculum stood: 6000 steps of 0.5 s episodes, every env still in stage 1
    assert rec["train_curriculum"] == {"stages": {"1": 1.0}, "difficulty_mean": 1.0,
                                       "guide_mean": 1.0, "perturb_mean": 50.0}
    # the same checkpoint is not evaluated again
    assert experiments.evaluate_row(layout, "flat", row, 0, "blind", trials, "again", said.append) == rec
    # a record from before train_curriculum gets it from the checkpoint, not a new evaluation
    path = layout.record("flat", row, 0, "blind")
    path.write_text(json.dumps({k: v for k, v in rec.items() if k != "train_curriculum"}))
    assert experiments.evaluate_row(layout, "flat", row, 0, "blind", trials, "x", said.append) == rec
    assert json.loads(path.read_text()) == rec
    text = experiments.render_report(experiments.load_records(layout))
    assert f"{rec['distance_pct']:.1f} [" in text and "(99.9)" in text
    # export: a self-contained policy folder that eval.py reads, and the README table
    policies = tmp_path / "policies"
    assert experiments.export_policy(layout, "gaps", 0, policies, said.append) is None
    assert "nothing to export" in said[-1]
    policy = experiments.export_policy(layout, "flat", 0, policies, said.append)
    folder = policies / "flat"
    assert policy["env_steps"] == TIMESTEPS and policy["evaluations"][0]["trials"] == trials
    assert policy["train_curriculum"] == rec["train_curriculum"]
    raw, _, meta = training.read_checkpoint(run["dir"])
    assert policy["params_digest"] == meta["params_digest"]
    assert training.find_checkpoint(folder)[1] == TIMESTEPS  # only the latest step copied
    assert len(list((folder / "checkpoints").iterdir())) == 1
    assert (folder / "walk.png").stat().st_size > 0 and (folder / "config.json").exists()
    assert not list(policies.glob(".*"))  # no temporary folders left
    loaded, cfg = training.load_checkpoint_policy(folder)
    assert cfg == training.load_config(folder / "config.json")
    # one network, one env of a config and difficulty: so one compiled evaluation rollout
    orig, run_cfg = training.load_checkpoint_policy(run["dir"])
    assert loaded.apply is orig.apply
    assert evaluation.eval_env_for(cfg, 10) is evaluation.eval_env_for(run_cfg, 10)
    assert evaluation.eval_env_for(cfg, 10) is not evaluation.eval_env_for(cfg, 1)
    obs = {"state": jnp.zeros((2, 51 + cfg.env.path_obs.size))}
    assert np.allclose(loaded(obs, jax.random.PRNGKey(0)), orig(obs, jax.random.PRNGKey(0)))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n{experiments.README_BEGIN}\nold\n{experiments.README_END}\ntail\n")
    assert experiments.update_readme(readme, experiments.policies_table(policies, tmp_path))
    text = readme.read_text()
    assert "old" not in text and text.endswith("tail\n")
    camera = "depth" if rec["depth"] else "blind"
    assert f"| flat | {camera} | {rec['distance_pct']:.1f} (" in text
    assert "(policies/flat/walk.png)" in text
    assert experiments.export_policy(layout, "flat", 0, policies, said.append)  # replaces
    assert len(list(policies.iterdir())) == 1
    # --no-frames on the same parameters keeps their picture; on other parameters drops it
    picture = (folder / "walk.png").read_bytes()
    assert experiments.export_policy(layout, "flat", 0, policies, said.append, frames=False)
    assert (folder / "walk.png").read_bytes() == picture
    stale = json.loads((folder / "policy.json").read_text())
    (folder / "policy.json").write_text(json.dumps({**stale, "params_digest": "other"}))
    assert experiments.export_policy(layout, "flat", 0, policies, said.append, frames=False)
    assert not (folder / "walk.png").exists() and not list(policies.glob(".*"))


def test_reading_a_checkpoint_logs_no_read_only_warning(caplog):
    """Orbax warns on every read-only open (that the directory is read only, or that it
    changed an option): our reads give it nothing to warn of, or drop the notice."""
    committed = pathlib.Path(__file__).parent.parent / "benchmarks/policies/flat_cpu_path_command"
    with caplog.at_level("WARNING"):
        _, levels, meta = training.read_checkpoint(committed)
    assert meta["step"] == 3_865_600 and "guide" in levels
    assert not [r for r in caplog.records if "read only" in r.getMessage()
                or "read_only" in r.getMessage()]


# ---- --init-from: a new run that starts from another run's checkpoint ---------------------


def _levels_checkpoint(run: dict, folder: pathlib.Path, levels: dict) -> pathlib.Path:
    """A copy of the run's last checkpoint (params, config) with `levels` put in its slot."""
    raw, _, meta = training.read_checkpoint(run["dir"])
    cfg = training.load_config(run["dir"] / "config.json")
    params = training.params_from_checkpoint(raw, cfg, meta)
    manager = training._manager(folder / "checkpoints")
    training.save_checkpoint(manager, 7, params, levels, dict(meta, step=7))
    manager.close()
    return folder


def _init_cfg(source: pathlib.Path, *overrides: str) -> TrainConfig:
    return training.resolve_config("flat", TINY + [f"init.path={source}", *overrides],
                                   timesteps=TIMESTEPS, on_cpu=True)


def test_init_from_hands_brax_the_checkpoint_and_its_levels(
        run: dict, tmp_path: pathlib.Path, brax_kwargs: list[dict]) -> None:
    """--init-from: Brax's restore_params are the checkpoint's (digest), the value network
    only with init.value, and with init.levels the wrapper starts every env at the stored
    levels with its streak at 0; the config records the exact step taken."""
    stored = {"difficulty": np.array([2, 1, 2, 1], np.int32),
              "guide": np.array([1.0, 1.0, 1.0, 1.0], np.float32),
              "perturb": np.full(4, 50.0, np.float32),
              "stage": np.ones(4, np.int32), "streak": np.array([2, 0, 1, 0], np.int32)}
    source = _levels_checkpoint(run, tmp_path / "source", stored)
    _, _, meta = training.read_checkpoint(source)
    cfg, init = training.prepare_init(_init_cfg(source, "init.levels=true",
                                                "env.curriculum.guide_recover_after=3"))
    assert cfg.init.path == str((source / "checkpoints" / f"{7:012d}").absolute())
    assert init["step"] == 7
    assert init["changes"] == {"env.curriculum.guide_recover_after": [0, 3]}
    with pytest.raises(_Captured):
        training.train(cfg, tmp_path / "fine", init=init)
    kwargs = brax_kwargs[-1]
    assert training.params_digest(kwargs["restore_params"]) == meta["params_digest"]
    assert kwargs["restore_value_fn"] is True
    wrapped = kwargs["wrap_env_fn"](kwargs["environment"], episode_length=60)
    while not hasattr(wrapped, "initial_levels"):
        wrapped = wrapped.env
    got = wrapped.initial_levels
    assert np.asarray(got.difficulty).tolist() == [2, 1, 2, 1]
    assert np.asarray(got.streak).tolist() == [0, 0, 0, 0]  # restarted under the new rule

    # Without init.levels the envs start fresh; init.value=false: a fresh critic.
    cfg, init = training.prepare_init(_init_cfg(source, "init.value=false"))
    assert init["levels"] is None
    with pytest.raises(_Captured):
        training.train(cfg, tmp_path / "fresh-value", init=init)
    assert brax_kwargs[-1]["restore_value_fn"] is False
    wrapped = brax_kwargs[-1]["wrap_env_fn"](brax_kwargs[-1]["environment"], episode_length=60)
    while not hasattr(wrapped, "initial_levels"):
        wrapped = wrapped.env
    assert wrapped.initial_levels is None


def test_init_from_refuses_what_does_not_fit(run: dict, tmp_path: pathlib.Path,
                                             brax_kwargs: list[dict]) -> None:
    """A network of other shapes, other observations, or levels this curriculum cannot hold:
    one UsageError naming the setting, before the run directory is written."""
    src = run["dir"]
    for overrides, fragment in (
            (["ppo.policy_hidden=32,32"], "changed from the source run: ppo.policy_hidden"),
            (["init.levels=true", "ppo.num_envs=8", "ppo.batch_size=8"],
             "4 envs' and this run has ppo.num_envs=8"),
            (["init.levels=true", "env.curriculum.stage1=false"],
             "stage 1 \\(terrain\\), which this config turns off"),
            (["init.levels=true", "env.perturb.initial_magnitude=100"],
             "perturbation magnitudes 50..50 N outside .*\\(100..1000\\)")):
        with pytest.raises(training.UsageError, match=fragment):
            training.prepare_init(_init_cfg(src, *overrides))
    with pytest.raises(training.UsageError, match="cannot start from .*no such run"):
        training.prepare_init(_init_cfg(tmp_path / "nowhere"))
    with pytest.raises(training.UsageError, match="init.levels and init.value"):
        training.resolve_config("flat", TINY + ["init.levels=true"], on_cpu=True)
    # Observations of another size (no path command): refused once the env is built.
    cfg, init = training.prepare_init(_init_cfg(src, "env.path_obs.lookahead=()"))
    with pytest.raises(training.UsageError, match="changed from the source run: "
                                                  "env.path_obs.lookahead"):
        training.train(cfg, tmp_path / "blind", init=init)
    assert not (tmp_path / "blind").exists() and not brax_kwargs
    # The asymmetric critic's wider observation, with the old critic: a fresh one is needed.
    cfg, init = training.prepare_init(_init_cfg(src, "env.critic_levels=true"))
    with pytest.raises(training.UsageError, match="add init.value=false to start a fresh "
                                                  "critic"):
        training.train(cfg, tmp_path / "critic", init=init)
    assert not (tmp_path / "critic").exists() and not brax_kwargs
    # Another observation change beside it is still refused, naming both.
    cfg, init = training.prepare_init(_init_cfg(src, "env.critic_levels=true", "init.value=false",
                                                "env.path_obs.lookahead=()"))
    with pytest.raises(training.UsageError, match="changed from the source run: "
                                                  "env.critic_levels, env.path_obs.lookahead"):
        training.train(cfg, tmp_path / "critic", init=init)
    assert not (tmp_path / "critic").exists() and not brax_kwargs


def test_init_from_widens_the_normaliser_for_a_fresh_critic(
        run: dict, tmp_path: pathlib.Path, brax_kwargs: list[dict]) -> None:
    """A checkpoint without env.critic_levels, into a run with it and init.value=false: Brax
    gets the checkpoint's policy and its normaliser with a privileged-state entry (the
    state's statistics, then mean 0 / std 1 for the levels), shaped as a fresh run's."""
    src = run["dir"]
    cfg, init = training.prepare_init(_init_cfg(src, "env.critic_levels=true", "init.value=false"))
    with pytest.raises(_Captured):
        training.train(cfg, tmp_path / "critic", init=init)
    norm, policy, _ = brax_kwargs[-1]["restore_params"]
    assert brax_kwargs[-1]["restore_value_fn"] is False
    src_norm, src_policy, _ = init["params"]
    assert training.params_digest(policy) == training.params_digest(src_policy)
    state, priv = networks.STATE_KEY, networks.PRIVILEGED_KEY
    width = len(np.asarray(src_norm.mean[state]))
    for field, fill in (("mean", 0.0), ("summed_variance", 0.0), ("std", 1.0)):
        got = {k: np.asarray(v) for k, v in getattr(norm, field).items()}
        np.testing.assert_array_equal(got[state], np.asarray(getattr(src_norm, field)[state]))
        np.testing.assert_array_equal(got[priv][:width], got[state])
        np.testing.assert_array_equal(got[priv][width:], np.full(3, fill, np.float32))
    sizes = {state: (width,), priv: (width + 3,)}
    fresh = training._params_template(cfg, sizes, 12)[0]
    shapes = lambda t: jax.tree_util.tree_map(np.shape, t)  # noqa: E731
    assert shapes(norm) == shapes(fresh)


def test_init_from_adds_the_path_command_with_zero_weights(
        run: dict, tmp_path: pathlib.Path, brax_kwargs: list[dict]) -> None:
    """A checkpoint whose state had no path command (the depth runs' 51 numbers), into a run
    with env.path_obs.lookahead: Brax gets networks one that act exactly as the checkpoint's
    (policy and value, on any command), with the command's normaliser entries at mean 0 and
    std 1; init records the widening. Taking the command away is still refused (above)."""
    run_cfg = training.load_config(run["dir"] / "config.json")
    assert run_cfg.env.path_obs.size == 6  # the CPU profile's command, which the fork adds
    src_cfg = dataclasses.replace(run_cfg, env=dataclasses.replace(
        run_cfg.env, path_obs=dataclasses.replace(run_cfg.env.path_obs, lookahead=())))
    k = networks.STATE_KEY
    norm, policy, value = training._params_template(src_cfg, {k: (51,)}, 12)
    keys = iter(jax.random.split(jax.random.PRNGKey(5), 64))
    policy, value = (jax.tree_util.tree_map(
        lambda x: jax.random.normal(next(keys), x.shape, x.dtype) * 0.3, t) for t in (policy, value))
    norm = norm.replace(count=norm.count + 1000,
                        mean={k: jax.random.normal(next(keys), (51,))},
                        std={k: 0.5 + jax.random.uniform(next(keys), (51,))},
                        summed_variance={k: jnp.full((51,), 250.0)})
    params = (norm, policy, value)
    _, levels, meta = training.read_checkpoint(run["dir"])
    manager = training._manager(tmp_path / "source" / "checkpoints")
    training.save_checkpoint(manager, 9, params, levels, dict(
        meta, step=9, config=config_lib.to_dict(src_cfg), observation_size={k: [51]},
        params_digest=training.params_digest(params)))
    manager.close()

    cfg, init = training.prepare_init(_init_cfg(tmp_path / "source"))
    assert init["changes"]["env.path_obs.lookahead"] == [[], [0.0, 0.5, 1.0]]
    with pytest.raises(_Captured):
        training.train(cfg, tmp_path / "fork", init=init)
    got = brax_kwargs[-1]["restore_params"]
    fresh = training._params_template(cfg, {k: (57,)}, 12)
    shapes = lambda t: jax.tree_util.tree_map(np.shape, t)  # noqa: E731
    assert shapes(got) == shapes(fresh)
    np.testing.assert_array_equal(np.asarray(got[0].mean[k][51:]), np.zeros(6))
    np.testing.assert_array_equal(np.asarray(got[0].std[k][51:]), np.ones(6))
    np.testing.assert_allclose(np.asarray(got[0].summed_variance[k][51:]), np.full(6, 1000.0))
    np.testing.assert_array_equal(np.asarray(got[0].std[k][:51]), np.asarray(norm.std[k]))
    # The same actions and values, whatever the command says.
    state = jax.random.normal(jax.random.PRNGKey(8), (5, 57)) * 2.0
    old = training.make_ppo_network(src_cfg, {k: (51,)}, 12)
    new = training.make_ppo_network(cfg, {k: (57,)}, 12)
    for net_old, net_new, i in ((old.policy_network, new.policy_network, 1),
                                (old.value_network, new.value_network, 2)):
        want = net_old.apply(norm, params[i], {k: state[:, :51]})
        have = net_new.apply(got[0], got[i], {k: state})
        np.testing.assert_allclose(np.asarray(have), np.asarray(want), rtol=1e-5, atol=1e-5)
        assert float(jnp.abs(want).max()) > 0.1  # a network that does something
    checked = training._check_init_fits(init, {k: (57,)}, 12, True, 6)
    assert checked["widened"].startswith("state 51 -> 57: the path command's 6 numbers")
    # Only the path command's own width is taken in: another tail is refused as before.
    with pytest.raises(training.UsageError, match="its networks observe"):
        training._check_init_fits(init, {k: (55,)}, 12, True, 6)


def test_check_levels_accepts_a_fresh_batch_and_names_each_problem() -> None:
    from mjx_biped import curriculum
    from mjx_biped.config import EnvConfig

    cfg = EnvConfig()
    fresh = training._initial_levels(TrainConfig(), 3)
    assert curriculum.check_levels(fresh, cfg) == []
    bad = dict(fresh, difficulty=np.array([11, 10, 10]), stage=np.array([1, 2, 5]),
               guide=np.array([1.0, 1.5, 0.2]), perturb=np.array([50.0, 50.0, 2000.0]))
    problems = curriculum.check_levels(bad, cfg)
    assert len(problems) == 4, problems
    assert problems[0].startswith("unknown curriculum stages [5]")
    assert "difficulties 10..11 outside 1..curriculum.max_difficulty (10)" in problems[1]
    assert "guide levels 0.2..1.5 outside 0..1" in problems[2]
    assert "2000 N outside" in problems[3]
    assert curriculum.check_levels({"guide": np.ones(3)}, cfg)[0].startswith("levels lack")
    # Stage 1 ends at max_difficulty; without stage 1 every env trains there.
    early = dict(fresh, difficulty=np.array([1, 5, 10]), stage=np.array([1, 2, 2]))
    assert curriculum.check_levels(early, cfg) == [
        "1 envs past stage 1 are not at curriculum.max_difficulty (10)"]
    no_stage1 = EnvConfig(curriculum=dataclasses.replace(cfg.curriculum, stage1=False))
    assert "2 envs (stage 1 off) are not at" in curriculum.check_levels(
        dict(early, stage=np.array([2, 2, 2])), no_stage1)[0]
    # The global mode's levels are one set for all envs.
    shared = EnvConfig(curriculum=dataclasses.replace(cfg.curriculum, mode="global"))
    assert curriculum.check_levels(fresh, shared) == []
    assert "differ between envs" in curriculum.check_levels(
        dict(fresh, difficulty=np.array([1, 2, 1])), shared)[0]


def test_init_from_cli(run: dict, tmp_path: pathlib.Path, capsys) -> None:
    """train.py --init-from: with --resume it is refused; a bad path is one line, exit 2."""
    for argv, fragment in (
            (["--resume", "--run-dir", str(run["dir"]), "--init-from", str(run["dir"])],
             "drop --init-from"),
            (["--terrain", "flat", "--run-dir", str(tmp_path / "x"), "--init-from",
              str(tmp_path / "nowhere")], "cannot start from")):
        with pytest.raises(SystemExit) as exc:
            training.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert fragment in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_same_settings_forks_from_the_source_runs_config(run: dict, tmp_path: pathlib.Path,
                                                         capsys) -> None:
    """--same-settings: the source checkpoint's config (not the defaults or the CPU profile),
    with its own init and per-call keys reset, and the command's changes on top; so the fork
    reports only those as changed. A fork of that fork names its direct source."""
    src = run["dir"]
    _, _, meta = training.read_checkpoint(src)
    source = config_lib.from_dict(TrainConfig, config_lib.with_legacy_defaults(
        dict(meta["config"])))
    assert source.ppo.num_envs == 4 and source.ppo.policy_hidden == (16, 16)
    cfg = training.resolve_same_settings(str(src), overrides=["init.levels=true",
                                                             "env.rewards.goal_w=0.7"])
    # The source's settings, which the CPU profile and the defaults would have changed.
    assert cfg.ppo == source.ppo and cfg.env.terrain == source.env.terrain
    assert cfg.env.rewards.goal_w == 0.7 and cfg.init.levels and cfg.init.path == str(src)
    cfg, init = training.prepare_init(cfg)
    assert init["changes"] == {"env.rewards.goal_w": [source.env.rewards.goal_w, 0.7]}
    # The flags beat the overrides, as for any new run; a terrain named is a change too.
    cfg = training.resolve_same_settings(str(src), "gaps", ["seed=4"], timesteps=9000, seed=5)
    assert (cfg.env.terrain.kind, cfg.seed, cfg.ppo.num_timesteps) == ("gaps", 5, 9000)

    # A source that was itself a fork, last trained under a time budget: neither its
    # init nor its budget carries over.
    fork_cfg = dataclasses.replace(source, time_budget_s=460.0, stop_at_pct=30.0,
                                   init=dataclasses.replace(source.init, path="/elsewhere",
                                                            levels=True))
    raw, levels, _ = training.read_checkpoint(src)
    manager = training._manager(tmp_path / "fork" / "checkpoints")
    training.save_checkpoint(manager, 11, training.params_from_checkpoint(raw, source, meta),
                             levels, dict(meta, step=11, config=config_lib.to_dict(fork_cfg)))
    manager.close()
    cfg = training.resolve_same_settings(str(tmp_path / "fork"))
    assert cfg.init == dataclasses.replace(TrainConfig().init, path=str(tmp_path / "fork"))
    assert (cfg.time_budget_s, cfg.stop_at_pct) == (0.0, 0.0)
    assert training.prepare_init(cfg)[1]["changes"] == {}  # per-call keys are not changes

    # Another preset cannot be laid over the source's; bad input is one line, exit 2.
    with pytest.raises(training.UsageError, match="keeps the source run's ablation \\(full\\)"):
        training.resolve_same_settings(str(src), ablation="no-link")
    for argv, fragment in (
            (["--terrain", "flat", "--same-settings", "--run-dir", str(tmp_path / "x")],
             "add --init-from RUN"),
            (["--init-from", str(src), "--same-settings", "--ablation", "no-link",
              "--run-dir", str(tmp_path / "x")], "drop --ablation no-link"),
            (["--init-from", str(tmp_path / "nowhere"), "--same-settings",
              "--run-dir", str(tmp_path / "x")], "cannot start from"),
            (["--init-from", str(src), "--same-settings", "ppo.nonsense=1",
              "--run-dir", str(tmp_path / "x")], "nonsense"),
            (["--resume", "--run-dir", str(src), "--ablation", "full"], "drop --ablation")):
        with pytest.raises(SystemExit) as exc:
            training.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert fragment in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists()


def test_init_json_records_what_brax_started_from(run: dict, tmp_path: pathlib.Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Real Brax PPO, stopped at its step-0 callback: the parameters it starts training from
    are the checkpoint's (init.json's digest check), and init.json names the step taken and
    the settings changed."""
    class _Stop(Exception):
        pass

    original = training._Run._record_init

    def record_then_stop(self, params):
        original(self, params)
        raise _Stop

    monkeypatch.setattr(training._Run, "_record_init", record_then_stop)
    monkeypatch.setattr(evaluation.Evaluator, "compile", lambda self, policy_fn: None)
    cfg, init = training.prepare_init(_init_cfg(run["dir"], "seed=3"))
    with pytest.raises(_Stop):
        training.train(cfg, tmp_path / "fine", init=init, show_progress=False)
    record = json.loads((tmp_path / "fine" / "init.json").read_text())
    _, _, meta = training.read_checkpoint(run["dir"])
    assert record["from"] == cfg.init.path and record["from_step"] == TIMESTEPS
    assert record["from_params_digest"] == meta["params_digest"] == record["taken_digest"]
    assert record["equal"] is True and record["levels"] is False and record["value"] is True
    assert record["changes"] == {"seed": [0, 3]}
    saved = training.load_config(tmp_path / "fine" / "config.json")
    assert saved.init.path == cfg.init.path and saved.seed == 3


def test_same_settings_restates_the_committed_forks_settings() -> None:
    """RESULTS' foothold fork, written with --same-settings, is key for key the long command
    that restates every setting of the path-command run (no GPU needed to check it)."""
    source = str(pathlib.Path(__file__).parent.parent / "benchmarks/policies/steps_pathcmd_32M")
    short = training.resolve_same_settings(
        source, overrides=["init.levels=true", "env.rewards.foothold_w=-0.2", "num_evals=15"],
        timesteps=30_000_000)
    long = training.resolve_config("steps", [
        f"init.path={source}", "init.levels=true", "env.path_obs.lookahead=0,0.5,1",
        "env.curriculum.successes_to_advance=2", "env.guide.max_push=0.05",
        "env.guide.base_kp_lin=0,750,4000", "env.guide.base_kd_lin=500,100,300",
        "env.guide.base_kp_rot=400,400,100", "env.guide.base_kd_rot=40,40,10",
        "env.rewards.line_w=0.2", "env.rewards.foothold_w=-0.2", "ppo.num_envs=256",
        "num_evals=15"], timesteps=30_000_000, on_cpu=False)
    assert config_lib.changes(long, short) == {}
