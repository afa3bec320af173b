"""Brax PPO glue: configuration, run directory, progress bar, logs, checkpoints, evaluation.

`train(cfg, run_dir)` trains one policy with `brax.training.agents.ppo.train` on
`wrappers.wrap_for_training`, and fills the run directory:

    config.json        the resolved TrainConfig (eval.py and --resume read it back)
    checkpoints/<step> orbax checkpoints: params + normaliser, per-env curriculum levels, metadata
    metrics.jsonl      one JSON line per report: training episode metrics, levels, losses, sps,
                       the periodic evaluation (distance percentage, success rate)
    tb/                TensorBoard event files of the same numbers
    curve.png          distance percentage and episode reward against environment steps
    resumes.jsonl      one line per resume: from which step, digest of the restored parameters
    init.json          a run started with --init-from: the checkpoint taken, its digest, what
                       changed from its run

Reports: Brax runs `num_evals - 1` training epochs and calls `policy_params_fn` after each
(and once before the first); each report evaluates the deterministic policy (guide off,
difficulty `eval_difficulty`, evaluation layout, `eval_trials` trials), writes the metrics
line, then the checkpoint. Brax's own evaluator is not used (`run_evals=False`); the
training metrics come from Brax's episode logger (`log_training_metrics=True`), which
calls `progress_fn` after every training step (that drives the progress bar).

Resume: Brax PPO restores only (normaliser, policy, value) parameters (`restore_params`);
it cannot restore the optimiser state or its step counter. `--resume` therefore calls
`ppo.train` again with the latest checkpoint's parameters for the remaining epochs of the
same plan, and adds the checkpoint's step to every step Brax reports. Adam's moments
restart from zero (a short transient), and metrics/TensorBoard lines written after the
checkpoint by the killed run are dropped. Brax does not hand the env state back either, so
the training wrapper reports the per-env curriculum levels to the host on the last env step
of every epoch (`wrappers.AutoResetEnv(on_levels=...)`); they are stored in the checkpoint
and, on resume, the wrapper resets every env at its stored levels.

Devices and processes (README "Scaling out"): Brax PPO pmaps its epoch over `devices` local
devices (0 = all; its `max_devices_per_host`) of every process, splitting the envs evenly and
averaging gradients; the wrapper, told Brax's axis name, splits restored levels by device and
reports the whole batch's. With several processes (`--coordinator`, `--num-processes`,
`--process-id`: `jax.distributed.initialize`), process 0 alone writes the run directory.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import hashlib
import json
import logging
import math
import os
import pathlib
import sys
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped import config as config_lib
from mjx_biped import curriculum, evaluation, networks, presets, terrain
from mjx_biped import env as env_lib
from mjx_biped import guide as guide_lib
from mjx_biped.config import CurriculumStage, TrainConfig
from mjx_biped.evaluation import CheckpointError

CHECKPOINT_FORMAT = "mjx_biped/ppo-checkpoint/1"

# PPOConfig.learning_rate_schedule -> Brax PPO's learning_rate_schedule.
LR_SCHEDULES: dict[str, str | None] = {"none": None, "adaptive_kl": "ADAPTIVE_KL"}

# Without an accelerator: a configuration that trains in minutes on a laptop CPU. The depth
# camera is off: on 2 CPU cores its ray casts cut the env from ~1300 to ~250 steps/s, the CNN
# training is slower still, and the first 32-env epoch took ~10 minutes to compile
# (env.depth.enabled=true brings it back).
CPU_PROFILE: tuple[str, ...] = (
    "env.depth.enabled=false",
    "ppo.num_envs=32",
    "ppo.batch_size=32",
    "ppo.num_minibatches=8",
    "ppo.unroll_length=20",
    "ppo.num_timesteps=300000",
    "num_evals=7",
    "eval_trials=16",
    "eval_variants=4",
    "env.terrain.n_variants=4",
    # Blind, the robot cannot see where the flat path bends (walking straight it leaves the
    # d10 path at 10.5% of the evaluation distance, blind_ceiling.py): the path command stands in for what
    # the depth image would show. Set env.path_obs.lookahead=() for the paper's 51 numbers.
    "env.path_obs.lookahead=(0.0,0.5,1.0)",
)

# A CNN the CPU can train with the depth camera on: one 8x8 convolution at stride 8 (8
# filters), flattened so that where something is in the image stays visible. On 2 CPU cores
# (benchmarks/RESULTS.md, "the depth image at the path's end") a 32-env depth run with it
# gave its first 30,720-step report in 6.6 minutes (compile included) and then trained at
# about 210 env steps/s with another run on the cores; with the default CNN one gave no
# report in 42 minutes (the PPO update's two CNNs, not the simulator, are the cost there).
CPU_DEPTH_CNN: tuple[str, ...] = (
    "ppo.cnn.channels=(8,)", "ppo.cnn.kernels=(8,)", "ppo.cnn.strides=(8,)", "ppo.cnn.pool=none")

# Curriculum presets (the paper's ablations) by name: presets.py.
ABLATIONS: tuple[str, ...] = presets.ABLATIONS


class UsageError(ValueError):
    """Bad user input (the CLIs print it as one line and exit with code 2)."""


# --------------------------------------------------------------------------------------
# Configuration.


def backend() -> str:
    """The JAX backend: "cpu", "gpu" or "tpu"."""
    return jax.default_backend()


def resolve_config(terrain_kind: str, overrides: list[str] | tuple[str, ...] = (),
                   num_envs: int | None = None, timesteps: int | None = None,
                   seed: int | None = None, ablation: str = "full",
                   on_cpu: bool | None = None, devices: int | None = None) -> TrainConfig:
    """The run's TrainConfig: defaults, the CPU profile if on CPU, the ablation, overrides, flags.

    Later wins: explicit flags (num_envs, timesteps, seed, devices) beat dotted overrides,
    which beat the ablation preset and the CPU profile.
    """
    if terrain_kind not in terrain.TERRAINS:
        raise UsageError(f"unknown terrain {terrain_kind!r}; valid: {', '.join(terrain.TERRAINS)}")
    if ablation not in ABLATIONS:
        raise UsageError(f"unknown ablation {ablation!r}; valid: {', '.join(ABLATIONS)}")
    on_cpu = backend() == "cpu" if on_cpu is None else on_cpu
    base = [f"env.terrain.kind={terrain_kind}", f"ablation={ablation}"]
    base += list(CPU_PROFILE) if on_cpu else []
    try:
        cfg = config_lib.with_overrides(TrainConfig(), base)
        cfg = dataclasses.replace(cfg, env=presets.apply(ablation, cfg.env))
    except ValueError as e:
        raise UsageError(str(e)) from None
    return _with_overrides_and_flags(cfg, overrides, num_envs, timesteps, seed, devices)


def _with_overrides_and_flags(cfg: TrainConfig, overrides: list[str] | tuple[str, ...],
                              num_envs: int | None, timesteps: int | None, seed: int | None,
                              devices: int | None) -> TrainConfig:
    """`cfg` with the dotted overrides, then the explicit flags, applied; validated."""
    flags = [f"{key}={value}" for key, value in (("ppo.num_envs", num_envs),
                                                  ("ppo.num_timesteps", timesteps),
                                                  ("seed", seed), ("devices", devices))
             if value is not None]
    try:
        cfg = config_lib.with_overrides(cfg, list(overrides) + flags)
    except ValueError as e:
        raise UsageError(str(e)) from None
    validate(cfg)
    return cfg


# Settings that belong to one call or machine, not to what a run learns: a fork with
# --same-settings starts them at their defaults, and they are left out of the settings a
# fork reports as changed from its source.
PER_CALL_KEYS = ("time_budget_s", "stop_at_pct", "devices")


def source_config(init_path: str | pathlib.Path) -> TrainConfig:
    """The config that the checkpoint `init_path` (as --init-from takes it) was trained with:
    its metadata's, keys it predates at the values runs had then (config.LEGACY_DEFAULTS)."""
    return _read_source(init_path)[3]


def _read_source(init_path: str | pathlib.Path, named: str | pathlib.Path | None = None
                 ) -> tuple[dict, dict, dict, TrainConfig]:
    """(params state dict, levels, metadata, config) of the checkpoint a fork starts from;
    UsageError naming `named` (default `init_path`: what the user gave) if it cannot be
    read."""
    named = init_path if named is None else named
    try:
        raw, levels, meta = read_checkpoint(init_path)
        return raw, levels, meta, config_lib.from_dict(
            TrainConfig, config_lib.with_legacy_defaults(dict(meta["config"])))
    except CheckpointError as e:
        raise UsageError(f"cannot start from {named}: {e}") from None
    except (ValueError, TypeError, KeyError) as e:
        raise UsageError(f"cannot start from {named}: its config is unreadable: {e}") from None


def resolve_same_settings(init_path: str, terrain_kind: str | None = None,
                          overrides: list[str] | tuple[str, ...] = (),
                          num_envs: int | None = None, timesteps: int | None = None,
                          seed: int | None = None, ablation: str | None = None,
                          devices: int | None = None) -> TrainConfig:
    """train.py --init-from RUN --same-settings: the config RUN's checkpoint was trained
    with, instead of the defaults, the CPU profile and a preset; then --terrain, the
    overrides and the flags as for any new run. Its own init (a fork of a fork names its
    source) and the per-call keys start afresh. A preset cannot be changed on top of another
    (presets set keys, they do not undo them): --ablation must name the source's or be left
    out; the keys themselves may be overridden."""
    source = source_config(init_path)
    if ablation is not None and ablation != source.ablation:
        raise UsageError(f"--same-settings keeps the source run's ablation ({source.ablation}); "
                         f"drop --ablation {ablation}, or set the keys it changes as "
                         "KEY=VALUE overrides")
    fresh = TrainConfig()
    cfg = dataclasses.replace(source, init=dataclasses.replace(fresh.init, path=str(init_path)),
                              **{k: getattr(fresh, k) for k in PER_CALL_KEYS})
    base = [f"env.terrain.kind={terrain_kind}"] if terrain_kind else []
    return _with_overrides_and_flags(cfg, base + list(overrides), num_envs, timesteps, seed,
                                     devices)


def _quoted(overrides: tuple[str, ...]) -> str:
    """Overrides as a shell would need them typed (a tuple's parentheses in quotes)."""
    return " ".join(f'"{o}"' if "(" in o else o for o in overrides)


def cpu_depth_notice(cfg: TrainConfig, on_cpu: bool) -> str | None:
    """A one-line note for a CPU run with the depth camera on and the default CNN (far
    slower there than CPU_DEPTH_CNN); None otherwise."""
    if not (on_cpu and cfg.env.depth.enabled and cfg.ppo.cnn == config_lib.CNNConfig()):
        return None
    quoted = _quoted(CPU_DEPTH_CNN)
    return ("note: the depth camera is on with the default CNN, whose PPO update is slow on "
            "a CPU (on 2 cores a 32-env run gave no 30,720-step report in 42 min; a one-layer "
            f"CNN gave it in 6.6: benchmarks/RESULTS.md); to use that one: {quoted}")


