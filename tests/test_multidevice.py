"""Training on several devices and several processes, on the CPU.

Two emulated devices (`XLA_FLAGS=--xla_force_host_platform_device_count=2`, which must be
set before JAX starts, hence a subprocess): one child process of this file writes a
checkpoint in the layout a one-device run leaves at its first report (initial parameters,
eight envs each at different curriculum levels), resumes it on both devices for two epochs
and reports what it saw. It records every device's copy of the
(normaliser, policy, value) parameters each time Brax PPO reads them (its `_unpmap`, after
every epoch), so the test compares the replicated training state across devices directly.
The same child checks the global curriculum mode's update under pmap on made-up levels.

Two processes (`jax.distributed.initialize` over loopback, gloo collectives on CPU): two
train.py processes with --coordinator/--num-processes/--process-id, two emulated devices
each, train a tiny run together on the four; only process 0 writes the run directory.

Each subprocess compiles Brax's training epoch (~1 min on 2 cores); one run of each kind
serves all the assertions about it.
"""

from __future__ import annotations

import json
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pytest

from conftest import subprocess_env

REPO = pathlib.Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.filterwarnings("ignore:os.fork.. was called:RuntimeWarning")

# 8 envs, 80 env steps per PPO update round (2 unrolls of 5 steps x 8 envs), 10 rounds per
# report: 3 reports of 800 steps. The checkpoint the 2-device child resumes is at step 800.
TINY = [
    "ppo.num_envs=8", "ppo.batch_size=8", "ppo.num_minibatches=2", "ppo.unroll_length=5",
    "ppo.num_updates_per_batch=1", "ppo.policy_hidden=8", "ppo.value_hidden=8",
    "num_evals=4", "env.terrain.n_levels=2", "env.terrain.n_variants=2",
    "env.termination.time_limit=0.5", "env.depth.enabled=false",
    "eval_variants=2", "eval_trials=2", "eval_time_limit=1",
]
TIMESTEPS = 2400
PER_EPOCH = 800
# Distinct per-env levels (d, f, p) to restore: without a success they never change, so the
# levels reported at the next checkpoint must come back in the same env order.
RESTORED = {"difficulty": [1, 2, 1, 2, 2, 1, 2, 1],
            "guide": [1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3],
            "perturb": [50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0]}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---- the two-device child ---------------------------------------------------------------


def _whole_shared_alone(over_devices, levels, ended, success) -> tuple:
    """A batch-wide curriculum update `over_devices(levels, ended, success, axis_name)` on
    one device holding the whole batch, under a 2-device pmap with the axis (shared), and
    under it without (each device alone on its half)."""
    import jax

    n = ended.shape[0]
    whole = over_devices(levels, ended, success, None)
    args = jax.tree_util.tree_map(lambda x: x.reshape((2, n // 2) + x.shape[1:]),
                                  (levels, ended, success))
    shared = jax.pmap(lambda lv, e, s: over_devices(lv, e, s, "i"), axis_name="i")(*args)
    alone = jax.pmap(lambda lv, e, s: over_devices(lv, e, s, None), axis_name="i")(*args)
    return whole, shared, alone


def _child_global_mode() -> dict:
    """The global curriculum update under a 2-device pmap vs one device on the whole batch."""
    import jax
    import jax.numpy as jnp

    from mjx_biped import config as config_lib
    from mjx_biped import curriculum, wrappers
    from mjx_biped.config import EnvConfig

    cfg = config_lib.with_overrides(EnvConfig(), ["curriculum.mode=global",
                                                  "curriculum.successes_to_advance=1",
                                                  "curriculum.global_fraction=0.5"])
    one = curriculum.initial_levels(cfg)
    n = 8
    levels = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,)), one)
    # Device 0's four envs all end with a success, device 1's do not end: half the batch.
    ended = jnp.arange(n) < 4
    success = ended
    whole, shared, alone = _whole_shared_alone(
        lambda lv, e, s, axis: wrappers.update_global_over_devices(cfg, lv, e, s, axis),
        levels, ended, success)
    flat = lambda t: {k: np.asarray(v).reshape(-1).tolist()  # noqa: E731
                      for k, v in vars(t).items()}
    return {"whole": flat(whole), "shared": flat(shared), "alone": flat(alone)}


