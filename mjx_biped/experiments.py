"""The paper's tables as commands: train the runs a table needs, evaluate them, write PAPER.md.

    python -m mjx_biped.experiments ablations --terrain stairs --time-budget 900
    python -m mjx_biped.experiments ablations --terrain stairs --presets no-link no-stage-1
    python -m mjx_biped.experiments perturbations difficulty main
    python -m mjx_biped.experiments report            # only rewrite results/PAPER.md
    python -m mjx_biped.experiments export --terrain stairs   # results -> policies/stairs
    python -m mjx_biped.experiments variant --run benchmarks/policies/steps_pathcmd_32M \
        --name path-command                     # a policy trained otherwise, beside the row

A table is a list of rows; a row names a training preset (presets.py) and how it is
evaluated (difficulty, perturbation). Rows that share a preset share its trained run, so the
"Stages 1, 2 and 3" policy serves the main table, the +-1000 N table and the d1/d8/d12 rows.

Where things go (all under --results, default results/):
  runs/<terrain>/<preset>[-blind]-s<seed>/   the train.py run directories (large; not committed)
  records/<terrain>__<preset>__s<seed>__d<d>__p<p>[__blind].json
                                     one evaluation each: the numbers, the training steps and
                                     wall-clock, cards, commit, and the commands (committed)
  curves/<terrain>-<preset>[-blind]-s<seed>.png   the run's training curve with its stage marks
  PAPER.md                           every table, our number beside the paper's, rendered
                                     from all records present (so sessions add up)

The camera is part of a run's name: a run with the depth camera (the paper's setting) has
none, one without it (`env.depth.enabled=false`, the state and the path command only: the
CPU profile's default) is `-blind`, so one results folder holds both for a cell. A training
call trains the camera its config has (overrides and, on a CPU, the CPU profile); a call
that starts one camera's run beside the other's says which word would resume that one. With
`--no-train`, and for `export`, the runs of every camera present are used, or only the one
an `env.depth.enabled=...` word names; `export` takes the depth run before the blind one.
PAPER.md shows a cell's depth records where it has any, else its blind ones (marked).

`export` copies the latest checkpoint of each terrain's "Stages 1, 2 and 3" run (preset full,
the first --seeds) into policies/<terrain>/ (config.json, the checkpoint, metrics, curve,
policy.json with its evaluation records and the commands, walk.png: frames of one evaluation
trial) so `python eval.py policies/<terrain>` works on a fresh clone, and rewrites the table
between the README's policy markers from every policies/*/policy.json.

`variant --run DIR --name NAME` evaluates any run (a fork with changed settings, say) as the
row to beat is evaluated (d10, no perturbation, --trials) into
records/variants/<terrain>__<name>.json, with every env setting it changed from the paper's
configuration and the steps of each run it was forked from; PAPER.md lists the variants in
a section of their own, never in a table's cells.

A run that exists is resumed (a run stopped by its time budget continues), one that is
complete is not trained again, one without a finished checkpoint (its call died before the
first) is moved aside to <preset>-s<seed>.unfinished-<time>/ and started afresh, and an
evaluation whose record matches the run's latest checkpoint is not repeated.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import time
from typing import Any, Callable

import numpy as np

from mjx_biped import evaluation, terrain
from mjx_biped.config import CurriculumStage

# The paper's numbers (percentage of total distance, 500 trials, d10 unless the row says).
PAPER: dict[str, dict[str, float]] = {
    "No stage 1, no stage 2": dict(flat=79.4, gaps=12.8, hurdles=10.3, stairs=12.4, steps=13.4),
    "Stage 1, no stage 2": dict(flat=5.5, gaps=5.3, hurdles=7.1, stairs=11.5, steps=14.2),
    "No stage 1, stage 2": dict(flat=88.7, gaps=1.5, hurdles=1.2, stairs=43.9, steps=1.9),
    "Stage 1 and 2": dict(flat=89.8, gaps=69.5, hurdles=79.0, stairs=55.8, steps=58.1),
    "Continuous decay": dict(flat=97.7, gaps=15.2, hurdles=22.8, stairs=38.7, steps=58.3),
    "Guide on base only": dict(flat=81.6, gaps=8.6, hurdles=2.7, stairs=12.2, steps=1.0),
    "No link to target": dict(flat=54.6, gaps=38.9, hurdles=40.9, stairs=28.8, steps=15.2),
    "Stages 1, 2 and 3": dict(flat=99.9, gaps=72.3, hurdles=58.5, stairs=57.6, steps=60.5),
    "Eval with +-1000 N: trained small 50 N": dict(flat=45.9, gaps=17.8, hurdles=28.5,
                                                   stairs=31.6, steps=21.7),
    "Eval with +-1000 N: trained large 1000 N": dict(flat=81.2, gaps=18.0, hurdles=21.3,
                                                     stairs=22.7, steps=9.4),
    "Eval with +-1000 N: curriculum 50->1000 N": dict(flat=87.1, gaps=35.7, hurdles=28.6,
                                                      stairs=45.6, steps=24.5),
    "Stages 1-3 evaluated at d1": dict(flat=100.0, gaps=45.3, hurdles=24.5, stairs=88.1,
                                       steps=12.5),
    "Stages 1-3 evaluated at d8": dict(flat=100.0, gaps=15.4, hurdles=62.3, stairs=80.2,
                                       steps=87.4),
    "Stages 1-3 evaluated at d12": dict(flat=94.5, gaps=11.5, hurdles=32.5, stairs=50.5,
                                        steps=26.7),
}

PAPER_TRIALS = 500
PERTURB_TEST = 1000.0  # N, the paper's perturbation test


@dataclasses.dataclass(frozen=True)
class Row:
    """One row of a table: the paper's label, the training preset, the evaluation settings."""

    label: str
    preset: str
    difficulty: int = 10
    perturb: float = 0.0


TABLES: dict[str, tuple[Row, ...]] = {
    # The Stage 1 / Stage 2 ablations and the other curriculum variants (paper Table 1).
    "ablations": (
        Row("No stage 1, no stage 2", "no-curriculum"),
        Row("Stage 1, no stage 2", "no-stage-2"),
        Row("No stage 1, stage 2", "no-stage-1"),
        Row("Stage 1 and 2", "stages-1-2"),
        Row("Continuous decay", "continuous-decay"),
        Row("Guide on base only", "guide-base-only"),
        Row("No link to target", "no-link"),
        Row("Stages 1, 2 and 3", "full"),
    ),
    # Stage 3: the three perturbation training modes, evaluated under +-1000 N.
    "perturbations": (
        Row("Eval with +-1000 N: trained small 50 N", "stages-1-2", perturb=PERTURB_TEST),
        Row("Eval with +-1000 N: trained large 1000 N", "perturb-large", perturb=PERTURB_TEST),
        Row("Eval with +-1000 N: curriculum 50->1000 N", "full", perturb=PERTURB_TEST),
    ),
    # The full curriculum's policy at other difficulties.
    "difficulty": (
        Row("Stages 1-3 evaluated at d1", "full", difficulty=1),
        Row("Stages 1-3 evaluated at d8", "full", difficulty=8),
        Row("Stages 1-3 evaluated at d12", "full", difficulty=12),
    ),
    # The row to beat.
    "main": (Row("Stages 1, 2 and 3", "full"),),
}
TABLE_NAMES = tuple(TABLES)