def validate(cfg: TrainConfig) -> TrainConfig:
    """Raise UsageError for settings Brax PPO or the env would reject later."""
    p = cfg.ppo
    if cfg.ablation not in ABLATIONS:
        raise UsageError(f"unknown ablation {cfg.ablation!r}; valid: {', '.join(ABLATIONS)}")
    try:
        env_lib.check_config(cfg.env)  # the terrain's name among them
    except ValueError as e:
        raise UsageError(str(e)) from None
    positive = {"ppo.num_envs": p.num_envs, "ppo.num_timesteps": p.num_timesteps,
                "ppo.batch_size": p.batch_size, "ppo.num_minibatches": p.num_minibatches,
                "ppo.unroll_length": p.unroll_length, "num_evals": cfg.num_evals,
                "eval_trials": cfg.eval_trials, "eval_variants": cfg.eval_variants,
                "ppo.num_updates_per_batch": p.num_updates_per_batch}
    for key, value in positive.items():
        if value <= 0:
            raise UsageError(f"{key} must be > 0, got {value}")
    if not (cfg.eval_time_limit >= 0 and math.isfinite(cfg.eval_time_limit)):
        raise UsageError(f"eval_time_limit must be >= 0 s (0 = from the longest evaluation "
                         f"path), got {cfg.eval_time_limit}")
    if not (cfg.time_budget_s >= 0 and math.isfinite(cfg.time_budget_s)):
        raise UsageError(f"time_budget_s must be >= 0 seconds (0 = none), got {cfg.time_budget_s}")
    if not 0 <= cfg.stop_at_pct <= 100:  # also rejects NaN
        raise UsageError(f"stop_at_pct must be a distance percentage in 0..100 (0 = none), got "
                         f"{cfg.stop_at_pct}")
    if p.learning_rate_schedule not in LR_SCHEDULES:
        raise UsageError(f"ppo.learning_rate_schedule must be one of {', '.join(LR_SCHEDULES)}, "
                         f"got {p.learning_rate_schedule!r}")
    if not (p.desired_kl > 0 and math.isfinite(p.desired_kl)):
        raise UsageError(f"ppo.desired_kl must be > 0, got {p.desired_kl}")
    if not (p.learning_rate > 0 and math.isfinite(p.learning_rate)):
        raise UsageError(f"ppo.learning_rate must be > 0, got {p.learning_rate}")
    if (p.batch_size * p.num_minibatches) % p.num_envs:
        raise UsageError(
            f"ppo.batch_size * ppo.num_minibatches ({p.batch_size} * {p.num_minibatches}) must "
            f"be a multiple of ppo.num_envs ({p.num_envs})")
    _validate_devices(cfg)
    if not cfg.init.path and (cfg.init.levels or not cfg.init.value):
        raise UsageError("init.levels and init.value choose what a run takes from init.path "
                         "(train.py --init-from CHECKPOINT); set it, or leave them at their "
                         "defaults")
    try:
        evaluation.check_difficulty(cfg.eval_difficulty)
    except ValueError as e:
        raise UsageError(f"eval_difficulty: {e}") from None
    # The network settings, with the checks network_factory runs, named by their key.
    for key, check in (("activation", networks.activation_fn),
                       ("network_dtype", networks.compute_dtype),
                       ("action_std_scale", networks.check_action_std_scale),
                       ("obs_clip", networks.check_obs_clip)):
        try:
            check(getattr(p, key))
        except ValueError as e:
            raise UsageError(f"ppo.{key}: {e}") from None
    if not (p.obs_std_floor >= 0 and math.isfinite(p.obs_std_floor)):
        raise UsageError(f"ppo.obs_std_floor: must be >= 0 (0 = off), got {p.obs_std_floor}")
    try:
        networks.check_cnn(p.cnn)  # its messages name the ppo.cnn keys themselves
    except ValueError as e:
        raise UsageError(str(e)) from None
    return cfg


def device_kind() -> str:
    """The accelerator's name as JAX reports it ("NVIDIA H100 80GB HBM3", "cpu")."""
    device = jax.devices()[0]
    return getattr(device, "device_kind", str(device))


UNRECORDED_CARD = "unrecorded"  # a call before checkpoints kept their cards (2026-12-21)


def trained_on(meta: dict | None, now: str) -> list[str]:
    """The cards a run has trained on, in order of first use, this call's `now` included.

    A resumed run may change cards between calls (an H100, then an H200); a figure of its
    wall-clock or steps/s mixes them, so its record names them all. A checkpoint written
    before the list was kept starts it with UNRECORDED_CARD rather than guess.
    """
    cards = list(meta.get("cards", [UNRECORDED_CARD])) if meta is not None else []
    return cards if now in cards else [*cards, now]


def training_devices(cfg: TrainConfig) -> tuple[int, int]:
    """(local devices this process trains on, processes): Brax PPO's data-parallel layout."""
    local = jax.local_device_count()
    return (min(cfg.devices, local) if cfg.devices > 0 else local), jax.process_count()


def _validate_devices(cfg: TrainConfig) -> None:
    """The envs and the SGD batch must split evenly over every training device."""
    p = cfg.ppo
    local, processes = jax.local_device_count(), jax.process_count()
    kind = f"{backend()} device" + ("s" if local > 1 else "")
    if not 0 <= cfg.devices <= local:
        raise UsageError(f"devices (--devices) is {cfg.devices} but this host has {local} local "
                         f"{kind}; valid: 0 (all) or 1..{local}")
    if processes > 1 and cfg.devices not in (0, local):
        # pmap across processes maps over every local device of each (jax 0.10 fails on a
        # subset); choose the devices with CUDA_VISIBLE_DEVICES instead.
        raise UsageError(f"devices (--devices) is {cfg.devices}, but with {processes} processes "
                         f"each trains on all its local devices; valid: 0 or {local}")
    if processes > 1 and (cfg.time_budget_s > 0 or cfg.stop_at_pct > 0):
        raise UsageError("time_budget_s (--time-budget) and stop_at_pct (--stop-at) need a "
                         "single process: only process 0 sees the checkpoints, and it cannot "
                         "tell the others to stop")
    used, _ = training_devices(cfg)
    total = used * processes
    where = f"{used} device{'s' if used > 1 else ''}" + (
        f" x {processes} processes" if processes > 1 else "")
    # Brax splits the envs evenly over the devices, and each device's share of the SGD
    # batch (batch_size / devices per minibatch) must be whole too.
    for key, value in (("ppo.num_envs", p.num_envs), ("ppo.batch_size", p.batch_size)):
        if value % total:
            fits = [d for d in range(1, local + 1) if value % (d * processes) == 0]
            hint = (f"; --devices {', '.join(map(str, fits))} would fit" if fits and
                    processes == 1 else "")
            raise UsageError(f"{key} ({value}) must be a multiple of the {total} training "
                             f"devices ({where}); valid: a multiple of {total}{hint}")


@dataclasses.dataclass(frozen=True)
class Plan:
    """How Brax PPO splits a run: epochs of whole training steps, a report after each."""

    steps_per_training_step: int  # env steps per PPO update round (batch * unroll * minibatches)
    steps_per_epoch: int
    epochs: int

    @property
    def total(self) -> int:
        """Env steps the run will have taken at its end (Brax rounds up to whole epochs)."""
        return self.steps_per_epoch * self.epochs

    def remaining_epochs(self, done_steps: int) -> int:
        """Epochs left after `done_steps` (a multiple of steps_per_epoch)."""
        return max(self.epochs - done_steps // self.steps_per_epoch, 0)


def make_plan(cfg: TrainConfig) -> Plan:
    """The same arithmetic as brax.training.agents.ppo.train (no action repeat, no resets)."""
    p = cfg.ppo
    per_step = p.batch_size * p.unroll_length * p.num_minibatches
    epochs = max(cfg.num_evals - 1, 1)
    per_epoch = math.ceil(p.num_timesteps / (epochs * per_step)) * per_step
    return Plan(per_step, per_epoch, epochs)


# --------------------------------------------------------------------------------------
# The run directory.


@dataclasses.dataclass(frozen=True)
class RunDir:
    """Paths inside one run directory."""

    root: pathlib.Path

    config = property(lambda self: self.root / "config.json")
    checkpoints = property(lambda self: self.root / "checkpoints")
    metrics = property(lambda self: self.root / "metrics.jsonl")
    curve = property(lambda self: self.root / "curve.png")
    tensorboard = property(lambda self: self.root / "tb")
    resumes = property(lambda self: self.root / "resumes.jsonl")
    init = property(lambda self: self.root / "init.json")  # where --init-from started it


def default_run_dir(terrain_kind: str, root: str = "runs") -> pathlib.Path:
    """runs/<terrain>-<timestamp>, made unique with a suffix if needed."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = pathlib.Path(root) / f"{terrain_kind}-{stamp}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    return path


def latest_run_dir(terrain_kind: str, root: str = "runs") -> pathlib.Path | None:
    """The most recent runs/<terrain>-* directory, if any."""
    runs = sorted(pathlib.Path(root).glob(f"{terrain_kind}-*"), key=lambda p: p.stat().st_mtime)
    return runs[-1] if runs else None


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_config(cfg: TrainConfig, path: pathlib.Path) -> None:
    """config.json, written atomically."""
    text = json.dumps(config_lib.to_dict(cfg), indent=2, sort_keys=True) + "\n"
    _write_atomic(path, text.encode())


def load_config(path: pathlib.Path, legacy: bool = False) -> TrainConfig:
    """Read config.json back (CheckpointError if missing or unreadable).

    Keys the file lacks take today's defaults, or with `legacy` (resuming a run) the values
    runs had before those keys existed (config.LEGACY_DEFAULTS), so the run keeps its rules.
    """
    try:
        with open(path) as f:
            data = json.load(f)
        if legacy:
            data = config_lib.with_legacy_defaults(data)
        return config_lib.from_dict(TrainConfig, data)
    except FileNotFoundError:
        raise CheckpointError(f"no config.json in {path.parent}") from None
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"{path} is not a valid training config: {e}") from None


def read_metrics(path: pathlib.Path) -> list[dict]:
    """metrics.jsonl as dicts (a torn last line, from a killed run, is skipped)."""
    rows = []
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


# --------------------------------------------------------------------------------------
# Checkpoints (orbax: each step is written to a temporary directory, then renamed).


class _ReadOnlyNotice(logging.Filter):
    """Drops orbax's "Given directory is read only" warning.

    Orbax logs it whenever a manager is opened with read_only=True, which is how every
    checkpoint is read here (eval.py, --resume): users took it for a permissions problem.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Given directory is read only")


_READ_ONLY_NOTICE = _ReadOnlyNotice()


def _manager(directory: pathlib.Path, read_only: bool = False) -> Any:
    import orbax.checkpoint as ocp

    logging.getLogger("absl").addFilter(_READ_ONLY_NOTICE)  # a no-op when already there
    extra = {}
    if jax.process_count() > 1:  # one process writes (or reads) alone: no cross-process barriers
        me = jax.process_index()
        extra["multiprocessing_options"] = ocp.options.MultiprocessingOptions(
            primary_host=me, active_processes={me})
    options = ocp.CheckpointManagerOptions(
        max_to_keep=None, create=not read_only, read_only=read_only,
        # orbax warns when read_only meets its default save interval of 1
        save_interval_steps=0 if read_only else 1,
        enable_async_checkpointing=False, cleanup_tmp_directories=not read_only,
        step_format_fixed_length=12, **extra)
    return ocp.CheckpointManager(directory.absolute(), options=options,
                                 item_names=("params", "levels", "meta"))


def _numpy_tree(tree: Any) -> Any:
    from flax import serialization

    return jax.tree_util.tree_map(np.asarray, serialization.to_state_dict(tree))


def params_digest(params: Any) -> str:
    """SHA-256 of every parameter array (normaliser, policy, value), in path order."""
    flat = jax.tree_util.tree_flatten_with_path(_numpy_tree(params))[0]
    h = hashlib.sha256()
    for path, leaf in sorted(flat, key=lambda kv: jax.tree_util.keystr(kv[0])):
        arr = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{jax.tree_util.keystr(path)}:{arr.dtype}:{arr.shape};".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def save_checkpoint(manager: Any, step: int, params: Any, levels: dict[str, np.ndarray],
                    meta: dict) -> None:
    """One checkpoint: params (numpy state dict), per-env levels, JSON metadata."""
    import orbax.checkpoint as ocp

    manager.save(step, args=ocp.args.Composite(
        params=ocp.args.StandardSave(_numpy_tree(params)),
        levels=ocp.args.StandardSave({k: np.asarray(v) for k, v in levels.items()}),
        meta=ocp.args.JsonSave(meta)))
    manager.wait_until_finished()