def _child_rejoin() -> dict:
    """guide_rejoin_gap under a 2-device pmap vs one device on the whole batch: device 0's
    four envs sit at 0.65^5, device 1's at f 1 but one; all episodes end."""
    import jax.numpy as jnp

    from mjx_biped import config as config_lib
    from mjx_biped import curriculum, wrappers
    from mjx_biped.config import CurriculumStage, EnvConfig

    cfg = config_lib.with_overrides(EnvConfig(), ["curriculum.guide_rejoin_gap=2"])
    n, f5 = 8, float(curriculum.guide_at_rung(cfg, jnp.int32(5)))
    levels = curriculum.Levels(
        difficulty=jnp.full(n, 10, jnp.int32),
        guide=jnp.asarray([f5] * 4 + [1.0, 1.0, 1.0, f5], jnp.float32),
        perturb=jnp.full(n, 50.0, jnp.float32),
        stage=jnp.full(n, int(CurriculumStage.GUIDE), jnp.int32), streak=jnp.zeros(n, jnp.int32))
    ended = jnp.ones(n, bool)
    success = jnp.zeros(n, bool)
    whole, shared, alone = _whole_shared_alone(
        lambda lv, e, s, axis: wrappers.update_rejoin_over_devices(cfg, lv, e, s, axis),
        levels, ended, success)
    return {k: np.asarray(v.guide).reshape(-1).tolist()
            for k, v in (("whole", whole), ("shared", shared), ("alone", alone))} | {"f5": f5}


def _child_two_devices(out: pathlib.Path) -> None:
    """Resume a tiny run on two devices from a checkpoint with distinct per-env levels."""
    import jax
    from brax.training.agents.ppo import train as ppo_train

    from mjx_biped import training
    from mjx_biped.env import make_env

    report: dict = {"local_devices": jax.local_device_count(), "global": _child_global_mode(),
                    "rejoin": _child_rejoin()}
    cfg = training.resolve_config("flat", TINY, timesteps=TIMESTEPS, on_cpu=True)
    report["errors"] = {}
    for name, overrides in (("envs", ["ppo.num_envs=5", "ppo.batch_size=5"]),
                            ("batch", ["ppo.num_envs=4", "ppo.batch_size=3",
                                       "ppo.num_minibatches=4"]),
                            ("too_many", ["devices=3"])):
        try:
            training.resolve_config("flat", TINY + overrides, on_cpu=True)
        except training.UsageError as e:
            report["errors"][name] = str(e)
    run = training.RunDir(out / "run")
    run.root.mkdir(parents=True)
    training.save_config(cfg, run.config)
    # The checkpoint a one-device run would have left after its first report.
    env = make_env("flat", cfg.env)
    obs_size = {k: list(v) for k, v in env.observation_size.items()}
    params = jax.tree_util.tree_map(jax.numpy.asarray,  # float32 as Brax holds them
                                    training._params_template(cfg, obs_size, env.action_size))
    plan = training.make_plan(cfg)
    levels = {k: np.asarray(v, np.int32 if k == "difficulty" else np.float32)
              for k, v in RESTORED.items()}
    levels["stage"] = np.ones(8, np.int32)
    levels["streak"] = np.zeros(8, np.int32)
    meta = {"format": training.CHECKPOINT_FORMAT, "step": PER_EPOCH, "wall_s": 0.0,
            "total_steps": plan.total, "epochs": plan.epochs,
            "steps_per_epoch": plan.steps_per_epoch,
            "steps_per_training_step": plan.steps_per_training_step,
            "config": training.config_lib.to_dict(cfg), "observation_size": obs_size,
            "action_size": env.action_size, "params_digest": training.params_digest(params)}
    manager = training._manager(run.checkpoints)
    training.save_checkpoint(manager, PER_EPOCH, params, levels, meta)
    manager.close()

    # Every device's copy of the parameters, each time Brax reads them (after each epoch).
    copies: list[list[str]] = []
    unpmap = ppo_train._unpmap

    def recording(tree):  # noqa: ANN001, ANN202
        leaves = jax.tree_util.tree_leaves(tree)
        if isinstance(tree, tuple) and len(tree) == 3 and len(leaves) > 1:
            copies.append([training.params_digest(jax.tree_util.tree_map(
                lambda x, d=d: np.asarray(x.addressable_shards[d].data)[0], tree))
                for d in range(len(leaves[0].addressable_shards))])
        return unpmap(tree)

    ppo_train._unpmap = recording
    report["summary"] = training.train(cfg, run.root, resume=True, show_progress=False,
                                       log=lambda line: report.setdefault("log", []).append(line))
    report["copies"] = copies
    (out / "report.json").write_text(json.dumps(report))