class ExperimentError(ValueError):
    """Bad input to the experiments command (printed as one line, exit code 2)."""


DEPTH, BLIND = "depth", "blind"
CAMERAS = (DEPTH, BLIND)  # the preference order of export and of PAPER.md's cells


def camera_of(cfg: Any) -> str:
    """A TrainConfig's camera: "depth" (the paper's policies) or "blind" (no depth image)."""
    return DEPTH if cfg.env.depth.enabled else BLIND


def other_camera(camera: str) -> str:
    """The camera that is not `camera`."""
    return BLIND if camera == DEPTH else DEPTH


def named_camera(overrides: list[str]) -> str | None:
    """The camera an `env.depth.enabled=...` override names (the last one wins); None if none."""
    from mjx_biped import config as config_lib

    named = [w for w in overrides if w.split("=", 1)[0].strip() == "env.depth.enabled"]
    if not named:
        return None
    return camera_of(config_lib.with_overrides(config_lib.TrainConfig(), named[-1:]))


# --------------------------------------------------------------------------------------
# Where things live.


@dataclasses.dataclass(frozen=True)
class Layout:
    """The results folder."""

    root: pathlib.Path

    @staticmethod
    def _name(preset: str, seed: int, camera: str) -> str:
        return f"{preset}-s{seed}" if camera == DEPTH else f"{preset}-{camera}-s{seed}"

    def run(self, kind: str, preset: str, seed: int, camera: str = DEPTH) -> pathlib.Path:
        return self.root / "runs" / kind / self._name(preset, seed, camera)

    def record(self, kind: str, row: Row, seed: int, camera: str = DEPTH) -> pathlib.Path:
        tag = "" if camera == DEPTH else f"__{camera}"
        return self.root / "records" / (
            f"{kind}__{row.preset}__s{seed}__d{row.difficulty}__p{row.perturb:g}{tag}.json")

    def variant(self, kind: str, name: str) -> pathlib.Path:
        """A variant's record: beside the tables' records, in a folder of its own, so that
        no table cell ever reads it."""
        return self.root / "records" / "variants" / f"{kind}__{name}.json"

    def curve(self, kind: str, preset: str, seed: int, camera: str = DEPTH) -> pathlib.Path:
        return self.root / "curves" / f"{kind}-{self._name(preset, seed, camera)}.png"

    def cameras(self, kind: str, preset: str, seed: int) -> list[str]:
        """The cameras whose run of (kind, preset, seed) exists here, depth first."""
        return [c for c in CAMERAS if self.run(kind, preset, seed, c).exists()]

    @property
    def paper(self) -> pathlib.Path:
        return self.root / "PAPER.md"


def rows_of(tables: list[str]) -> list[Row]:
    """The distinct rows of the named tables, in order."""
    out: list[Row] = []
    for name in tables:
        if name not in TABLES:
            raise ExperimentError(f"unknown table {name!r}; valid: {', '.join(TABLE_NAMES)}")
        out += [r for r in TABLES[name] if r not in out]
    return out


def rows_with_presets(rows: list[Row], presets: list[str] | None) -> list[Row]:
    """The rows trained with one of `presets` (None: all of them); every name must be a
    preset of some row of the tables asked for."""
    if presets is None:
        return rows
    known = presets_of(rows)
    unknown = [p for p in presets if p not in known]
    if unknown:
        raise ExperimentError(f"preset {unknown[0]!r} trains no row of these tables; valid: "
                              f"{', '.join(known)}")
    return [r for r in rows if r.preset in presets]


def presets_of(rows: list[Row]) -> list[str]:
    """The training presets the rows need, each once."""
    return list(dict.fromkeys(r.preset for r in rows))


# What a measurement runs: the package, the models and the entry points. The experiments'
# own outputs (results/, policies/) and the prose beside them are not, so a record written
# by the last command of a chain does not make the next command's records "-dirty".
CODE_PATHS = ("mjx_biped", "models", "pyproject.toml", "train.py", "eval.py")


@functools.cache
def commit_id() -> str:
    """The commit being measured: MJX_BIPED_COMMIT where set (the device copy of the tree has
    no .git), else git's short hash, with "-dirty" when CODE_PATHS differ from it
    (uncommitted edits or untracked files there).

    Read once per process (main reads it first): the code a long evaluation runs is the
    code it imported at its start, not what the tree holds when a record is written hours
    later."""
    if os.environ.get("MJX_BIPED_COMMIT"):
        return os.environ["MJX_BIPED_COMMIT"]
    try:
        def git(*args: str) -> str:
            return subprocess.check_output(["git", *args], text=True,
                                           stderr=subprocess.DEVNULL).strip()

        head = git("rev-parse", "--short=7", "HEAD")
        # ":(top)": from the repository's root, whichever folder the command runs in
        changed = git("status", "--porcelain", "--", *(f":(top){c}" for c in CODE_PATHS))
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if changed else "")