def find_checkpoint(path: str | pathlib.Path) -> tuple[pathlib.Path, int]:
    """(checkpoints directory, step) for a run directory, a checkpoints dir or one step dir."""
    import orbax.checkpoint as ocp

    p = pathlib.Path(path)
    if not p.exists():
        raise CheckpointError(f"no such run directory or checkpoint: {p}")
    if not p.is_dir():
        raise CheckpointError(f"{p} is not a run directory or checkpoint directory")
    if ocp.utils.is_tmp_checkpoint(p):
        raise CheckpointError(f"{p} is an unfinished checkpoint (its run stopped while writing "
                              "it); use a finished one")
    if p.name.isdigit() and (p / "meta").exists():
        if not ocp.utils.is_checkpoint_finalized(p):
            raise CheckpointError(f"{p} is an unfinished checkpoint")
        return p.parent, int(p.name)
    directory = p / "checkpoints" if (p / "checkpoints").is_dir() else p
    steps = _finished_steps(directory)
    if not steps:
        where = f"{p} has no finished checkpoint" if (p / "config.json").exists() or (
            p / "checkpoints").exists() else f"{p} is not a run directory or checkpoint"
        raise CheckpointError(where)
    return directory, steps[-1]


def _finished_steps(directory: pathlib.Path) -> list[int]:
    import orbax.checkpoint as ocp

    if not directory.is_dir():
        return []
    steps = []
    for child in directory.iterdir():
        if child.is_dir() and child.name.isdigit() and ocp.utils.is_checkpoint_finalized(child):
            steps.append(int(child.name))
    return sorted(steps)


def has_finished_checkpoint(run_dir: str | pathlib.Path) -> bool:
    """Whether a run directory holds at least one finished checkpoint (something to resume)."""
    return bool(_finished_steps(pathlib.Path(run_dir) / "checkpoints"))


def read_checkpoint(path: str | pathlib.Path) -> tuple[dict, dict, dict]:
    """(params state dict, levels, metadata) of the checkpoint at `path` (see find_checkpoint)."""
    import orbax.checkpoint as ocp

    directory, step = find_checkpoint(path)
    try:
        manager = _manager(directory, read_only=True)
        restored = manager.restore(step, args=ocp.args.Composite(
            params=ocp.args.StandardRestore(), levels=ocp.args.StandardRestore(),
            meta=ocp.args.JsonRestore()))
        meta = dict(restored.meta)
        if meta.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"unknown checkpoint format {meta.get('format')!r}")
        return restored.params, dict(restored.levels), meta
    except CheckpointError:
        raise
    except Exception as e:  # orbax raises many kinds on damaged files
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"cannot read checkpoint {directory / str(step)}: "
                              f"{reason[:200]}") from None


def _params_template(cfg: TrainConfig, observation_size: dict, action_size: int) -> tuple:
    """Freshly initialised (normaliser, policy, value) with the run's shapes."""
    from brax.training.acme import running_statistics, specs

    net = make_ppo_network(cfg, observation_size, action_size)
    k_policy, k_value = jax.random.split(jax.random.PRNGKey(0))
    normalizer = running_statistics.init_state({
        k: specs.Array(tuple(v)[-1:], jnp.dtype("float32")) for k, v in observation_size.items()
        if not k.startswith(networks.PIXEL_PREFIX)})
    return (normalizer, net.policy_network.init(k_policy), net.value_network.init(k_value))


def make_ppo_network(cfg: TrainConfig, observation_size: dict, action_size: int) -> Any:
    """The PPO networks of a config, with the normaliser if the config uses one."""
    from brax.training import types
    from brax.training.acme import running_statistics

    normalize = (running_statistics.normalize if cfg.ppo.normalize_observations
                 else types.identity_observation_preprocessor)
    size = {k: tuple(v) for k, v in observation_size.items()}
    return networks.network_factory(cfg.ppo)(size, action_size,
                                             preprocess_observations_fn=normalize)


def params_from_checkpoint(raw: dict, cfg: TrainConfig, meta: dict) -> tuple:
    """Brax's (normaliser, policy, value) tuple from a checkpoint's params state dict."""
    from flax import serialization

    template = _params_template(cfg, meta["observation_size"], int(meta["action_size"]))
    try:
        params = serialization.from_state_dict(template, raw)
        shapes_t = jax.tree_util.tree_map(np.shape, _numpy_tree(template))
        shapes_p = jax.tree_util.tree_map(np.shape, _numpy_tree(params))
        if shapes_t != shapes_p:
            raise ValueError("parameter shapes differ from the network of its config")
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint parameters do not fit the network: {e}") from None
    return jax.tree_util.tree_map(jnp.asarray, params)


def load_checkpoint_policy(path: str | pathlib.Path, deterministic: bool = True,
                           action_std_scale: float | None = None
                           ) -> tuple[evaluation.Policy, TrainConfig]:
    """The policy (its mode; with `deterministic=False` its sampled actions, as training
    acts) and the TrainConfig stored with a checkpoint.

    `action_std_scale` replaces the config's ppo.action_std_scale (the std's multiplier):
    the actions a fork started from this checkpoint with that setting would draw
    (benchmarks/noise_scale.py). The returned config carries it.
    """
    raw, _, meta = read_checkpoint(path)
    try:
        cfg = config_lib.from_dict(TrainConfig, meta["config"])
    except (ValueError, TypeError, KeyError) as e:
        raise CheckpointError(f"checkpoint config is unreadable: {e}") from None
    if action_std_scale is not None:
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(
            cfg.ppo, action_std_scale=networks.check_action_std_scale(action_std_scale)))
    params = params_from_checkpoint(raw, cfg, meta)
    size = tuple((k, tuple(v)) for k, v in meta["observation_size"].items())
    return evaluation.brax_policy(_inference_fn(cfg, size, int(meta["action_size"])),
                                  params, deterministic=deterministic), cfg


@functools.lru_cache(maxsize=8)
def _inference_fn(cfg: TrainConfig, observation_size: tuple, action_size: int) -> Callable:
    """Brax's make_policy for a config's network, one per (config, sizes): two checkpoints
    of one run (or of equal configs) then share one apply function, and so one compiled
    evaluation rollout, which is static on it."""
    from brax.training.agents.ppo import networks as ppo_networks

    net = make_ppo_network(cfg, dict(observation_size), action_size)
    return ppo_networks.make_inference_fn(net)


def clear_policy_cache() -> None:
    """Forget the kept inference functions (and the compiled rollouts static on them)."""
    _inference_fn.cache_clear()


# --------------------------------------------------------------------------------------
# Brax's evaluator, which we never run.


class _IdleEvalEnv:
    """A do-nothing batched env handed to Brax for its evaluator, which we never run.

    Brax builds its evaluator even with run_evals=False, and the evaluator's constructor
    resets `num_eval_envs` envs at once: with the real env that is a full compile of the
    MJX reset (and memory for the batch) for nothing.
    """

    def __init__(self, observation_size: dict, action_size: int):
        self._obs = observation_size
        self.action_size = action_size
        self.observation_size = observation_size
        self.backend = "none"

    def reset(self, rng: jax.Array) -> Any:
        from brax.envs.base import State

        batch = rng.shape[0]
        zeros = jnp.zeros(batch)
        return State(pipeline_state=None, obs={k: jnp.zeros((batch, *v)) for k, v in
                                               self._obs.items()},
                     reward=zeros, done=zeros, metrics={}, info={"steps": zeros})

    def step(self, state: Any, action: jax.Array) -> Any:
        return state


# --------------------------------------------------------------------------------------
# Logs: metrics.jsonl, TensorBoard, curve.png.

_PER_EPISODE_SUMS = ("reward/", "sum_reward", "length", "success", "fall", "timeout",
                     "nonfinite")
# Brax's PPO loss metrics kept in metrics.jsonl as loss/NAME, each the mean over the
# report's minibatch steps (a "min"/"max" is that mean of each minibatch's extreme). The
# pre-tanh std tells a collapsing exploration from large updates when kl_mean jumps; the
# pre-tanh mean's extremes show actions pushed deep into tanh's flat ends, where a small
# std lets a mean shift of no consequence to the action read as a huge KL.
_LOSSES = ("total_loss", "policy_loss", "v_loss", "entropy_loss", "kl_mean", "learning_rate",
           "policy_dist_mean_std", "policy_dist_min_std", "policy_dist_max_std",
           "policy_dist_min_loc", "policy_dist_max_loc")