# ---- the tests ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return tmp_path_factory.mktemp("jax_cache")


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory: pytest.TempPathFactory, cache: pathlib.Path) -> dict:
    """The two-device child's report and run directory."""
    out = tmp_path_factory.mktemp("two_devices")
    res = subprocess.run([sys.executable, __file__, "two-devices", str(out)], cwd=REPO,
                         env=subprocess_env(cache, devices=2), capture_output=True,
                         text=True,
                         timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    return {"report": json.loads((out / "report.json").read_text()), "run": out / "run"}


def test_two_devices_keep_one_set_of_parameters(two_devices: dict) -> None:
    """Both devices hold the same parameters after every epoch, and they are the checkpoint's;
    the observation statistics count every device's env steps."""
    from mjx_biped import training

    report, run = two_devices["report"], two_devices["run"]
    assert report["local_devices"] == 2
    assert "(8 envs on 2 cpu devices" in report["log"][0]
    assert report["summary"]["checkpoints"] == [800, 1600, 2400]
    copies = report["copies"]
    assert len(copies) >= 3  # step 0 (the restored parameters) and after each of 2 epochs
    for per_device in copies:
        assert len(per_device) == 2 and per_device[0] == per_device[1]
    assert len({c[0] for c in copies}) >= 3  # they did change: SGD ran on both devices
    # Brax's step-0 copy is the checkpoint's parameters, restored on both devices.
    resumes = [json.loads(x) for x in (run / "resumes.jsonl").read_text().splitlines()]
    assert resumes[0]["equal"] is True and resumes[0]["restored_digest"] == copies[0][0]
    for step in (1600, 2400):
        raw, _, meta = training.read_checkpoint(run / "checkpoints" / f"{step:012d}")
        assert meta["params_digest"] in {c[0] for c in copies}
        # Restored with a count of 0 at step 800: every env step since, on both devices,
        # went into the normaliser (one device's alone would be half).
        count = raw["0"]["count"]
        assert int(count["hi"]) * 2**32 + int(count["lo"]) == step - PER_EPOCH


def test_two_devices_restore_and_report_every_env(two_devices: dict) -> None:
    """The checkpoint's levels hold all 8 envs, in order: restored levels were split across
    the devices (4 each) and gathered back."""
    from mjx_biped import training

    run = two_devices["run"]
    for step in (1600, 2400):
        _, levels, meta = training.read_checkpoint(run / "checkpoints" / f"{step:012d}")
        assert meta["curriculum_levels"]["source"] == "captured"
        assert meta["curriculum_levels"]["num_envs"] == 8
        assert np.asarray(levels["difficulty"]).tolist() == RESTORED["difficulty"]
        assert np.allclose(levels["guide"], RESTORED["guide"])
        assert np.allclose(levels["perturb"], RESTORED["perturb"])
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1600, 2400]
    assert rows[-1]["levels/difficulty"] == pytest.approx(1.5)
    assert rows[-1]["levels/perturb"] == pytest.approx(85.0)


def test_two_devices_usage_errors(two_devices: dict) -> None:
    """Envs or SGD batch that do not split over the devices, or too many devices: one line
    naming what is valid."""
    errors = two_devices["report"]["errors"]
    assert errors["envs"] == ("ppo.num_envs (5) must be a multiple of the 2 training devices "
                              "(2 devices); valid: a multiple of 2; --devices 1 would fit")
    assert errors["batch"].startswith("ppo.batch_size (3) must be a multiple of the 2 training")
    assert errors["too_many"] == ("devices (--devices) is 3 but this host has 2 local cpu "
                                  "devices; valid: 0 (all) or 1..2")


def test_global_curriculum_is_shared_across_devices(two_devices: dict) -> None:
    """Half the batch met the streak, all of it on device 0: with the gather both devices
    advance together, exactly as one device would on the whole batch."""
    g = two_devices["report"]["global"]
    assert g["shared"] == g["whole"]
    assert g["whole"]["difficulty"] == [2] * 8
    assert g["alone"]["difficulty"] == [2] * 4 + [1] * 4  # what each device alone would do