def _write_json(path: pathlib.Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------
# Train and evaluate.


# Per-call settings a resumed run may take anew; every other difference is a different run.
_PER_CALL = ("time_budget_s", "stop_at_pct", "ppo.num_timesteps", "devices")


def per_call_overrides(overrides: list[str]) -> list[str]:
    """The KEY=VALUE words among `overrides` that set a per-call setting (_PER_CALL)."""
    return [w for w in overrides if w.split("=", 1)[0].strip() in _PER_CALL]


def _setting(cfg: Any, key: str) -> Any:
    """The value of a dotted key (e.g. ppo.cnn.pool) in a config tree."""
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def config_conflicts(layout: Layout, kind: str, preset: str, seed: int, camera: str,
                     overrides: list[str], num_envs: int | None,
                     timesteps: int | None = None) -> list[str]:
    """The settings (dotted keys) in which an existing run differs from what this call asks.

    An existing run is resumed with its saved config, so overrides for it would be ignored
    without a word; the caller refuses instead. Empty when the run does not exist or agrees.
    A run whose saved camera is not its name's (a blind run kept under a depth run's name,
    as results folders before the camera was in the name have them) always conflicts.
    A total (`timesteps`, or ppo.num_timesteps=N) below the run's own raises UsageError:
    a resume only extends a run (`training.extend_run`).
    """
    from mjx_biped import config as config_lib
    from mjx_biped import training

    run_dir = layout.run(kind, preset, seed, camera)
    config_file = training.RunDir(run_dir).config
    if not config_file.exists() or not training.has_finished_checkpoint(run_dir):
        return []  # nothing to resume: train_run starts it afresh with these settings
    try:
        saved = training.load_config(config_file)
    except training.CheckpointError as e:  # an unreadable run cannot be resumed either
        raise training.UsageError(f"cannot resume: {e}") from None
    if camera_of(saved) != camera:
        return ["env.depth.enabled"]
    length = [w for w in overrides if w.split("=", 1)[0].strip() == "ppo.num_timesteps"]
    if length:
        timesteps = config_lib.with_overrides(saved, length).ppo.num_timesteps
    if timesteps is not None:
        training.extend_run(saved, timesteps)
    if not (overrides or num_envs is not None):
        return []
    asked = training.resolve_config(kind, overrides, num_envs, None, seed, preset)
    # Only the keys this call names (resolve_config has checked them): the rest (the CPU
    # profile, say) may differ by machine.
    named = {w.split("=", 1)[0].strip() for w in overrides}
    named |= {"ppo.num_envs"} if num_envs is not None else set()
    return sorted(k for k in named
                  if k not in _PER_CALL and _setting(asked, k) != _setting(saved, k))


def train_run(layout: Layout, kind: str, preset: str, seed: int, camera: str,
              overrides: list[str], timesteps: int | None, num_envs: int | None,
              time_budget: float | None, say: Callable[[str], None]) -> pathlib.Path:
    """Train (or resume) one run, `camera` being its config's; returns its directory."""
    from mjx_biped import config as config_lib
    from mjx_biped import training

    run_dir = layout.run(kind, preset, seed, camera)
    if run_dir.exists() and not training.has_finished_checkpoint(run_dir):
        # An earlier call stopped before its first checkpoint (a crash, a lost machine):
        # nothing to resume, so start afresh, keeping its files (its log says why) aside.
        aside = run_dir.with_name(f"{run_dir.name}.unfinished-{time.strftime('%Y%m%d-%H%M%S')}")
        run_dir.rename(aside)
        say(f"{run_dir}: no finished checkpoint to resume; its files moved to {aside.name}, "
            "starting the run afresh")
    if run_dir.exists():
        cfg, checkpoint = training.prepare_run(run_dir, None, resume=True, timesteps=timesteps)
        # The per-call settings this call names apply to the resumed run too (e.g.
        # ppo.num_timesteps=1e8 extends it, as --timesteps does); the saved config is the
        # run's for everything else (config_conflicts has refused any other difference).
        per_call = per_call_overrides(overrides)
        if per_call:
            asked = config_lib.with_overrides(cfg, per_call)
            # ppo.num_timesteps=N as --timesteps N: it may extend the run, not shorten it.
            training.extend_run(cfg, asked.ppo.num_timesteps)
            cfg = asked
            training.validate(cfg)
        if checkpoint["step"] >= cfg.ppo.num_timesteps:
            say(f"{run_dir}: complete at {checkpoint['step']:,} steps")
            return run_dir
    else:
        cfg = training.resolve_config(kind, overrides, num_envs, timesteps, seed, preset)
        checkpoint = None
        other = other_camera(camera)
        other_dir = layout.run(kind, preset, seed, other)
        if training.has_finished_checkpoint(other_dir):
            # A call meant to resume the other camera's run but missing its
            # env.depth.enabled word lands here: say so before the compile, not after it.
            say(f"{run_dir}: a new {camera} run; the {other} run {other_dir.name} beside it is "
                f"left as it is (add env.depth.enabled={str(other == DEPTH).lower()} to resume "
                "that one)")
        training.prepare_run(run_dir, cfg, resume=False)
    if time_budget:
        cfg = dataclasses.replace(cfg, time_budget_s=float(time_budget))
    training.train(cfg, run_dir, resume=checkpoint is not None, checkpoint=checkpoint,
                   show_progress=sys.stderr.isatty(), log=say)
    return run_dir


def evaluate_row(layout: Layout, kind: str, row: Row, seed: int, camera: str, trials: int,
                 command: str, say: Callable[[str], None]) -> dict | None:
    """Evaluate the run of (kind, row.preset, seed, camera) as the row asks; write and return
    its record.

    None when the run has no finished checkpoint yet. A record already written for the same
    checkpoint step and trial count is returned as is.
    """
    from mjx_biped import training

    run_dir = layout.run(kind, row.preset, seed, camera)
    try:
        _, step = training.find_checkpoint(run_dir)
    except evaluation.CheckpointError:
        return None
    out = layout.record(kind, row, seed, camera)
    if out.exists():
        old = json.loads(out.read_text())
        if old.get("env_steps") == step and old.get("trials") == trials:
            if "train_curriculum" not in old:  # a record from before the field: add it
                old["train_curriculum"] = train_curriculum(training.read_checkpoint(run_dir)[1])
                _write_json(out, old)
            return old
    policy, cfg = evaluation.load_policy(str(run_dir))
    env = evaluation.eval_env_for(cfg, row.difficulty)
    result = evaluation.evaluate(policy, env, trials=trials, difficulty=row.difficulty,
                                 perturb=row.perturb, seed=seed)
    _, levels, meta = training.read_checkpoint(run_dir)
    metrics = training.read_metrics(run_dir / "metrics.jsonl")
    record = {
        "label": row.label, "terrain": kind, "preset": row.preset, "seed": seed,
        "difficulty": row.difficulty, "perturb": row.perturb, "trials": trials,
        **_result_fields(result),
        "paper_distance_pct": PAPER.get(row.label, {}).get(kind),
        "env_steps": step, "train_wall_s": float(meta.get("wall_s", 0.0)),
        "train_steps_per_s": _mean_sps(metrics),
        "train_curriculum": train_curriculum(levels),
        "num_envs": cfg.ppo.num_envs, "depth": cfg.env.depth.enabled,
        "card": training.device_kind(),
        "train_cards": meta.get("cards", [training.UNRECORDED_CARD]), "commit": commit_id(),
        "date": datetime.date.today().isoformat(),
        "command": command,
        "train_command": (f"python train.py --terrain {kind} --ablation {row.preset} "
                          f"--seed {seed} --run-dir {run_dir}"),
        "eval_command": (f"python eval.py {run_dir} --difficulty {row.difficulty} --trials "
                         f"{trials} --seed {seed}"
                         + (f" --perturb {row.perturb:g}" if row.perturb else "")),
    }
    _write_json(out, record)
    curve = run_dir / "curve.png"
    if curve.exists():
        layout.curve(kind, row.preset, seed, camera).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(curve, layout.curve(kind, row.preset, seed, camera))
    say(f"{kind} {row.label} ({camera}): {record['distance_pct']:.1f}% (paper "
        f"{record['paper_distance_pct']}) after {step:,} steps")
    return record


# The numbers of an evaluation (evaluation.evaluate) that a record keeps.
RESULT_FIELDS = ("distance_pct", "distance_pct_ci95", "success_rate", "fall_rate",
                 "fall_pit_rate", "fall_leg_rate", "histogram")


def _result_fields(result: dict) -> dict:
    return {k: result[k] for k in RESULT_FIELDS}


def train_curriculum(levels: dict | None) -> dict | None:
    """Where the run's curriculum stood at the evaluated checkpoint: the fraction of envs in
    each stage ("1", "2", "3", "done") and the mean difficulty, guide and perturbation
    levels. None for a checkpoint without per-env levels."""
    if not levels or "stage" not in levels:
        return None
    stage = np.asarray(levels["stage"]).reshape(-1)
    names = {int(s): str(int(s)) for s in CurriculumStage}
    names[int(CurriculumStage.DONE)] = "done"
    out: dict = {"stages": {names[int(s)]: float(np.mean(stage == s))
                            for s in sorted(set(stage.tolist())) if int(s) in names}}
    for key in ("difficulty", "guide", "perturb"):
        if key in levels:
            out[f"{key}_mean"] = float(np.mean(levels[key]))
    return out


def _unfinished(records: list[dict]) -> str:
    """The mark after a cell's number where its policies' curricula had not ended: ' stage 3
    at 412 N' (the stage most envs were in; when that is stage 3, the mean push level over
    all envs), or ' k of n unfinished' over several seeds ('' when all ended or the records
    do not say).

    The paper's numbers are of finished curricula; one of ours that stopped short (a
    +-1000 N evaluation of a policy that trained under 412 N pushes, say) is marked where
    it stands."""
    states = [r.get("train_curriculum") for r in records]
    open_ = [c for c in states if c and c.get("stages", {}).get("done", 0.0) < 1.0]
    if not open_:
        return ""
    if len(records) > 1:
        return f" {len(open_)} of {len(records)} unfinished"
    return f" {curriculum_state(open_[0])}"


def curriculum_state(summary: dict | None) -> str:
    """Where one run's curriculum stood (a `train_curriculum` summary) in a few words:
    'done' when every env had finished it, else the stage most envs were in and that
    stage's level, as a mean over all envs: 'stage 1 at d6.8' (difficulty), 'stage 2 at
    f 0.79' (guide level: a continuous decay's policy at 0.79 was trained with most of the
    guide on), 'stage 3 at 412 N' (push magnitude); '-' when unknown."""
    if not summary or "stages" not in summary:
        return "-"
    stages = {k: v for k, v in summary["stages"].items() if k != "done"}
    if not stages or summary["stages"].get("done", 0.0) >= 1.0:
        return "done"
    most = max(stages, key=stages.get)
    level = {str(int(CurriculumStage.TERRAIN)): ("difficulty_mean", "d{:.1f}"),
             str(int(CurriculumStage.GUIDE)): ("guide_mean", "f {:.2f}"),
             str(int(CurriculumStage.PERTURB)): ("perturb_mean", "{:.0f} N")}.get(most)
    at = f" at {level[1].format(summary[level[0]])}" if level and level[0] in summary else ""
    return f"stage {most}{at}"


def _mean_sps(rows: list[dict]) -> float | None:
    values = [r["sps"] for r in rows if r.get("sps")]
    return float(np.median(values)) if values else None


# --------------------------------------------------------------------------------------
# Variants: policies trained with settings the paper fixes otherwise.

VARIANT_ROW = TABLES["main"][0]  # judged as the row to beat is: d10, no perturbation
VARIANT_NAME = re.compile(r"[a-z0-9][a-z0-9_-]*")


def variant_changes(cfg: Any) -> dict[str, list]:
    """{env key: [the paper's value, the variant's]} for each env setting (what the robot
    observes, is rewarded for, helped and pushed by, the curriculum's rules) in which `cfg`
    differs from the configuration that the tables train its preset with on a GPU. PPO's
    settings are left out: the paper gives none of them."""
    from mjx_biped import config as config_lib, training

    paper = training.resolve_config(cfg.env.terrain.kind, ablation=cfg.ablation, on_cpu=False)
    return {f"env.{k}": v for k, v in config_lib.changes(paper.env, cfg.env).items()}


def _step_dir(path: str, base: pathlib.Path) -> pathlib.Path | None:
    """The checkpoint step directory an init.path names, here: the longest tail of it (run,
    checkpoints, step at least) that exists under `base`, else the path as recorded; None if
    neither exists. The tail first: a path written on another checkout (the device's) names
    the same committed folder, and this checkout's copy is the one its records should name,
    even where the other checkout also exists on this machine."""
    recorded = pathlib.Path(path)
    parts = recorded.parts
    for i in range(1 if recorded.is_absolute() else 0, len(parts) - 2):  # "/" is no tail
        tail = base.joinpath(*parts[i:])
        if tail.is_dir() and tail.name.isdigit():
            return tail
    return recorded if recorded.is_dir() else None


def _relative(path: pathlib.Path, base: pathlib.Path) -> str:
    """`path` relative to `base` where it lies under it (so a record reads the same on
    every checkout), else as it is."""
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(path)


def lineage(run_dir: pathlib.Path, base: pathlib.Path = pathlib.Path(".")) -> list[dict]:
    """The run and the runs it was forked from (--init-from), the run first: each
    {"run", "steps", "wall_s", "cards"}, the steps, wall-clock and cards it trained with up
    to the checkpoint taken from it (the run's own: its latest). A source that cannot be
    found here ends the list with {"run": the recorded path, "steps": init.json's from_step,
    "missing": True}."""
    from mjx_biped import training

    out: list[dict] = []
    step_dir: pathlib.Path | None = None
    run = run_dir
    while True:
        if step_dir is None:
            _, step = training.find_checkpoint(run)
        else:
            step = int(step_dir.name)
        _, _, meta = training.read_checkpoint(step_dir or run)
        out.append({"run": _relative(run, base), "steps": step,
                    "wall_s": float(meta.get("wall_s", 0.0)),
                    "cards": list(meta.get("cards", [training.UNRECORDED_CARD]))})
        source = training.load_config(run / "config.json").init.path
        if not source or len(out) > 32:  # 32: a loop of forks is no lineage
            return out
        step_dir = _step_dir(source, base)
        if step_dir is None:
            init = run / "init.json"
            steps = json.loads(init.read_text()).get("from_step") if init.exists() else None
            out.append({"run": source, "steps": steps, "missing": True})
            return out
        run = step_dir.parent.parent


def evaluate_variant(layout: Layout, run_dir: pathlib.Path, name: str, seed: int, trials: int,
                     command: str, say: Callable[[str], None]) -> dict:
    """Evaluate `run_dir` as the row to beat is evaluated and write its variant record: the
    numbers beside the paper's row, the settings it changed from the paper's, and the steps
    of every run it was forked from. A record for the same checkpoint and trials is kept."""
    from mjx_biped import training

    policy, cfg = evaluation.load_policy(str(run_dir))
    kind = cfg.env.terrain.kind
    _, step = training.find_checkpoint(run_dir)
    out = layout.variant(kind, name)
    if out.exists():
        old = json.loads(out.read_text())
        if (old.get("run"), old.get("env_steps"), old.get("trials")) == (str(run_dir), step,
                                                                         trials):
            if any("cards" not in r for r in old["lineage"] if not r.get("missing")):
                # A record from before the lineage's cards: add them (no evaluation needed).
                old["lineage"] = lineage(run_dir)
                old["train_cards"] = _lineage_cards(old["lineage"])
                old["lineage_wall_s"] = sum(r.get("wall_s", 0.0) for r in old["lineage"])
                _write_json(out, old)
            return old
    row = VARIANT_ROW
    env = evaluation.eval_env_for(cfg, row.difficulty)
    result = evaluation.evaluate(policy, env, trials=trials, difficulty=row.difficulty,
                                 perturb=row.perturb, seed=seed)
    _, levels, meta = training.read_checkpoint(run_dir)
    runs = lineage(run_dir)
    record = {
        "variant": name, "label": row.label, "terrain": kind, "preset": cfg.ablation,
        "seed": seed, "difficulty": row.difficulty, "perturb": row.perturb, "trials": trials,
        **_result_fields(result),
        "paper_distance_pct": PAPER[row.label][kind],
        "changes": variant_changes(cfg),
        "run": str(run_dir), "env_steps": step, "lineage": runs,
        "lineage_env_steps": sum(r["steps"] or 0 for r in runs),
        "lineage_complete": not any(r.get("missing") for r in runs),
        "lineage_wall_s": sum(r.get("wall_s", 0.0) for r in runs),
        "train_wall_s": float(meta.get("wall_s", 0.0)),
        "train_curriculum": train_curriculum(levels),
        "num_envs": cfg.ppo.num_envs, "depth": cfg.env.depth.enabled,
        "card": training.device_kind(),
        "train_cards": _lineage_cards(runs), "commit": commit_id(),
        "date": datetime.date.today().isoformat(), "command": command,
        "eval_command": (f"python eval.py {run_dir} --difficulty {row.difficulty} --trials "
                         f"{trials} --seed {seed}"),
    }
    _write_json(out, record)
    say(f"{kind} variant {name}: {record['distance_pct']:.1f}% (the paper's {row.label}: "
        f"{record['paper_distance_pct']}) after {record['lineage_env_steps']:,} steps over "
        f"{len(runs)} run(s)")
    return record


def _lineage_cards(runs: list[dict]) -> list[str]:
    """Every card that trained a lineage's runs, each once, the earliest run's first."""
    cards: list[str] = []
    for r in reversed(runs):
        cards += [c for c in r.get("cards", []) if c not in cards]
    return cards


def load_variants(layout: Layout) -> list[dict]:
    folder = layout.root / "records" / "variants"
    return ([json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
            if folder.is_dir() else [])


def _setting_text(key: str, value: Any) -> str:
    """One changed setting as a KEY=VALUE word would give it ("env.path_obs.lookahead=0,0.5,1")."""
    if isinstance(value, bool):
        value = str(value).lower()
    elif isinstance(value, list):
        value = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) or "()"
    elif isinstance(value, float):
        value = f"{value:g}"
    return f"{key}={value}"


def render_variants(variants: list[dict]) -> list[str]:
    """PAPER.md's variants section (no lines when there are none)."""
    if not variants:
        return []
    lines = [
        f"## Beyond the paper: variants ({VARIANT_ROW.label}, d{VARIANT_ROW.difficulty}, no "
        "perturbation)", "",
        "Policies trained with settings the paper fixes otherwise, each judged as the row to",
        "beat is (`python -m mjx_biped.experiments variant --run DIR --name NAME`). They are",
        "not reproductions: the tables above keep the paper's configuration. `changed` lists",
        "every env setting that differs from the configuration the tables train (PPO's",
        "settings aside: the paper gives none); `env steps` sums the run and every run it was",
        "forked from (`--init-from`), which also trained its networks.", "",
        "| terrain | variant | ours | the paper's row | changed | env steps (runs) |",
        "| --- | --- | --- | --- | --- | --- |"]
    for r in variants:
        lo, hi = r["distance_pct_ci95"]
        changed = ", ".join(f"`{_setting_text(k, v[1])}`" for k, v in r["changes"].items())
        steps = f"{r['lineage_env_steps']:,} ({len(r['lineage'])})" + (
            "" if r.get("lineage_complete", True) else ", a source missing")
        lines.append(f"| {r['terrain']} | {r['variant']} | {r['distance_pct']:.1f} "
                     f"[{lo:.1f}, {hi:.1f}]{_marks([r])} | {r['paper_distance_pct']:g} | "
                     f"{changed or 'nothing'} | {steps} |")
    lines += ["", "| terrain | variant | seed | camera | envs | trials | run (its steps) | "
              "forked from (steps) | train wall-clock (all runs) | cards (train / eval) | "
              "commit | date | command |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in variants:
        sources = "; ".join(f"{s['run']} ({s['steps']:,})" if s.get("steps") is not None
                            else f"{s['run']} (?)" for s in r["lineage"][1:]) or "-"
        lines.append(f"| {r['terrain']} | {r['variant']} | {r['seed']} | {_camera(r)} | "
                     f"{r.get('num_envs', '-')} | {r['trials']} | {r['run']} "
                     f"({r['env_steps']:,}) | {sources} | "
                     f"{r.get('lineage_wall_s', r['train_wall_s']) / 60:.1f} min | "
                     f"{_cards(r)} | {r['commit']} | "
                     f"{r['date']} | `{r['command']}` |")
    return lines + [""]


# --------------------------------------------------------------------------------------
# The report.


def load_records(layout: Layout) -> list[dict]:
    folder = layout.root / "records"
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


def _blind(records: list[dict]) -> str:
    """The mark after a cell's number where its runs lacked the depth camera: ' blind', or
    ' k of n blind' when only some seeds did ('' when none).

    The paper's policies see the depth image; a cell trained without it (the state and the
    path command only) answers another question, so the table says so where the number is.
    """
    n = sum(1 for r in records if r.get("depth") is False)
    if n == 0:
        return ""
    return " blind" if n == len(records) else f" {n} of {len(records)} blind"


def _depth_first(records: list[dict]) -> list[dict]:
    """One cell's records, a seed's blind ones left out where that seed also has a depth
    record: the paper's cells saw depth, so a blind number stands in only where none did."""
    seen = {r["seed"] for r in records if _camera(r) != BLIND}
    return [r for r in records if _camera(r) != BLIND or r["seed"] not in seen]


def _cell(records: list[dict]) -> str:
    """Our number for one cell: one seed as "m [lo, hi]", several as "mean +- sd (n seeds)"."""
    if not records:
        return "-"
    values = [r["distance_pct"] for r in records]
    if len(values) == 1:
        lo, hi = records[0]["distance_pct_ci95"]
        return f"{values[0]:.1f} [{lo:.1f}, {hi:.1f}]{_marks(records)}"
    return (f"{np.mean(values):.1f} +- {np.std(values, ddof=1):.1f} ({len(values)} seeds)"
            f"{_marks(records)}")


def _marks(records: list[dict]) -> str:
    """The cell's marks after its number, comma-separated: ' blind, stage 3 at 412 N'."""
    marks = [m.strip() for m in (_blind(records), _unfinished(records)) if m]
    return f" {', '.join(marks)}" if marks else ""


def _camera(record: dict) -> str:
    return {True: "depth", False: "blind"}.get(record.get("depth"), "-")


def _cards(record: dict) -> str:
    """The cards that trained a record's run, then the one that evaluated it."""
    from mjx_biped import training

    trained = ", ".join(record.get("train_cards") or [training.UNRECORDED_CARD])
    return f"{trained} / {record['card']}"


def render_report(records: list[dict], variants: list[dict] | None = None) -> str:
    """PAPER.md: each table with our numbers beside the paper's, then every record's details."""
    kinds = terrain.TERRAINS
    lines = [
        "# The paper's tables, reproduced",
        "",
        "Generated by `python -m mjx_biped.experiments` from the records in `records/`; do not",
        "edit by hand. Each cell: ours (one seed: mean percentage of the path travelled with its",
        "95% interval over the trials; several seeds: mean +- standard deviation over seeds)",
        "and, in parentheses, the paper's (500 trials, d10 unless the row says). A `-` has not",
        "been run yet. A cell marked `blind` was trained without the depth camera (the state",
        "and the path command only), which the paper's policies had. A cell marked `stage s`",
        "comes from a policy whose curriculum had not ended: most of its envs were still in",
        "stage s when training stopped, at the mean level over its envs of that stage's",
        "curriculum (`d` difficulty, `f` guide level, `N` push magnitude), where the paper's",
        "policies finished theirs. How each number was made (trials,",
        "seed, steps, wall-clock, cards, commit, command) is listed under the tables.",
        "",
    ]
    titles = {"ablations": "Curriculum ablations (d10, no perturbation)",
              "perturbations": "Stage 3: evaluated with +-1000 N perturbations (d10)",
              "difficulty": "Stages 1-3 at other difficulties",
              "main": "The row to beat: Stages 1, 2 and 3 at d10"}
    for name, rows in TABLES.items():
        lines += [f"## {titles[name]}", "", "| | " + " | ".join(kinds) + " |",
                  "| --- |" + " --- |" * len(kinds)]
        for row in rows:
            cells = []
            for kind in kinds:
                mine = [r for r in records if r["terrain"] == kind and r["preset"] == row.preset
                        and r["difficulty"] == row.difficulty
                        and float(r["perturb"]) == row.perturb]
                mine = _depth_first(mine)
                cells.append(f"{_cell(mine)} ({PAPER[row.label][kind]:g})")
            lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += render_variants(variants or [])
    lines += ["## How each number was made", "",
              "| terrain | preset | seed | camera | envs | eval | trials | env steps | "
              "train wall-clock | train steps/s | cards (train / eval) | commit | date | command |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        sps = f"{r['train_steps_per_s']:,.0f}" if r.get("train_steps_per_s") else "-"
        lines.append(
            f"| {r['terrain']} | {r['preset']} | {r['seed']} | "
            f"{_camera(r)} | {r.get('num_envs', '-')} | "
            f"d{r['difficulty']}"
            + (f", +-{r['perturb']:g} N" if r["perturb"] else "")
            + f" | {r['trials']} | {r['env_steps']:,} | {r['train_wall_s'] / 60:.1f} min | {sps}"
            f" | {_cards(r)} | {r['commit']} | {r['date']} | `{r['command']}` |")
    curves = sorted({(r["terrain"], r["preset"], r["seed"], _camera(r) == BLIND)
                     for r in records})
    if curves:
        lines += ["", "## Training curves (stage marks: where each curriculum stage ended)", ""]
        lines += [f"![{k} {p} seed {s}{' blind' if b else ''}](curves/{k}-"
                  f"{Layout._name(p, s, BLIND if b else DEPTH)}.png)" for k, p, s, b in curves]
    return "\n".join(lines) + "\n"


def write_report(layout: Layout) -> pathlib.Path:
    text = render_report(load_records(layout), load_variants(layout))
    layout.root.mkdir(parents=True, exist_ok=True)
    tmp = layout.paper.with_name(f".{layout.paper.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, layout.paper)
    return layout.paper


# --------------------------------------------------------------------------------------
# Pretrained policies.

POLICY_PRESET = "full"  # the "Stages 1, 2 and 3" row: the policy users get
README_BEGIN = "<!-- policies:begin (python -m mjx_biped.experiments export) -->"
README_END = "<!-- policies:end -->"


def _main_record(records: list[dict]) -> dict | None:
    """The record of the main table's row (d10, no perturbation) among a run's records."""
    row = TABLES["main"][0]
    return next((r for r in records if r["difficulty"] == row.difficulty
                 and float(r["perturb"]) == row.perturb), None)


def _exportable(layout: Layout, kind: str, seed: int, camera: str
                ) -> tuple[pathlib.Path, int, list[dict]] | str:
    """(checkpoints folder, step, the run's records at that step) of (kind, full, seed,
    camera), or why it cannot be exported."""
    from mjx_biped import training

    run_dir = layout.run(kind, POLICY_PRESET, seed, camera)
    try:
        directory, step = training.find_checkpoint(run_dir)
    except evaluation.CheckpointError as e:
        return f"no finished run ({e})"
    records = [r for r in load_records(layout) if r["terrain"] == kind
               and r["preset"] == POLICY_PRESET and r["seed"] == seed and r["env_steps"] == step
               and _camera(r) in (camera, "-")]
    if _main_record(records) is None:
        hint = "" if camera == DEPTH else " env.depth.enabled=false"
        return (f"{run_dir} at step {step:,} has no d{TABLES['main'][0].difficulty} record; run "
                f"`python -m mjx_biped.experiments main --terrain {kind} --no-train{hint}` first")
    return directory, step, records


def export_policy(layout: Layout, kind: str, seed: int, policies: pathlib.Path,
                  say: Callable[[str], None], frames: bool = True,
                  camera: str | None = None) -> dict | None:
    """Copy the latest checkpoint of (kind, full, seed) into policies/<kind>; its policy.json.

    The run with `camera`, or, when None, the depth run if it can be exported, else the
    blind one. None (and a message) when there is no finished run or it has no d10 record at
    that checkpoint yet (evaluate it first: its numbers go with it). The folder is built
    beside the old one and swapped in, so a failure leaves the old policy whole.
    """
    from mjx_biped import training

    why = []
    for cam in ([camera] if camera else list(CAMERAS)):
        found = _exportable(layout, kind, seed, cam)
        if not isinstance(found, str):
            break
        why.append(f"{cam}: {found}")
    else:
        say(f"{kind}: nothing to export; " + "; ".join(why))
        return None
    directory, step, records = found
    run_dir = layout.run(kind, POLICY_PRESET, seed, cam)
    main = _main_record(records)
    policies.mkdir(parents=True, exist_ok=True)
    out = policies / kind
    tmp = policies / f".{kind}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        step_dir = next(c for c in directory.iterdir() if c.name.isdigit() and int(c.name) == step)
        shutil.copytree(step_dir, tmp / "checkpoints" / step_dir.name)
        for name in ("config.json", "metrics.jsonl", "curve.png"):
            if (run_dir / name).exists():
                shutil.copyfile(run_dir / name, tmp / name)
        meta = training.read_checkpoint(tmp)[2]
        policy = {
            "terrain": kind, "preset": POLICY_PRESET, "seed": seed, "env_steps": step,
            "params_digest": meta["params_digest"], "train_wall_s": main["train_wall_s"],
            "num_envs": main["num_envs"], "depth": main["depth"], "card": main["card"],
            "train_cards": main.get("train_cards", [training.UNRECORDED_CARD]),
            "trained_at_commit": main["commit"], "exported_at_commit": commit_id(),
            "train_curriculum": main.get("train_curriculum"),
            "date": datetime.date.today().isoformat(), "source_run": str(run_dir),
            "eval_command": f"python eval.py {out}",
            "evaluations": [{k: r[k] for k in (
                "label", "difficulty", "perturb", "trials", "distance_pct",
                "distance_pct_ci95", "success_rate", "paper_distance_pct", "eval_command",
                "command")} for r in sorted(records, key=lambda r: (r["perturb"],
                                                                    r["difficulty"]))],
        }
        _write_json(tmp / "policy.json", policy)
        if frames:
            _walk_picture(tmp, kind, main, say)
        else:
            _keep_walk_picture(out, tmp, policy["params_digest"])
        if out.exists():
            old = policies / f".{kind}.old-{os.getpid()}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    say(f"{kind}: exported step {step:,} to {out} ({size / 1e6:.1f} MB): "
        f"{main['distance_pct']:.1f}% at d{main['difficulty']}")
    return policy


WALK_TRIALS = 3  # trials of the export's walk.png rollout (the picture shows the first)


def _keep_walk_picture(old: pathlib.Path, new: pathlib.Path, digest: str) -> None:
    """Without frames (`--no-frames`), carry the old folder's walk.png over when it shows
    the same parameters, so re-exporting for new evaluation records keeps its picture; a
    picture of other parameters is left behind (it would show another policy)."""
    try:
        same = json.loads((old / "policy.json").read_text())["params_digest"] == digest
    except (OSError, ValueError, KeyError):
        return
    if same and (old / "walk.png").is_file():
        shutil.copyfile(old / "walk.png", new / "walk.png")


def _walk_picture(folder: pathlib.Path, kind: str, main: dict, say: Callable[[str], None]
                  ) -> None:
    """walk.png: four moments of the first of WALK_TRIALS evaluation trials (needs OpenGL)."""
    from mjx_biped import render

    policy, cfg = evaluation.load_policy(str(folder))
    env = evaluation.eval_env_for(cfg, main["difficulty"])
    result = evaluation.evaluate(policy, env, trials=WALK_TRIALS, difficulty=main["difficulty"],
                                 seed=main["seed"])
    trials = result["_trials"]
    try:
        render.trial_strip(env, trials, folder / "walk.png", title=(
            f"{kind}, d{main['difficulty']}, evaluation trial 0: "
            f"{float(trials.distance_frac[0]) * 100:.0f}% of the path"))
    except render.RenderError as e:
        say(f"{kind}: no walk.png ({e})")


def policies_table(policies: pathlib.Path, base: pathlib.Path = pathlib.Path(".")) -> str:
    """The README's table of the committed policies, from their policy.json files (pictures
    linked relative to `base`, the README's folder)."""
    lines = ["| terrain | camera | d10 distance % (95% CI), trials | paper | success | "
             "curriculum at the end | env steps | train wall-clock | cards (train / eval) | "
             "frames |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for path in sorted(policies.glob("*/policy.json")):
        p = json.loads(path.read_text())
        main = _main_record(p["evaluations"])
        if main is None:
            continue
        lo, hi = main["distance_pct_ci95"]
        walk = path.parent / "walk.png"
        link = pathlib.Path(os.path.relpath(walk.resolve(), base.resolve())).as_posix()
        pic = f"![{p['terrain']}]({link})" if walk.exists() else "-"
        lines.append(
            f"| {p['terrain']} | {_camera(p)} | "
            f"{main['distance_pct']:.1f} ({lo:.1f}-{hi:.1f}), "
            f"{main['trials']} | {main['paper_distance_pct']} | {main['success_rate']:.2f} | "
            f"{curriculum_state(p.get('train_curriculum'))} | {p['env_steps']:,} | "
            f"{p['train_wall_s'] / 60:.1f} min | {_cards(p)} | {pic} |")
    return "\n".join(lines)


def update_readme(readme: pathlib.Path, table: str) -> bool:
    """Rewrite the block between the README's policy markers; False if it has none."""
    if not readme.exists():
        return False
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        return False
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    tmp = readme.with_name(f".{readme.name}.tmp-{os.getpid()}")
    tmp.write_text(f"{head}{README_BEGIN}\n{table}\n{README_END}{tail}")
    os.replace(tmp, readme)
    return True


# --------------------------------------------------------------------------------------
# The command line.


def release_compiled() -> None:
    """Drop the compiled training and evaluation functions of the cell just done.

    One cell's programs serve no other (each preset, terrain and seed is its own config), but
    JAX keeps every compiled executable alive: a call over a table's eight flat presets grew
    1.2-1.4 GB per cell on the CPU (tiny runs, 8 envs) and died compiling the eighth on a
    23 GB machine. Cleared between cells it grew 0.13-0.25 GB per cell (RESULTS.md,
    benchmarks/experiments_memory.py).
    """
    import gc

    import jax

    from mjx_biped import evaluation, training

    jax.clear_caches()
    evaluation.clear_env_cache()
    training.clear_policy_cache()
    gc.collect()


def build_parser() -> Any:
    import argparse

    parser = evaluation.argument_parser(
        prog="python -m mjx_biped.experiments",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train and evaluate the rows of the paper's tables; write PAPER.md.",
        epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("tables", nargs="*", metavar="TABLE",
                        help=f"{', '.join(TABLE_NAMES)}, or report (only rewrite PAPER.md), or "
                             "export (copy trained policies to --policies), or variant "
                             "(evaluate --run as --name)")
    parser.add_argument("--terrain", nargs="+", choices=terrain.TERRAINS,
                        default=list(terrain.TERRAINS), help="terrains (default: all five)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    parser.add_argument("--presets", nargs="+", default=None, metavar="PRESET",
                        help="only the tables' rows trained with these presets (default: "
                             "every row), so that one call can take a few cells of a table "
                             "and another call, say a second process on the same GPU, the rest")
    parser.add_argument("--trials", type=evaluation.arg_positive_int, default=PAPER_TRIALS,
                        help=f"evaluation trials per cell (default {PAPER_TRIALS})")
    parser.add_argument("--timesteps", type=evaluation.arg_positive_int, default=None,
                        help="environment steps per training run (default: the config's)")
    parser.add_argument("--num-envs", type=evaluation.arg_positive_int, default=None)
    parser.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                        help="wall-clock per training call (a stopped run resumes next time)")
    parser.add_argument("--results", default="results", help="results folder (default results/)")
    parser.add_argument("--policies", default="policies",
                        help="export: the policies folder (default policies/)")
    parser.add_argument("--readme", default="README.md",
                        help="export: the README whose policy table is rewritten")
    parser.add_argument("--no-frames", action="store_true",
                        help="export: render no walk.png (it needs OpenGL); the old one "
                             "stays if it shows the same parameters")
    parser.add_argument("--run", default=None, metavar="DIR",
                        help="variant: the run directory to evaluate")
    parser.add_argument("--name", default=None, metavar="NAME",
                        help="variant: its name in PAPER.md (lower case, digits, - and _)")
    parser.add_argument("--no-train", action="store_true",
                        help="evaluate the runs that exist, train nothing")
    # For --help only: main takes the KEY=VALUE words out of argv before parsing.
    parser.add_argument("overrides", nargs="*", default=[], metavar="KEY=VALUE",
                        help="TrainConfig overrides for new runs (e.g. ppo.learning_rate=1e-4)")
    return parser


def _trained_camera(kind: str, preset: str, seed: int, overrides: list[str], args: Any) -> str:
    """The camera a training call's run has: its config's, CPU profile included."""
    from mjx_biped import training

    return camera_of(training.resolve_config(kind, overrides, args.num_envs, args.timesteps,
                                             seed, preset))


def main(argv: list[str] | None = None) -> int:
    commit_id()  # pinned before any work (see commit_id)
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    # KEY=VALUE overrides may stand anywhere (even after `--terrain a b`, whose nargs would
    # swallow them): take them out before argparse sees the words.
    overrides = [w for w in argv if "=" in w and not w.startswith("-")]
    args = parser.parse_args([w for w in argv if w not in overrides])
    tables = list(args.tables)
    if not tables:
        parser.error(f"name at least one table: {', '.join(TABLE_NAMES)}, or report")
    layout = Layout(pathlib.Path(args.results))
    if args.time_budget is not None and not args.time_budget > 0:
        parser.error(f"--time-budget must be a number of seconds > 0, got {args.time_budget}")
    try:
        camera = named_camera(overrides)  # None: every camera present (export: depth first)
    except ValueError as e:
        parser.error(str(e))
    if "variant" in tables:
        return _variant_main(parser, args, tables, overrides, layout, argv)
    if args.run is not None or args.name is not None:
        parser.error("--run and --name belong to variant")
    if "export" in tables:
        if tables != ["export"]:
            parser.error("export stands alone: evaluate first (e.g. main --no-train), then "
                         "export")

        def tell(line: str) -> None:
            print(line, file=sys.stderr, flush=True)

        policies = pathlib.Path(args.policies)
        done = [export_policy(layout, kind, args.seeds[0], policies, tell,
                              frames=not args.no_frames, camera=camera)
                for kind in args.terrain]
        readme = pathlib.Path(args.readme)
        if update_readme(readme, policies_table(policies, readme.parent)):
            print(f"rewrote the policy table in {args.readme}")
        return 0 if any(done) else 1
    only_report = tables == ["report"]
    trained: dict[tuple[str, str, int], str] = {}  # (kind, preset, seed) -> its run's camera
    try:
        rows = [] if only_report else rows_with_presets(
            rows_of([t for t in tables if t != "report"]), args.presets)
    except ExperimentError as e:
        parser.error(str(e))
    if not only_report and not args.no_train:
        from mjx_biped import training

        if args.timesteps is not None and any(w.split("=", 1)[0].strip() == "ppo.num_timesteps"
                                              for w in overrides):
            parser.error("--timesteps and ppo.num_timesteps=... both set the run's length; "
                         "give one of them")

        try:  # every override and preset checked before anything trains
            for preset in presets_of(rows):
                training.resolve_config(args.terrain[0], overrides, args.num_envs,
                                        args.timesteps, args.seeds[0], preset)
        except training.UsageError as e:
            parser.error(str(e))
        for kind in args.terrain:  # an existing run would ignore the overrides: refuse
            for seed in args.seeds:
                for preset in presets_of(rows):
                    cam = trained[kind, preset, seed] = _trained_camera(kind, preset, seed,
                                                                        overrides, args)
                    try:
                        differ = config_conflicts(layout, kind, preset, seed, cam, overrides,
                                                  args.num_envs, args.timesteps)
                    except training.UsageError as e:
                        parser.error(str(e))
                    if differ == ["env.depth.enabled"]:
                        other = other_camera(cam)
                        parser.error(f"{layout.run(kind, preset, seed, cam)} holds a {other} "
                                     f"run under a {cam} run's name (a results folder from "
                                     "before the camera was in the name?); rename it to "
                                     f"{layout.run(kind, preset, seed, other).name}, or use "
                                     "another --results")
                    if differ:
                        shown = ", ".join(differ[:4]) + (" ..." if len(differ) > 4 else "")
                        parser.error(f"{layout.run(kind, preset, seed, cam)} exists with other "
                                     f"settings ({shown}); it would resume as saved. Move it "
                                     "away, or use another --results or --seeds")
    command = "python -m mjx_biped.experiments " + " ".join(argv)

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    for kind in args.terrain:
        for seed in args.seeds:
            for preset in presets_of(rows):
                if not args.no_train:
                    cameras = [trained[kind, preset, seed]]
                    train_run(layout, kind, preset, seed, cameras[0], overrides,
                              args.timesteps, args.num_envs, args.time_budget, say)
                else:
                    cameras = [camera] if camera else layout.cameras(kind, preset, seed)
                for cam in cameras:
                    for row in (r for r in rows if r.preset == preset):
                        evaluate_row(layout, kind, row, seed, cam, args.trials, command, say)
                release_compiled()
    print(f"wrote {write_report(layout)}")
    return 0


def _variant_main(parser: Any, args: Any, tables: list[str], overrides: list[str],
                  layout: Layout, argv: list[str]) -> int:
    """`variant --run DIR --name NAME`: every input checked before the evaluation."""
    from mjx_biped import training

    if tables != ["variant"]:
        parser.error("variant stands alone: evaluate one run per call")
    if overrides:
        parser.error("variant evaluates the run as it was trained; drop "
                     + " ".join(overrides))
    if args.run is None or args.name is None:
        parser.error("variant needs --run DIR (the run to evaluate) and --name NAME")
    if not VARIANT_NAME.fullmatch(args.name):
        parser.error(f"--name {args.name!r}: lower-case letters, digits, - and _ only "
                     "(it names a file)")
    run_dir = pathlib.Path(args.run)
    try:
        training.find_checkpoint(run_dir)
        cfg = training.load_config(run_dir / "config.json")
    except evaluation.CheckpointError as e:
        parser.error(f"--run: {e}")
    if len(args.seeds) != 1:
        parser.error("variant evaluates with one seed: give one --seeds value")

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    terrains = set(args.terrain)
    if terrains != set(terrain.TERRAINS) and cfg.env.terrain.kind not in terrains:
        parser.error(f"--run trains {cfg.env.terrain.kind}, not {' '.join(args.terrain)}")
    evaluate_variant(layout, run_dir, args.name, args.seeds[0], args.trials,
                     "python -m mjx_biped.experiments " + " ".join(argv), say)
    print(f"wrote {write_report(layout)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