def report_row(step: int, episode: dict, levels: dict | None, ev: dict | None,
               sps: float, wall: float) -> dict:
    """One metrics line from Brax's episode logger output, the levels and an evaluation."""
    row: dict[str, Any] = {"step": int(step), "wall_s": round(wall, 3), "sps": round(sps, 1)}
    for key, value in episode.items():
        name = key.removeprefix("episode/")
        if name.startswith(_PER_EPISODE_SUMS):
            row[f"train/{name}"] = float(value)
        elif name in _LOSSES:
            row[f"loss/{name}"] = float(value)
    length = float(episode.get("episode/length", 0.0))
    if length > 0:  # the guide's effort per control step over the finished episodes
        for name in guide_lib.EFFORT_METRICS:
            if f"episode/{name}" in episode:
                row[f"train/{name}"] = float(episode[f"episode/{name}"]) / length
    if levels:
        for name in ("difficulty", "guide", "perturb"):
            values = np.asarray(levels[name])
            row[f"levels/{name}"] = float(np.mean(values))
            row[f"levels/{name}_std"] = float(np.std(values))
            # The mean hides stranded envs: on gaps (RESULTS.md) two of 32 envs sat at f 1 for
            # millions of steps while the rest reached 0.12-0.18, so the mean read 0.20 and the
            # median 0.18. The extremes and the median show such a split at a glance.
            row[f"levels/{name}_min"] = float(np.min(values))
            row[f"levels/{name}_median"] = float(np.median(values))
            row[f"levels/{name}_max"] = float(np.max(values))
        if "stage" in levels:
            stage = np.asarray(levels["stage"])
            for st in CurriculumStage:
                row[f"levels/stage_{st.name.lower()}"] = float(np.mean(stage == int(st)))
    elif length > 0:  # from the finished episodes (level sums over their steps)
        for name, key in (("difficulty", "difficulty"), ("guide", "guide_level"),
                          ("perturb", "perturb_level")):
            if f"episode/{key}" in episode:
                row[f"levels/{name}"] = float(episode[f"episode/{key}"]) / length
    if ev is not None:
        row["eval/distance_pct"] = ev["distance_pct"]
        row["eval/distance_pct_ci95"] = ev["distance_pct_ci95"]
        row["eval/success_rate"] = ev["success_rate"]
        row["eval/fall_rate"] = ev["fall_rate"]
        row["eval/fall_pit_rate"] = ev["fall_pit_rate"]
        row["eval/fall_leg_rate"] = ev["fall_leg_rate"]
        row["eval/trials"] = ev["trials"]
        row["eval/seconds"] = round(ev["seconds"], 3)
    return row


def stage_marks(rows: list[dict]) -> dict[str, int]:
    """Steps at which stage 1 and stage 2 completed: the first report where fewer than half
    of the envs were still in that stage or an earlier one, after one where at least half
    were. A stage already behind most envs at the first report (a preset without it, such
    as no-curriculum) gets no mark: it did not end during the run."""
    marks: dict[str, int] = {}
    for label, stages in (("stage 1 done", ("terrain",)), ("stage 2 done", ("terrain", "guide"))):
        keys = [f"levels/stage_{s}" for s in stages]
        seen = False  # a report with at least half the envs still in these stages
        for r in rows:
            if not all(k in r for k in keys):
                continue
            if sum(r[k] for k in keys) >= 0.5:
                seen = True
            elif seen:
                marks[label] = int(r["step"])
                break
    return marks


def plot_curve(rows: list[dict], path: pathlib.Path, title: str) -> None:
    """Distance percentage (with its 95% CI), episode reward and the curriculum levels (mean
    terrain level d; guide level f and perturbation p / 1000 N) against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_d, ax_r, ax_l) = plt.subplots(3, 1, figsize=(7, 8), sharex=True,
                                           gridspec_kw={"height_ratios": (3, 3, 2)})
    ev = [r for r in rows if "eval/distance_pct" in r]
    if ev:
        steps = [r["step"] for r in ev]
        ax_d.plot(steps, [r["eval/distance_pct"] for r in ev], "o-", color="tab:blue")
        ax_d.fill_between(steps, [r["eval/distance_pct_ci95"][0] for r in ev],
                          [r["eval/distance_pct_ci95"][1] for r in ev], color="tab:blue",
                          alpha=0.2)
    # The band is named in the label, not a legend: a legend box hid the stage marks'
    # labels, which sit at the top left when a stage ends early (no-curriculum: at once).
    ax_d.set_ylabel("distance travelled (% of path)\nband: 95% CI")
    ax_d.set_ylim(0, 100)
    ax_d.grid(alpha=0.3)
    tr = [r for r in rows if "train/sum_reward" in r]
    if tr:
        ax_r.plot([r["step"] for r in tr], [r["train/sum_reward"] for r in tr], "o-",
                  color="tab:orange")
    lv = [r for r in rows if "levels/difficulty" in r]
    ax_f = ax_l.twinx()
    if lv:
        steps = [r["step"] for r in lv]
        ax_l.plot(steps, [r["levels/difficulty"] for r in lv], "o-", color="tab:purple",
                  label="terrain level d")
        ax_f.plot(steps, [r.get("levels/guide", np.nan) for r in lv], "s-", color="tab:green",
                  label="guide f")
        ax_f.plot(steps, [r.get("levels/perturb", np.nan) / 1000.0 for r in lv], "^-",
                  color="tab:red", label="perturbation p / 1000 N")
        handles = ax_l.get_legend_handles_labels()[0] + ax_f.get_legend_handles_labels()[0]
        ax_l.legend(handles=handles, loc="center left", fontsize=7)
    ax_l.set_ylabel("mean d")
    ax_l.set_ylim(0, 12.5)
    ax_f.set_ylabel("f, p / 1000 N")
    ax_f.set_ylim(-0.05, 1.05)
    ax_l.grid(alpha=0.3)
    colors = {"stage 1 done": "tab:green", "stage 2 done": "tab:red"}  # by stage, not order
    for label, step in stage_marks(rows).items():
        color = colors[label]
        for ax in (ax_d, ax_r, ax_l):
            ax.axvline(step, color=color, linestyle="--", linewidth=1)
        ax_d.annotate(label, (step, 95), color=color, fontsize=8, ha="left", va="top",
                      xytext=(3, 0), textcoords="offset points")
    ax_r.set_ylabel("training episode reward")
    ax_l.set_xlabel("environment steps")
    ax_r.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


class TensorBoard:
    """TensorBoard scalars written synchronously (tensorboardX's SummaryWriter queues events
    in a thread, so a killed run would lose its last reports)."""

    def __init__(self, folder: pathlib.Path, purge_step: int | None = None):
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event, SessionLog

        folder.mkdir(parents=True, exist_ok=True)
        self._event = Event
        self._writer = EventsWriter(str(folder / "events"), f".{os.getpid()}")
        if purge_step is not None:  # TensorBoard drops older events from this step on
            self._writer.write_event(Event(wall_time=time.time(), step=purge_step,
                                           session_log=SessionLog(status=SessionLog.START)))
            self._writer.flush()

    def add(self, step: int, scalars: dict[str, float]) -> None:
        """Write one step's scalars and flush them to disk."""
        from tensorboardX.summary import scalar

        for tag, value in scalars.items():
            self._writer.write_event(self._event(wall_time=time.time(), step=int(step),
                                                 summary=scalar(tag, float(value))))
        self._writer.flush()

    def close(self) -> None:
        """Close the event file."""
        self._writer.close()


class RunLog:
    """metrics.jsonl + TensorBoard + curve.png of one run."""

    def __init__(self, run: RunDir, title: str, purge_after: int | None = None):
        self.run = run
        self.title = title
        self.rows = read_metrics(run.metrics)
        if purge_after is not None:  # a resume: drop what the stopped run wrote later
            self.rows = [r for r in self.rows if r.get("step", 0) <= purge_after]
            text = "".join(json.dumps(r) + "\n" for r in self.rows)
            _write_atomic(run.metrics, text.encode())
        self.tensorboard = TensorBoard(run.tensorboard,
                                       None if purge_after is None else purge_after + 1)

    def add(self, row: dict) -> None:
        """Append one line (flushed), mirror it to TensorBoard, redraw the curve."""
        self.rows.append(row)
        with open(self.run.metrics, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
        self.tensorboard.add(row["step"], {k: v for k, v in row.items() if k != "step" and
                                           isinstance(v, (int, float))})
        plot_curve(self.rows, self.run.curve, self.title)

    def close(self) -> None:
        """Close TensorBoard's file."""
        self.tensorboard.close()


# --------------------------------------------------------------------------------------
# Progress bar.


class Progress:
    """tqdm over environment steps with reward and distance percentage."""

    def __init__(self, total: int, initial: int, desc: str, enabled: bool = True):
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=initial, desc=desc, unit="step", unit_scale=True,
                        dynamic_ncols=True, smoothing=0.2, disable=not enabled, file=sys.stderr)
        self.reward = float("nan")
        self.distance = float("nan")

    def to(self, step: int) -> None:
        """Move the bar to `step` env steps."""
        if step > self.bar.n:
            self.bar.update(step - self.bar.n)

    def show(self, reward: float | None = None, distance: float | None = None) -> None:
        """Update the bar's postfix."""
        if reward is not None:
            self.reward = reward
        if distance is not None:
            self.distance = distance
        self.bar.set_postfix_str(f"reward {self.reward:.2f}, distance {self.distance:.1f}%",
                                 refresh=False)

    def write(self, line: str) -> None:
        """A line above the bar."""
        self.bar.write(line, file=sys.stderr)

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()


# --------------------------------------------------------------------------------------
# Training.


def _initial_levels(cfg: TrainConfig, n: int) -> dict[str, np.ndarray]:
    one = curriculum.initial_levels(cfg.env)
    return {f.name: np.full(n, np.asarray(getattr(one, f.name)))
            for f in dataclasses.fields(curriculum.Levels)}


def extend_run(saved: TrainConfig, timesteps: int) -> TrainConfig:
    """The saved config of a resumed run with its total set to `timesteps`, at least its own.

    A resume continues toward max(the saved total, `timesteps`) (`_resume_plan`), so a
    smaller total would be written to config.json while the run trained on to the old one:
    refused instead. A call is ended sooner with --time-budget, a run with --stop-at.
    """
    if timesteps < saved.ppo.num_timesteps:
        raise UsageError(f"--timesteps {timesteps:,} is below this run's total of "
                         f"{saved.ppo.num_timesteps:,}: a resume can only extend a run "
                         "(--time-budget ends a call sooner)")
    return dataclasses.replace(saved, ppo=dataclasses.replace(saved.ppo, num_timesteps=timesteps))


def prepare_run(run_dir: pathlib.Path, cfg: TrainConfig | None, resume: bool,
                timesteps: int | None = None, devices: int | None = None
                ) -> tuple[TrainConfig, dict | None]:
    """Check the run directory (before anything is written) and return (config, checkpoint).

    New run: `run_dir` must not exist. Resume: it must hold config.json and a finished
    checkpoint; the saved config is used (only `timesteps` may change it, to extend the run,
    and `devices`, the machine it continues on). The checkpoint is returned as
    {"params", "levels", "meta", "step"}.
    """
    if not resume:
        if run_dir.exists():
            raise UsageError(f"run directory {run_dir} exists; pass --resume to continue it or "
                             "choose another --run-dir")
        assert cfg is not None
        return cfg, None
    if not run_dir.is_dir():
        raise UsageError(f"nothing to resume: {run_dir} does not exist")
    try:
        saved = load_config(RunDir(run_dir).config, legacy=True)
        if timesteps is not None:  # before the checkpoint's read: a wrong total is cheap to say
            saved = extend_run(saved, timesteps)
        raw, levels, meta = read_checkpoint(run_dir)
    except CheckpointError as e:
        raise UsageError(f"cannot resume: {e}") from None
    if devices is not None:
        saved = dataclasses.replace(saved, devices=devices)
    if jax.process_count() > 1:  # a per-call limit of an earlier single-process call
        saved = dataclasses.replace(saved, time_budget_s=0.0, stop_at_pct=0.0)
    validate(saved)
    params = params_from_checkpoint(raw, saved, meta)
    return saved, {"params": params, "levels": levels, "meta": meta, "step": int(meta["step"])}