def test_guide_rejoin_takes_the_whole_batch_median_across_devices(two_devices: dict) -> None:
    """Five of eight envs at 0.65^5, three (all on device 1) at f 1: over the whole batch
    the median is 0.65^5 and the three rejoin it, on two devices as on one; device 1 alone
    (median f 1) would leave them there."""
    r = two_devices["report"]["rejoin"]
    f5 = np.float32(r["f5"])
    assert r["shared"] == r["whole"] == [f5] * 8
    assert r["alone"] == [f5] * 4 + [1.0, 1.0, 1.0, f5]


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory: pytest.TempPathFactory, cache: pathlib.Path) -> dict:
    """Two train.py processes (two emulated CPU devices each) train one run over loopback."""
    root = tmp_path_factory.mktemp("two_processes")
    run_dir = root / "run"
    port = _free_port()
    cmd = [sys.executable, "train.py", "--terrain", "flat", "--timesteps", str(2 * PER_EPOCH),
           "--no-progress", "--run-dir", str(run_dir), "--coordinator", f"127.0.0.1:{port}",
           "--num-processes", "2", *TINY, "num_evals=3"]
    logs = [open(root / f"p{i}.log", "w") for i in range(2)]
    procs = [subprocess.Popen([*cmd, "--process-id", str(i)], cwd=REPO,
                              env=subprocess_env(cache, devices=2),
                              stdout=logs[i], stderr=subprocess.STDOUT) for i in range(2)]
    try:
        codes = [p.wait(timeout=900) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for f in logs:
            f.close()
    out = [(root / f"p{i}.log").read_text() for i in range(2)]
    assert codes == [0, 0], "\n".join(o[-3000:] for o in out)
    return {"dir": run_dir, "logs": out}


def test_two_processes_train_one_run(two_processes: dict) -> None:
    """Both exit 0; process 0 alone writes the run directory, each report once; the
    observation statistics count both processes' env steps."""
    from mjx_biped import training

    d, (lead, other) = two_processes["dir"], two_processes["logs"]
    assert "(8 envs on 2 cpu devices x 2 processes" in lead
    assert "run " not in other and "step " not in other and "done:" not in other
    assert training._finished_steps(d / "checkpoints") == [800, 1600]
    rows = [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 800, 1600]
    assert len(list((d / "tb").glob("events.out.tfevents.*"))) == 1  # one writer
    assert sorted(p.name for p in d.iterdir()) == ["checkpoints", "config.json", "curve.png",
                                                   "metrics.jsonl", "tb"]
    raw, levels, meta = training.read_checkpoint(d / "checkpoints" / f"{1600:012d}")
    assert meta["curriculum_levels"]["num_envs"] == 8  # all four devices' envs
    assert np.asarray(levels["difficulty"]).shape == (8,)
    count = raw["0"]["count"]
    assert int(count["hi"]) * 2**32 + int(count["lo"]) == 1600  # all four devices' steps


def test_cli_rejects_bad_device_and_process_flags(tmp_path: pathlib.Path,
                                       capsys: pytest.CaptureFixture) -> None:
    """Bad --coordinator/--num-processes/--process-id or --devices: one line naming what is
    valid, exit code 2, nothing written (before any distributed initialisation)."""
    from mjx_biped import training

    cases = [
        (["--coordinator", "127.0.0.1:1"], "missing --num-processes, --process-id"),
        (["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"], "HOST:PORT"),
        (["--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"], "0..1"),
        (["--devices", "0"], "--devices must be > 0"),
        (["--devices", "3"], "valid: 0 (all) or 1..1"),
    ]
    for extra, words in cases:
        with pytest.raises(SystemExit) as e:
            training.main(["--terrain", "flat", "--run-dir", str(tmp_path / "new"), *extra])
        assert e.value.code == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("train.py: error: ") and words in err[-1], (extra, err)
    assert not (tmp_path / "new").exists()


def test_devices_must_divide_the_envs() -> None:
    """num_envs and batch_size split evenly over the training devices, else a UsageError."""
    import dataclasses

    from mjx_biped import training

    cfg = training.resolve_config("flat", on_cpu=True)
    assert cfg.devices == 0 and training.training_devices(cfg) == (1, 1)
    with pytest.raises(training.UsageError, match=r"this host has 1 local cpu device; "
                                                  r"valid: 0 \(all\) or 1\.\.1"):
        training.validate(dataclasses.replace(cfg, devices=2))


if __name__ == "__main__":
    if sys.argv[1] == "two-devices":
        _child_two_devices(pathlib.Path(sys.argv[2]))