# Settings that change the networks' inputs or parameter shapes: named when a checkpoint's
# parameters do not fit a run that starts from it.
_NETWORK_KEYS = ("env.depth.", "env.path_obs.", "env.critic_levels", "ppo.policy_hidden",
                 "ppo.value_hidden", "ppo.cnn.", "ppo.normalize_observations")


def prepare_init(cfg: TrainConfig) -> tuple[TrainConfig, dict | None]:
    """Read and check the checkpoint a new run starts from (cfg.init); (cfg, None) without one.

    Returns the config with init.path resolved to the absolute directory of the one
    checkpoint step taken (a run directory names its latest finished one: the record stays
    exact if the source run goes on), and {"params", "levels" (None unless init.levels),
    "meta", "step", "path", "changes"}: `changes` lists every setting of this run that
    differs from the source's. The parameters must fit this config's network; whether the
    env's observations fit is checked once the env is built (`_Run`).
    """
    i = cfg.init
    if not i.path:
        return cfg, None
    try:
        directory, step = find_checkpoint(i.path)
    except CheckpointError as e:
        raise UsageError(f"cannot start from {i.path}: {e}") from None
    step_dir = next(c for c in directory.iterdir() if c.name.isdigit() and int(c.name) == step)
    raw, levels, meta, source = _read_source(step_dir, named=i.path)
    path = step_dir.absolute()
    cfg = dataclasses.replace(cfg, init=dataclasses.replace(i, path=str(path)))
    changes = {k: v for k, v in config_lib.changes(source, cfg).items()
               if not k.startswith("init.") and k not in PER_CALL_KEYS}
    try:
        params = params_from_checkpoint(raw, cfg, meta)
    except CheckpointError as e:
        net = [k for k in changes if k.startswith(_NETWORK_KEYS)]
        raise UsageError(f"cannot start from {path}: {e}"
                         + (f" (changed from the source run: {', '.join(net)})" if net else "")
                         ) from None
    if i.levels:
        problems = []
        if source.env.terrain.kind != cfg.env.terrain.kind:
            problems.append(f"they are {source.env.terrain.kind} levels and this run trains "
                            f"{cfg.env.terrain.kind}")
        n = len(np.asarray(levels.get("difficulty", ())))
        if n != cfg.ppo.num_envs:
            problems.append(f"they are {n} envs' and this run has ppo.num_envs="
                            f"{cfg.ppo.num_envs}")
        problems += curriculum.check_levels(levels, cfg.env) if not problems else []
        if problems:
            raise UsageError(f"init.levels: cannot start at the levels of {path}: "
                             + "; ".join(problems))
        # The streaks restart: a changed rule may count them otherwise (failures < 0).
        levels = dict(levels, streak=np.zeros_like(np.asarray(levels["streak"])))
    return cfg, {"params": params, "levels": levels if i.levels else None, "meta": meta,
                 "step": step, "path": str(path), "changes": changes}


def _resume_plan(cfg: TrainConfig, meta: dict) -> Plan:
    """The saved run's epoch size, with as many epochs as the (maybe extended) total needs."""
    per_epoch = int(meta["steps_per_epoch"])
    epochs = max(int(meta["epochs"]), math.ceil(cfg.ppo.num_timesteps / per_epoch))
    return Plan(int(meta["steps_per_training_step"]), per_epoch, epochs)


def _replicate(x: Any, devices: Any) -> Any:
    """`jax.device_put_replicated`: x stacked once per device, one slice on each.

    The copy goes through an identity pmap so the arrays carry exactly the sharding that
    Brax's pmapped epoch returns; otherwise its second call would compile again. All local
    devices: a pmap without `devices`, as Brax's epoch is (across processes, too: there a
    pmap's `devices` would have to name every process's devices).
    """
    devices = list(devices)
    stacked = jax.tree_util.tree_map(
        lambda a: np.stack([np.asarray(jnp.asarray(a))] * len(devices)), x)
    every = devices == jax.local_devices()
    return jax.pmap(lambda t: t, axis_name="i", devices=None if every else devices)(stacked)


def _brax_axis() -> str:
    """The pmap axis name of Brax PPO's training epoch (and so of the env it steps)."""
    from brax.training.agents.ppo import train as ppo

    return ppo._PMAP_AXIS_NAME


def _brax_compat() -> None:
    """Brax 0.14.2 PPO calls jax.device_put_replicated, which jax 0.10 no longer exports."""
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        jax.device_put_replicated = _replicate


class CompileClock:
    """Wall-clock seconds XLA spent compiling, from JAX's monitoring time spans (any thread).

    The time budget takes an epoch's length as the next one's; a call's first epoch also
    holds the compile of Brax's training step (on a GPU with the camera, most of it: about
    200 s of a 230 s first epoch with four runs compiling at once), which the next epoch
    will not repeat. Overlapping compiles (the periodic evaluation's, in its own thread)
    count once: the union of the spans is taken.
    """

    # XLA's own compile, jax._src.dispatch.BACKEND_COMPILE_EVENT; tracing and lowering are
    # left in the estimate (seconds, and erring long is the safe side).
    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self) -> None:
        import threading

        self._spans: list[tuple[float, float]] = []
        self._lock = threading.Lock()

    def _listen(self, event: str, start: float, end: float, **kwargs: Any) -> None:
        if event == self.EVENT:
            with self._lock:
                self._spans.append((start, end))

    def __enter__(self) -> "CompileClock":
        jax.monitoring.register_event_time_span_listener(self._listen)
        return self

    def __exit__(self, *exc: Any) -> None:
        jax.monitoring.unregister_event_time_span_listener(self._listen)

    def seconds_between(self, start: float, end: float) -> float:
        """Compile seconds within [start, end] (time.time() seconds), overlaps once; spans
        that ended before `start` are forgotten."""
        with self._lock:
            self._spans = [(a, b) for a, b in self._spans if b > start]
            spans = sorted((max(a, start), min(b, end)) for a, b in self._spans if a < end)
        total, reach = 0.0, start
        for a, b in spans:
            if b > reach:
                total += b - max(a, reach)
                reach = b
        return total


def budget_note(steps_per_epoch: int, budget_s: float) -> str | None:
    """What a time budget can and cannot stop, said at the start of a call (None: no budget).

    The budget is checked as each epoch ends, so a first epoch longer than the budget runs
    on past it and, if the call is killed at its limit, leaves no checkpoint: eight 256-env
    cells sharing one GPU with epochs of 2.29M steps got none in 520 s (RESULTS.md).
    """
    if not budget_s > 0:
        return None
    return (f"time budget {budget_s:g} s: checked as each epoch ends, so the first "
            f"({steps_per_epoch:,} steps, its compile included) must end inside it; more "
            "reports (num_evals) make epochs shorter")


def decay_note(cfg: TrainConfig, total_steps: int) -> str | None:
    """What a continuous guide decay (the continuous-decay ablation) needs of a run's length,
    said at its start (None: no continuous decay).

    x0.995 per episode is the paper's rate, "a similar rate to our decay approach" there;
    ours ends stage 2 by success in 27-115 episodes per env (benchmarks/stage2_episodes.py),
    so with hundreds of envs each sees too few episodes for it: on flat at 256 envs the
    guide was still at f 0.79 after 15.1M steps (RESULTS.md, 2026-12-24), and a short run
    measures a guided policy, not the ablation. The bound: stage 2 can end inside the run
    only if its episodes average under total_steps / num_envs / episodes steps (stage 1
    takes some too).
    """
    episodes = curriculum.continuous_decay_episodes(cfg.env)
    if episodes is None:
        return None
    c, envs = cfg.env.curriculum, cfg.ppo.num_envs
    per_env = total_steps / envs
    return (f"continuous decay x{c.continuous_decay:g} per stage-2 episode: f falls under "
            f"guide_threshold {c.guide_threshold:g} after {episodes:,} episodes per env; "
            f"{total_steps:,} steps over {envs:,} envs end stage 2 only if its episodes "
            f"average under {per_env / episodes:,.0f} steps (the time limit is "
            f"{cfg.env.episode_steps:,}); a rate R ends it after n episodes where R = "
            f"{c.guide_threshold:g}^(1/n) (env.curriculum.continuous_decay=R)")


def over_budget(elapsed_s: float, next_epoch_s: float, budget_s: float) -> bool:
    """Whether to stop now: the next epoch (train + evaluate, as long as the last one) would end
    past the wall-clock budget. A budget of 0 means none."""
    return budget_s > 0 and elapsed_s + next_epoch_s > budget_s


def _check_init_fits(init: dict, obs_size: dict, action_size: int, take_value: bool,
                     path_obs_size: int = 0) -> dict:
    """The init unchanged if the env's observations and actions are those the checkpoint's
    networks were trained on (the parameter shapes were checked by prepare_init), else a
    UsageError; but a checkpoint without the critic's levels (env.critic_levels) fits a run
    with them that takes a fresh value network (init.value=false): its normaliser is widened
    to the privileged state (`_widen_normaliser`); and a checkpoint without the path command
    fits a run that adds it (`path_obs_size` numbers, env.path_obs.lookahead): the networks
    take it in with zero weights (`_add_path_command`)."""
    theirs = {k: tuple(v) for k, v in init["meta"]["observation_size"].items()}
    added = _path_command_added(theirs, obs_size, init["meta"], path_obs_size)
    if added and int(init["meta"]["action_size"]) == action_size:
        return dict(init, params=_add_path_command(init["params"], added),
                    widened=f"state {theirs[networks.STATE_KEY][-1]} -> "
                            f"{obs_size[networks.STATE_KEY][-1]}: the path command's "
                            f"{added} numbers enter with zero weights (mean 0, std 1)")
    key = networks.PRIVILEGED_KEY
    if (key in obs_size and key not in theirs and int(init["meta"]["action_size"]) == action_size
            and {k: v for k, v in obs_size.items() if k != key} == theirs):
        if take_value:
            raise UsageError(f"cannot start from {init['path']}: its value network does not "
                             "see the curriculum levels that env.critic_levels gives it; add "
                             "init.value=false to start a fresh critic on them")
        norm, policy, value = init["params"]
        return dict(init, params=(_widen_normaliser(norm, obs_size[key][-1]), policy, value),
                    widened=f"normaliser {networks.STATE_KEY!r} -> {key!r}")
    if theirs != obs_size or int(init["meta"]["action_size"]) != action_size:
        env = [k for k in init["changes"] if k.startswith(("env.depth.", "env.path_obs.",
                                                             "env.critic_levels"))]
        raise UsageError(
            f"cannot start from {init['path']}: its networks observe {theirs} "
            f"({init['meta']['action_size']} actions), this run's env gives {obs_size} "
            f"({action_size})" + (f"; changed from the source run: {', '.join(env)}" if env
                                 else ""))
    return init


def _path_command_added(theirs: dict, ours: dict, meta: dict, path_obs_size: int) -> int:
    """How many path-command numbers this run's state adds to a checkpoint's that had none
    (0 when that is not the only difference): the command follows the 51 numbers
    (BipedEnv._observe), so it is the state's tail and nothing before it moves."""
    source = meta.get("config", {}).get("env", {}).get("path_obs", {}).get("lookahead", ())
    k = networks.STATE_KEY
    if (not path_obs_size or source or networks.PRIVILEGED_KEY in ours
            or set(theirs) != set(ours) or k not in ours
            or any(theirs[n] != ours[n] for n in ours if n != k)):
        return 0
    return path_obs_size if ours[k][-1] == theirs[k][-1] + path_obs_size else 0


def _add_path_command(params: tuple, added: int) -> tuple:
    """A checkpoint's (normaliser, policy, value) for a state with `added` numbers appended.

    Brax's networks (MLP and vision alike) feed the normalised state into their first
    layer after any CNN features, so the state's tail is that kernel's last rows: zero
    rows there leave both networks' outputs exactly those of the checkpoint, and the
    gradient teaches them the command from the first update. The normaliser's new entries
    start at mean 0 and std 1 (the command in metres, a scale of order one) with their
    summed variance at the checkpoint's count, so Brax's cumulative update keeps std near 1
    and moves the statistics only as fast as its count lets new data weigh."""
    norm, policy, value = params
    k = networks.STATE_KEY
    count = norm.count
    count = (float(np.asarray(count.hi)) * 2.0 ** 32 + float(np.asarray(count.lo))
             if hasattr(count, "hi") else float(np.asarray(count)))

    def tail(tree: dict, fill: float) -> dict:
        x = jnp.asarray(tree[k])
        return {**tree, k: jnp.concatenate([x, jnp.full((added,), fill, x.dtype)])}

    norm = norm.replace(mean=tail(norm.mean, 0.0), std=tail(norm.std, 1.0),
                        summed_variance=tail(norm.summed_variance, count))

    def first_layer(path: tuple, x: Any) -> Any:
        names = [getattr(p, "key", None) for p in path]
        if names[-2:] == ["hidden_0", "kernel"] and names[-3] in ("params", "MLP_0"):
            return jnp.concatenate([x, jnp.zeros((added,) + x.shape[1:], x.dtype)])
        return x

    pad = functools.partial(jax.tree_util.tree_map_with_path, first_layer)
    return norm, pad(policy), pad(value)


def _widen_normaliser(norm: Any, width: int) -> Any:
    """Brax's running statistics with a privileged-state entry of `width` numbers: the
    state's statistics for the state part (the critic reads it as the policy does) and
    mean 0, std 1 for the level tail, which the value network reads raw anyway."""
    k_state, k_priv = networks.STATE_KEY, networks.PRIVILEGED_KEY
    tail = width - int(np.shape(norm.mean[k_state])[-1])

    def widen(tree: dict, fill: float) -> dict:
        x = jnp.asarray(tree[k_state])
        return {**tree, k_priv: jnp.concatenate([x, jnp.full((tail,), fill, x.dtype)])}

    return norm.replace(mean=widen(norm.mean, 0.0),
                        summed_variance=widen(norm.summed_variance, 0.0),
                        std=widen(norm.std, 1.0))


class _TimeBudgetReached(Exception):
    """Raised from Brax's callback to end a run at its wall-clock budget (after a checkpoint)."""


class _TargetReached(Exception):
    """Raised from Brax's callback once an evaluation reaches stop_at_pct (after a checkpoint)."""


def reached_target(distance_pct: float, stop_at_pct: float) -> bool:
    """Whether a periodic evaluation's distance percentage ends the run (0 = no target)."""
    return stop_at_pct > 0 and distance_pct >= stop_at_pct


class _Run:
    """One call of Brax PPO and the callbacks that log, evaluate and checkpoint it.

    In a multi-process run only process 0 (the lead) evaluates, logs and writes the run
    directory; Brax calls back the others only at step 0, and they just step their envs.
    """

    def __init__(self, cfg: TrainConfig, run: RunDir, checkpoint: dict | None,
                 show_progress: bool, say: Callable[[str], None], init: dict | None = None):
        from concurrent.futures import ThreadPoolExecutor

        from mjx_biped.env import make_env

        self.cfg, self.run, self.checkpoint, self.say = cfg, run, checkpoint, say
        self.init = None if checkpoint else init  # a resume continues its own checkpoint
        self.lead = jax.process_index() == 0
        self.offset = checkpoint["step"] if checkpoint else 0
        self.plan = _resume_plan(cfg, checkpoint["meta"]) if checkpoint else make_plan(cfg)
        self.env = make_env(cfg.env.terrain.kind, cfg.env)
        self.obs_size = {k: tuple(v) for k, v in self.env.observation_size.items()}
        if self.init is not None:  # before anything is written
            self.init = _check_init_fits(self.init, self.obs_size, self.env.action_size,
                                         cfg.init.value, cfg.env.path_obs.size)
        self.pool = ThreadPoolExecutor(max_workers=1)
        self.progress = Progress(self.plan.total, self.offset, cfg.env.terrain.kind,
                                 enabled=show_progress and self.lead)
        self.stopped_at: int | None = None  # step at which the time budget ended the run
        self.target_at: int | None = None  # step whose evaluation reached stop_at_pct
        self.last_eval: dict | None = checkpoint["meta"].get("eval") if checkpoint else None
        self.t0 = self.t_mark = time.perf_counter()
        self.compiles = CompileClock()
        self.wall_mark = time.time()  # t_mark on the clock of JAX's compile spans
        if not self.lead:
            return
        self.evaluator = evaluation.Evaluator(evaluation.eval_env_for(cfg), cfg.eval_trials)
        # Our own copy of the network for evaluation: its rollout is compiled in a thread
        # while Brax compiles training, and eval.py's rollout is the very same program.
        self.make_policy = _inference_fn(cfg, tuple(self.obs_size.items()), self.env.action_size)
        if self.plan.remaining_epochs(self.offset) > 0:
            template = _params_template(cfg, self.obs_size, self.env.action_size)
            self.pool.submit(self.evaluator.compile,
                             evaluation.brax_policy(self.make_policy, template))
        self.pending: Any = None  # the step-0 evaluation, running in the thread
        self.start_wall = 0.0  # wall_s when training started (the step-0 line's)
        self.captured: dict[str, np.ndarray] = {}
        self.episode: dict[str, float] = {}
        self.wall0 = float(checkpoint["meta"].get("wall_s", 0.0)) if checkpoint else 0.0
        self.cards = trained_on(checkpoint["meta"] if checkpoint else None, device_kind())
        run.root.mkdir(parents=True, exist_ok=True)
        # New, or changed by resume (extended, or older keys filled in with their legacy values).
        if checkpoint is None or load_config(run.config) != cfg:
            save_config(cfg, run.config)
        self.manager = _manager(run.checkpoints)
        self.log = RunLog(run, f"{cfg.env.terrain.kind} ({cfg.ablation})",
                          purge_after=self.offset if checkpoint else None)

    # ---- Brax callbacks ------------------------------------------------------------------
    def wrap_env_fn(self, env: Any, episode_length: int | None = None, action_repeat: int = 1,
                    randomization_fn: Any = None) -> Any:
        """Our auto-reset wrapper, plus level capture/restore; Brax's idle evaluator as is."""
        from mjx_biped import wrappers

        if isinstance(env, _IdleEvalEnv):
            return env
        restored = None
        start = self.checkpoint or self.init
        if start and start["levels"] is not None:
            restored = curriculum.Levels(**{k: np.asarray(v) for k, v in start["levels"].items()})
        # The wrapper reports the levels on the last env step of every epoch. Brax pmaps it
        # over the training devices (every process's), each holding num_envs / devices
        # envs: with the axis name it splits the restored levels by device and reports
        # the whole batch's levels once.
        return wrappers.wrap_for_training(
            env, episode_length, action_repeat, randomization_fn, initial_levels=restored,
            on_levels=self._receive_levels,
            report_every=self.plan.steps_per_epoch // self.cfg.ppo.num_envs,
            axis_name=_brax_axis())

    def _receive_levels(self, levels: curriculum.Levels) -> None:
        # The whole batch (every device's envs, in device order) from axis index 0.
        self.captured = {f.name: np.asarray(getattr(levels, f.name))
                         for f in dataclasses.fields(curriculum.Levels)}

    def progress_fn(self, step: int, metrics: dict) -> None:
        """Brax's episode logger calls this after every training step (keys "episode/...")."""
        if self.lead and any(k.startswith("episode/") for k in metrics):
            self.episode = {k: float(v) for k, v in metrics.items()}
            self.progress.to(self.offset + int(step))
            self.progress.show(reward=self.episode.get("episode/sum_reward"))

    def policy_params_fn(self, step: int, make_policy: Callable, params: Any) -> None:
        """After each epoch (and before the first): evaluate, log, checkpoint."""
        del make_policy  # ours is the same network (see __init__)
        if not self.lead:  # Brax calls every process at step 0, only process 0 after that
            return
        t_epoch = time.perf_counter() - self.t_mark
        global_step = self.offset + int(step)
        if step == 0:
            if self.checkpoint:
                self._record_resume(global_step, params)
            else:  # evaluate the initial policy while Brax compiles its training epoch
                if self.init is not None:
                    self._record_init(params)
                policy = evaluation.brax_policy(self.make_policy, params)
                self.pending = self.pool.submit(self._evaluate, policy)
                # Its line is written when the first epoch ends; its wall_s is now, when
                # training starts, so that a curve against wall-clock starts here.
                self.start_wall = self._wall()
            self.t_mark, self.wall_mark = time.perf_counter(), time.time()
            return
        if self.pending is not None:
            self._report(0, {}, None, self.pending.result(), 0.0, wall=self.start_wall)
            self.pending = None
        ev = self.pool.submit(self._evaluate, evaluation.brax_policy(self.make_policy, params)
                              ).result()
        levels = self._levels()
        row = self._report(global_step, self.episode, levels, ev,
                           self.plan.steps_per_epoch / max(t_epoch, 1e-9))
        store = levels if levels is not None else _initial_levels(self.cfg, self.cfg.ppo.num_envs)
        save_checkpoint(self.manager, global_step, params, store,
                        self._meta(global_step, params, ev, row["wall_s"], levels is not None,
                                   len(store["difficulty"])))
        if global_step < self.plan.total and reached_target(ev["distance_pct"],
                                                            self.cfg.stop_at_pct):
            self.target_at = global_step
            raise _TargetReached
        now, wall_now = time.perf_counter(), time.time()
        # The next epoch is taken to last as long as this one did, its evaluation and
        # checkpoint included (now - t_mark; t_epoch is inside it), less the XLA compiles
        # within it, which it will not repeat (a call's first epoch holds the training
        # step's). Tracing and lowering stay in, so the estimate errs long.
        compiled = self.compiles.seconds_between(self.wall_mark, wall_now)
        next_epoch = max(now - self.t_mark - compiled, 0.0)
        if global_step < self.plan.total and over_budget(
                now - self.t0, next_epoch, self.cfg.time_budget_s):
            self.stopped_at = global_step
            raise _TimeBudgetReached
        self.t_mark, self.wall_mark = time.perf_counter(), time.time()

    # ---- pieces --------------------------------------------------------------------------
    def _evaluate(self, policy: evaluation.Policy) -> dict:
        start = time.perf_counter()
        ev = evaluation.summarize(self.evaluator.run(policy, seed=self.cfg.seed))
        ev.update(trials=self.cfg.eval_trials, seconds=time.perf_counter() - start)
        return ev

    def _levels(self) -> dict[str, np.ndarray] | None:
        jax.effects_barrier()  # the host callbacks of the epoch that just ended have run
        return dict(self.captured) if self.captured else None

    def _wall(self) -> float:
        """Seconds of this run so far, earlier calls (--resume) included."""
        return self.wall0 + time.perf_counter() - self.t0

    def _report(self, step: int, episode: dict, levels: dict | None, ev: dict,
                sps: float, wall: float | None = None) -> dict:
        """Log one metrics line; `wall` defaults to now."""
        row = report_row(step, episode, levels, ev, sps, self._wall() if wall is None else wall)
        self.log.add(row)
        self.last_eval = ev
        self.progress.to(step)
        self.progress.show(distance=ev["distance_pct"])
        self.progress.write(
            f"step {step:>12,}  reward {_fmt(row.get('train/sum_reward'), '8.2f')}  length "
            f"{_fmt(row.get('train/length'), '7.1f')}  fall {_fmt(row.get('train/fall'), '5.2f')}"
            f"  eval distance {ev['distance_pct']:5.1f}% (success {ev['success_rate']:.2f})"
            f"  {sps:,.0f} steps/s")
        return row

    def _meta(self, step: int, params: Any, ev: dict, wall: float, captured: bool,
              n_levels: int) -> dict:
        plan = self.plan
        return {
            "format": CHECKPOINT_FORMAT, "step": step, "time": _now(), "wall_s": wall,
            "cards": self.cards,
            "total_steps": plan.total, "epochs": plan.epochs,
            "steps_per_epoch": plan.steps_per_epoch,
            "steps_per_training_step": plan.steps_per_training_step,
            "config": config_lib.to_dict(self.cfg), "observation_size": self.obs_size,
            "action_size": self.env.action_size, "params_digest": params_digest(params),
            "eval": {k: v for k, v in ev.items() if not k.startswith("per_trial")},
            "curriculum_levels": {
                "source": "captured" if captured else "initial", "num_envs": n_levels,
                "note": "per-env Levels at the end of the epoch (envs are exchangeable)"},
        }

    def _record_init(self, params: Any) -> None:
        """init.json: the checkpoint this run started from, what it took, what changed."""
        i, source = self.cfg.init, self.init
        n = 3 if i.value else 2  # normaliser, policy (, value)
        taken = params_digest(tuple(params[:n]))
        record = {"time": _now(), "from": source["path"], "from_step": source["step"],
                  "from_params_digest": source["meta"].get("params_digest"),
                  "levels": i.levels, "value": i.value, "taken_digest": taken,
                  "equal": taken == params_digest(tuple(source["params"][:n])),
                  "changes": source["changes"]}
        if "widened" in source:  # the checkpoint's, widened for the critic or path command
            record["widened"] = source["widened"]
        _write_atomic(self.run.init, (json.dumps(record, indent=2) + "\n").encode())

    def _record_resume(self, step: int, params: Any) -> None:
        digest = params_digest(params)
        saved = self.checkpoint["meta"]["params_digest"]
        line = {"step": step, "time": _now(), "checkpoint_digest": saved,
                "restored_digest": digest, "equal": digest == saved, "card": device_kind()}
        with open(self.run.resumes, "a") as f:
            f.write(json.dumps(line) + "\n")

    # ---- the call ------------------------------------------------------------------------
    def __call__(self) -> dict:
        from brax.training.agents.ppo import train as ppo

        cfg, p, plan = self.cfg, self.cfg.ppo, self.plan
        remaining = plan.remaining_epochs(self.offset)
        used, processes = training_devices(cfg)
        on = f"{used} {backend()} device{'s' if used > 1 else ''}" + (
            f" x {processes} processes" if processes > 1 else "")
        self.say(f"run {self.run.root}: {plan.total:,} env steps = {plan.epochs} reports x "
                 f"{plan.steps_per_epoch:,} ({p.num_envs} envs on {on}, unroll "
                 f"{p.unroll_length}, batch {p.batch_size} x {p.num_minibatches} minibatches); "
                 + (f"resuming at step {self.offset:,}, {remaining} reports to go"
                    if self.checkpoint else "new run" + (
                        f" from {self.init['path']}" if self.init else "")))
        if remaining > 0:  # on a CPU the first epoch can take most of an hour: not a hang
            self.say(f"the next report{'' if self.checkpoint else ' (step 0 evaluation with it)'}"
                     f" comes when the first epoch of {plan.steps_per_epoch:,} steps ends")
            for note in (budget_note(plan.steps_per_epoch, cfg.time_budget_s),
                         decay_note(cfg, plan.total)):
                if note:
                    self.say(note)
        _brax_compat()
        self.compiles.__enter__()
        try:
            if remaining > 0:
                ppo.train(
                    environment=self.env, num_timesteps=remaining * plan.steps_per_epoch,
                    max_devices_per_host=used,
                    wrap_env=True, wrap_env_fn=self.wrap_env_fn, num_envs=p.num_envs,
                    episode_length=cfg.env.episode_steps, action_repeat=1,
                    learning_rate=p.learning_rate, entropy_cost=p.entropy_cost,
                    learning_rate_schedule=LR_SCHEDULES[p.learning_rate_schedule],
                    desired_kl=p.desired_kl,
                    discounting=p.discounting, unroll_length=p.unroll_length,
                    batch_size=p.batch_size, num_minibatches=p.num_minibatches,
                    num_updates_per_batch=p.num_updates_per_batch,
                    normalize_observations=p.normalize_observations,
                    normalize_observations_std_eps=p.obs_std_floor ** 2,
                    reward_scaling=p.reward_scaling, clipping_epsilon=p.clipping_epsilon,
                    gae_lambda=p.gae_lambda, max_grad_norm=p.max_grad_norm,
                    network_factory=networks.network_factory(p),
                    # a resumed run draws fresh env and policy noise
                    seed=(cfg.seed + self.offset) % (2**31 - 1),
                    num_evals=remaining + 1,
                    eval_env=_IdleEvalEnv(self.obs_size, self.env.action_size), num_eval_envs=1,
                    log_training_metrics=True, run_evals=False,
                    progress_fn=self.progress_fn, policy_params_fn=self.policy_params_fn,
                    restore_params=(self.checkpoint or self.init or {}).get("params"),
                    restore_value_fn=self.init is None or cfg.init.value,
                )
            else:
                self.say(f"run {self.run.root} is already complete ({self.offset:,} steps)")
        except _TimeBudgetReached:
            self.say(f"time budget of {cfg.time_budget_s:g} s reached at step {self.stopped_at:,}"
                     f" (checkpoint saved); --resume continues toward {plan.total:,}")
        except _TargetReached:
            self.say(f"evaluation reached {self.last_eval['distance_pct']:.1f}% >= "
                     f"{cfg.stop_at_pct:g}% at step {self.target_at:,} (checkpoint saved)")
        finally:
            self.compiles.__exit__()
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.progress.close()
            if self.lead:
                self.log.close()
                self.manager.close()
        steps = _finished_steps(self.run.checkpoints)
        last = self.last_eval
        summary = {"run_dir": str(self.run.root), "steps": steps[-1] if steps else 0,
                   "total_steps": plan.total, "checkpoints": steps,
                   "eval_distance_pct": None if last is None else last["distance_pct"],
                   "eval_success_rate": None if last is None else last["success_rate"],
                   "wall_s": time.perf_counter() - self.t0,
                   "stopped_by_time_budget": self.stopped_at is not None,
                   "stopped_at_target": self.target_at is not None}
        self.say(f"done: {summary['steps']:,} env steps in {summary['wall_s']:.0f} s; eval "
                 "distance " + ("n/a" if last is None else f"{last['distance_pct']:.1f}%")
                 + f"; checkpoints in {self.run.checkpoints}")
        return summary


def train(cfg: TrainConfig, run_dir: str | pathlib.Path, resume: bool = False,
          checkpoint: dict | None = None, show_progress: bool = True,
          log: Callable[[str], None] | None = None, init: dict | None = None) -> dict:
    """Train a new run, or continue one (resume), in `run_dir`; returns a summary dict.

    `checkpoint` is what `prepare_run` returned (read here if resuming without it); `init`
    what `prepare_init` returned for a new run with cfg.init.path (read here without it).
    """
    run = RunDir(pathlib.Path(run_dir))
    lead = jax.process_index() == 0  # several processes: only process 0 writes the run dir
    if resume and checkpoint is None:
        cfg, checkpoint = prepare_run(run.root, cfg, resume=True)
    elif not resume:
        if lead:
            prepare_run(run.root, cfg, resume=False)
        checkpoint = None
        if init is None:
            cfg, init = prepare_init(cfg)
    validate(cfg)
    # The other processes of a multi-process run train silently.
    say = (log or (lambda line: print(line, file=sys.stderr, flush=True))) if lead else (
        lambda line: None)
    return _Run(cfg, run, checkpoint, show_progress, say, init=None if resume else init)()


def _fmt(value: float | None, spec: str) -> str:
    return format(value, spec) if value is not None else format("n/a", spec.split(".")[0] + "s")


def _now() -> str:
    return datetime.datetime.now().isoformat(timespec="seconds")


# --------------------------------------------------------------------------------------
# The command line (train.py is a thin shell over this).

HELP_EPILOG = """\
configuration:
  Every field of TrainConfig can be set as a dotted key=value, positional or with --set:
    python train.py --terrain stairs ppo.learning_rate=1e-4 env.rewards.goal_w=0.5
  Order of precedence (later wins): defaults, CPU profile, --ablation preset, key=value
  overrides, then --num-envs / --timesteps / --seed / --devices.

CPU and GPU:
  With an accelerator the defaults are the full configuration (PPOConfig: 4096 envs,
  100M steps). Without one (jax backend "cpu") a small profile is applied first:
    {cpu}
  It trains in minutes on a laptop, without the depth camera (it will not learn to walk
  over terrain: that takes the GPU run). With env.depth.enabled=true on a CPU, a one-layer
  CNN trains far faster than the default one (benchmarks/RESULTS.md):
    {cpu_cnn}

run directory (default runs/<terrain>-<timestamp>):
  config.json, checkpoints/<step>/ (orbax), metrics.jsonl, tb/ (TensorBoard), curve.png.
  --resume continues the latest finished checkpoint of --run-dir (or of the newest
  runs/<terrain>-*): parameters and normaliser restored, step count continued toward the
  same total (Brax PPO cannot restore Adam's state: it restarts). --timesteps may extend it.
  --init-from CHECKPOINT starts a new run (its own config, steps from 0) with another run's
  networks: fine-tuning under a changed setting, e.g.
    python train.py --terrain stairs --init-from runs/stairs-A init.levels=true \\
      env.curriculum.guide_recover_after=3
  init.json records the checkpoint taken and every setting changed from its run.
  With --same-settings the new run starts from the settings that checkpoint was trained
  with (not the defaults, the CPU profile or a preset) and the command's changes on top:
    python train.py --init-from runs/steps-A --same-settings init.levels=true \\
      env.rewards.foothold_w=-0.2

several accelerators (README "Scaling out"):
  One host: every local device trains (Brax PPO data parallelism: ppo.num_envs split over
  the devices, gradients averaged); --devices N uses the first N. Several hosts: start one
  process per host with the same command plus
    --coordinator HOST:PORT --num-processes N --process-id I
  (HOST:PORT on process 0's host); process 0 writes the run directory, the others train
  silently. ppo.num_envs and ppo.batch_size must be multiples of all devices used.
"""


def build_parser(prog: str = "train.py") -> Any:
    """The train.py argument parser."""
    import argparse

    parser = evaluation.argument_parser(
        prog=prog, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train one biped walking policy with Brax PPO on MuJoCo MJX.",
        epilog=HELP_EPILOG.format(cpu=_quoted(CPU_PROFILE), cpu_cnn=_quoted(CPU_DEPTH_CNN)))
    parser.add_argument("--terrain", choices=terrain.TERRAINS, default=None,
                        help="terrain type to train on (required for a new run)")
    parser.add_argument("--num-envs", type=int, default=None,
                        help="parallel environments (ppo.num_envs)")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="total environment steps (ppo.num_timesteps)")
    parser.add_argument("--seed", type=int, default=None, help="random seed")
    parser.add_argument("--run-dir", default=None,
                        help="run directory (default: runs/<terrain>-<timestamp>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --run-dir (or the newest runs/<terrain>-*)")
    parser.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                        help="start the new run's networks (normaliser, policy, value) from "
                             "another run's checkpoint: a run directory (its latest), its "
                             "checkpoints/ or one step (init.path; init.levels=true also "
                             "starts every env at its curriculum levels, init.value=false "
                             "takes a fresh value network)")
    parser.add_argument("--same-settings", action="store_true",
                        help="with --init-from: start from the settings the checkpoint was "
                             "trained with (then --terrain, KEY=VALUE and the flags on top) "
                             "instead of the defaults, the CPU profile and a preset")
    parser.add_argument("--ablation", default=None, metavar="NAME",
                        help=f"curriculum preset: {', '.join(ABLATIONS)} (default: full; with "
                             "--same-settings, the source run's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="set_overrides", help="a TrainConfig override (repeatable)")
    parser.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                        help="end this call at the first checkpoint that would run past SECONDS "
                             "of wall-clock, compile included (time_budget_s; also with --resume)")
    parser.add_argument("--stop-at", type=float, default=None, metavar="PCT",
                        help="end this call at the first report whose evaluation (guide off, "
                             "eval_difficulty) reaches PCT%% distance (stop_at_pct; also with "
                             "--resume)")
    parser.add_argument("--devices", type=int, default=None, metavar="N",
                        help="local accelerators to train on (devices; default: all local "
                             "devices; also with --resume)")
    parser.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                        help="several processes (hosts): process 0's address for "
                             "jax.distributed.initialize")
    parser.add_argument("--num-processes", type=int, default=None, metavar="N",
                        help="several processes: how many take part (with --coordinator)")
    parser.add_argument("--process-id", type=int, default=None, metavar="I",
                        help="several processes: this one's index 0..N-1; 0 writes the run "
                             "directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="TrainConfig overrides, e.g. ppo.num_envs=64")
    return parser


def _check_distributed_args(parser: Any, args: Any) -> int:
    """The number of processes that --coordinator/--num-processes/--process-id ask for."""
    given = {"--coordinator": args.coordinator, "--num-processes": args.num_processes,
             "--process-id": args.process_id}
    if all(v is None for v in given.values()):
        return 1
    missing = [k for k, v in given.items() if v is None]
    if missing:
        parser.error("several processes need --coordinator, --num-processes and --process-id "
                     f"together; missing {', '.join(missing)}")
    host, _, port = args.coordinator.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        parser.error(f"--coordinator must be HOST:PORT (e.g. 10.0.0.1:12345), got "
                     f"{args.coordinator!r}")
    if args.num_processes < 1:
        parser.error(f"--num-processes must be >= 1, got {args.num_processes}")
    if not 0 <= args.process_id < args.num_processes:
        parser.error(f"--process-id must be in 0..{args.num_processes - 1}, got "
                     f"{args.process_id}")
    return args.num_processes


def init_distributed(coordinator: str, num_processes: int, process_id: int) -> None:
    """Join a multi-process run (`jax.distributed.initialize`), before JAX touches a device.

    Then `jax.devices()` lists every process's devices and Brax PPO's pmapped epoch spans
    them all (gradients and observation statistics averaged across processes); each
    process steps `num_envs / process_count` envs on its own devices. On CPU the
    cross-process collectives are gloo's (jax's default `jax_cpu_collectives_implementation`).
    """
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id)


def main(argv: list[str] | None = None, prog: str = "train.py") -> int:
    """train.py: parse, check every input before writing anything, train."""
    parser = build_parser(prog)
    # Intermixed: KEY=VALUE words may come before, between and after the options, as in
    # eval.py (plain parse_args takes only the first run of them and rejects the rest).
    args = parser.parse_intermixed_args(argv)
    overrides = list(args.overrides) + list(args.set_overrides)
    for item in overrides:
        if "=" not in item:
            parser.error(f"{item!r} is not a KEY=VALUE override (e.g. ppo.num_envs=64)")
    for name, value in (("--num-envs", args.num_envs), ("--timesteps", args.timesteps)):
        if value is not None and value <= 0:
            parser.error(f"{name} must be > 0, got {value}")
    if args.time_budget is not None and not (0 < args.time_budget < math.inf):
        parser.error(f"--time-budget must be a number of seconds > 0, got {args.time_budget}")
    if args.stop_at is not None and not (0 < args.stop_at <= 100):
        parser.error(f"--stop-at must be a distance percentage in (0, 100], got {args.stop_at}")
    if args.ablation is not None and args.ablation not in ABLATIONS:
        parser.error(f"unknown ablation {args.ablation!r}; valid: {', '.join(ABLATIONS)}")
    if args.same_settings and args.init_from is None:
        parser.error("--same-settings takes the settings of the checkpoint that --init-from "
                     "names; add --init-from RUN")
    if args.devices is not None and args.devices <= 0:
        parser.error(f"--devices must be > 0 (leave it out for all local devices), got "
                     f"{args.devices}")
    processes = _check_distributed_args(parser, args)
    if processes > 1:
        if args.time_budget is not None or args.stop_at is not None:
            parser.error("--time-budget and --stop-at need a single process: only process 0 sees the "
                         "checkpoints, and it cannot tell the others to stop")
        if args.resume and not args.run_dir:
            parser.error("--resume with several processes needs --run-dir (the same directory, "
                         "readable by every process)")
        # Before anything touches a JAX device (the backend is created on first use).
        init_distributed(args.coordinator, args.num_processes, args.process_id)
    lead = jax.process_index() == 0
    try:
        if args.resume:
            if args.run_dir:
                run_dir = pathlib.Path(args.run_dir)
            elif args.terrain:
                run_dir = latest_run_dir(args.terrain)
                if run_dir is None:
                    parser.error(f"nothing to resume: no runs/{args.terrain}-* directory")
            else:
                parser.error("--resume needs --run-dir (or --terrain to pick the newest run)")
            changed = [n for n, v in (("--num-envs", args.num_envs), ("--seed", args.seed),
                                      ("--init-from", args.init_from),
                                      ("overrides", overrides or None)) if v is not None]
            changed += ["--ablation"] if args.ablation is not None else []
            if changed:
                parser.error("--resume continues the saved config.json; drop "
                             + ", ".join(changed)
                             + " (only --timesteps may extend the run)")
            cfg, checkpoint = prepare_run(run_dir, None, resume=True, timesteps=args.timesteps,
                                          devices=args.devices)
            if args.terrain and args.terrain != cfg.env.terrain.kind:
                parser.error(f"--terrain {args.terrain} but {run_dir} trains "
                             f"{cfg.env.terrain.kind}")
        else:
            on_cpu = backend() == "cpu"
            if args.same_settings:
                cfg = resolve_same_settings(args.init_from, args.terrain, overrides,
                                            args.num_envs, args.timesteps, args.seed,
                                            args.ablation, devices=args.devices)
            else:
                if args.terrain is None:
                    parser.error("--terrain is required for a new run; choose from "
                                 + ", ".join(terrain.TERRAINS))
                if args.init_from is not None:  # before the overrides: init.levels etc. beat it
                    overrides = [f"init.path={args.init_from}"] + overrides
                cfg = resolve_config(args.terrain, overrides, args.num_envs, args.timesteps,
                                     args.seed, args.ablation or "full", on_cpu=on_cpu,
                                     devices=args.devices)
            kind = cfg.env.terrain.kind
            run_dir = pathlib.Path(args.run_dir) if args.run_dir else default_run_dir(kind)
            if lead:  # the other processes write nothing (and may see the lead's new dir)
                prepare_run(run_dir, cfg, resume=False)
            checkpoint = None
            cfg, init = prepare_init(cfg)
            if on_cpu and lead:
                what = ("the source run's settings (--same-settings), not the small CPU "
                        "profile" if args.same_settings else "small CPU configuration")
                print(f"no accelerator (jax backend: cpu): {what} "
                      f"({cfg.ppo.num_envs} envs, {cfg.ppo.num_timesteps:,} steps); "
                      "see --help to change it", file=sys.stderr, flush=True)
                notice = cpu_depth_notice(cfg, on_cpu)
                if notice:
                    print(notice, file=sys.stderr, flush=True)
            if init is not None and lead:
                print(f"starting from {init['path']} (step {init['step']:,}); changed from "
                      "its run: " + (", ".join(f"{k}={v[1]}" for k, v in init["changes"].items())
                                     or "nothing"), file=sys.stderr, flush=True)
    except UsageError as e:
        parser.error(str(e))
    if args.time_budget is not None:  # a per-call limit: it may differ on every --resume
        cfg = dataclasses.replace(cfg, time_budget_s=args.time_budget)
    if args.stop_at is not None:  # likewise per call
        cfg = dataclasses.replace(cfg, stop_at_pct=args.stop_at)
    try:
        train(cfg, run_dir, resume=args.resume, checkpoint=checkpoint,
              show_progress=not args.no_progress, init=None if args.resume else init)
    except UsageError as e:  # the checkpoint's observations do not fit the env (_Run)
        parser.error(str(e))
    return 0
