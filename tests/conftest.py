"""Shared fixtures: one small env per session and its compiled reset / rollout.

On a CPU, compiling `env.step` costs 15-35 s and the wrapper step more, so every test shares
one env and two compiled functions: `reset_at` and `rollout`, a jitted lax.scan of up to
`MAX_STEPS` control steps whose step count is a traced argument (steps past it are skipped
by lax.cond), so a 1-step check and a 10 s walk reuse one compilation. (test_env.py adds
one compiled wrapper run of its own.) Under pytest-xdist (the README's `-n 2 --dist loadfile`)
"per session" is per worker process: each worker that needs them compiles them once.

The env is the flat terrain at difficulties 1 and 2, two variants each, in the *eval* layout
(seven bends, paths of ~11 m): long enough that the guided robot walks 10 s at 1 m/s without
reaching the end. Everything else is the default config, depth camera included.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Callable

# LLVM optimisation off in every test process and subprocess: the suite is mostly compiling
# (env.step, the wrapper, Brax's epoch) and little running, and on 2 cores this cut
# test_curriculum + test_env + test_depth from 340 s to 274 s. Set before JAX starts its CPU
# backend, which reads XLA_FLAGS once.
NO_LLVM_OPT = "--xla_backend_optimization_level=0"
if NO_LLVM_OPT not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {NO_LLVM_OPT}".strip()

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.envs.base import State

import mjx_biped
from mjx_biped import curriculum
from mjx_biped.env import BipedEnv

MAX_STEPS = 1200  # 10 s at 120 Hz: the longest rollout any test needs
ENV_KW = {"n_levels": 2, "n_variants": 2, "layout": "eval", "seed": 0}


def make_levels(difficulty: int = 1, guide: float = 1.0, perturb: float = 0.0,
                stage: int = 1, streak: int = 0) -> curriculum.Levels:
    """One env's curriculum levels as the env state holds them."""
    return curriculum.Levels(
        difficulty=jnp.int32(difficulty), guide=jnp.float32(guide),
        perturb=jnp.float32(perturb), stage=jnp.int32(stage), streak=jnp.int32(streak))


def stack(trees: list) -> object:
    """Stack unbatched pytrees (states, levels) into one batch."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def with_qpos_qvel(state: State, qpos: np.ndarray | None = None,
                   qvel: np.ndarray | None = None) -> State:
    """`state` with its pipeline_state qpos/qvel replaced (the step recomputes the rest)."""
    data = state.pipeline_state
    if qpos is not None:
        data = data.replace(qpos=jnp.asarray(qpos, jnp.float32))
    if qvel is not None:
        data = data.replace(qvel=jnp.asarray(qvel, jnp.float32))
    return state.replace(pipeline_state=data)


def with_env_info(state: State, **fields: object) -> State:
    """`state` with fields of its `info["env"]` (EnvInfo) replaced."""
    info = state.info["env"].replace(**fields)
    return state.replace(info={**state.info, "env": info})


def _record(env: BipedEnv, s: State) -> dict[str, jax.Array]:
    """What a rollout keeps of each step."""
    d, r, info = s.pipeline_state, env.robot, s.info["env"]
    return {
        "done": s.done,
        "reward": s.reward,
        "metrics": s.metrics,
        "obs": s.obs["state"],
        "obs_finite": jnp.all(jnp.stack([jnp.all(jnp.isfinite(x))
                                         for x in jax.tree_util.tree_leaves(s.obs)])),
        "qpos": d.qpos,
        "qvel": d.qvel,
        "xfrc_base": d.xfrc_applied[r.base_body],
        "perturb_left": info.perturb.steps_left,
        "perturb_wrench": info.perturb.wrench,
        "gait_index": info.gait.index,
        "swing_left": info.gait.swing_left,
        "contact": info.contact,
        "steps": info.steps,
        "truncation": s.info["truncation"],
    }


def make_rollout(env: BipedEnv) -> Callable[[State, jax.Array, int], tuple[State, dict]]:
    """jit(state, action, n) -> (state after n steps, per-step records of MAX_STEPS rows).

    The same `action` is applied every step; rows past `n` repeat the last state. The raw env
    never resets itself, so rows after a `done` continue the finished episode's physics.
    """
    def run(state: State, action: jax.Array, n: jax.Array) -> tuple[State, dict]:
        def body(carry: State, i: jax.Array) -> tuple[State, dict]:
            new = jax.lax.cond(i < n, lambda s: env.step(s, action), lambda s: s, carry)
            return new, _record(env, new)
        return jax.lax.scan(body, state, jnp.arange(MAX_STEPS))

    jitted = jax.jit(run)

    def call(state: State, action: jax.Array | None = None, n: int = MAX_STEPS
             ) -> tuple[State, dict]:
        a = jnp.zeros(env.action_size) if action is None else jnp.asarray(action, jnp.float32)
        final, rec = jitted(state, a, jnp.int32(n))
        rec = jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], rec)
        return final, rec

    return call


def sole_bottoms(model: mujoco.MjModel, qpos: np.ndarray, sole_geoms: np.ndarray) -> np.ndarray:
    """World z of the lowest point of each sole sphere, by plain MuJoCo kinematics."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    return d.geom_xpos[sole_geoms, 2] - model.geom_size[sole_geoms, 0]


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """wxyz quaternion of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                         w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                         w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    qz = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    qy = np.array([np.cos(pitch / 2), 0, np.sin(pitch / 2), 0])
    qx = np.array([np.cos(roll / 2), np.sin(roll / 2), 0, 0])
    return mul(mul(qz, qy), qx)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a wxyz quaternion (plain MuJoCo, independent of the package)."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64) / np.linalg.norm(q))
    return m.reshape(3, 3)


def rz(yaw: float) -> np.ndarray:
    """Rotation about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="session")
def env() -> BipedEnv:
    """The session's one environment (flat, eval layout, levels 1-2, two variants)."""
    return mjx_biped.make_env("flat", **ENV_KW)


@pytest.fixture(scope="session")
def reset_at(env: BipedEnv) -> Callable[[jax.Array, curriculum.Levels], State]:
    """jit(env.reset_at), compiled once."""
    return jax.jit(env.reset_at)


@pytest.fixture(scope="session")
def rollout(env: BipedEnv) -> Callable:
    """The session's compiled rollout (see make_rollout)."""
    return make_rollout(env)


@pytest.fixture(scope="session")
def start(reset_at: Callable) -> State:
    """A fresh episode at d1, full guide, no perturbation."""
    return reset_at(jax.random.PRNGKey(0), make_levels(1, guide=1.0, perturb=0.0))


def fake_checkpoint(directory: pathlib.Path, step: int = 10) -> pathlib.Path:
    """A finished orbax checkpoint in our layout (tiny made-up parameters)."""
    from mjx_biped import config as config_lib
    from mjx_biped import training
    from mjx_biped.config import TrainConfig

    manager = training._manager(directory)
    meta = {"format": training.CHECKPOINT_FORMAT, "step": step,
            "config": config_lib.to_dict(TrainConfig()), "observation_size": {"state": [51]},
            "action_size": 12}
    training.save_checkpoint(manager, step, {"w": np.ones(3, np.float32)},
                             {"difficulty": np.ones(4, np.int32)}, meta)
    manager.close()
    return directory / f"{step:012d}"


def subprocess_env(cache: pathlib.Path, devices: int | None = None) -> dict:
    """The environment of a CPU train.py / eval.py subprocess in the tests.

    LLVM optimisation off (NO_LLVM_OPT, inherited from this process's XLA_FLAGS): a third
    less compile time, and these tiny runs barely execute.
    The persistent cache `cache` serves later subprocesses what earlier ones compiled (Brax's
    epoch holds host callbacks, so JAX cannot cache that part). `devices` emulates that many
    CPU devices; XLA_FLAGS are part of the cache key.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if devices is not None:
        flags += f" --xla_force_host_platform_device_count={devices}"
    return {**os.environ, "JAX_PLATFORMS": "cpu",
            "PYTHONPATH": str(pathlib.Path(__file__).resolve().parent.parent),
            "JAX_COMPILATION_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1",
            "XLA_FLAGS": flags.strip()}


def first_as_script(cases: list[tuple[list[str], list[str]]]
                    ) -> list[tuple[list[str], list[str], bool]]:
    """A bad-input test's (args, words) cases with a third item, as_script: True for the first
    only, the one `assert_benchmark_usage_error` then runs as the real script (capsys None)."""
    return [(args, words, i == 0) for i, (args, words) in enumerate(cases)]


def assert_benchmark_usage_error(script: str, args: list[str], words: list[str],
                                 absent: list[pathlib.Path],
                                 capsys: pytest.CaptureFixture[str] | None = None) -> None:
    """benchmarks/`script` with `args` is a usage error: exit code 2, one stderr line
    (besides MJX's harmless "Failed to import warp" lines) holding every one of `words`, no
    traceback, and none of the `absent` paths written.

    With pytest's `capsys` the script's `main(args)` runs in this process (a few ms: its
    checks come before anything compiles); without it, the real script runs in a CPU
    subprocess (about 3 s of imports on 2 cores), which each script's tests do once
    (`first_as_script`), so the path from `python benchmarks/<script>` to the exit code is
    covered too."""
    import importlib
    import subprocess
    import sys

    repo = pathlib.Path(__file__).resolve().parent.parent
    if capsys is not None:
        if str(repo / "benchmarks") not in sys.path:  # the scripts import their siblings
            sys.path.insert(0, str(repo / "benchmarks"))
        main = importlib.import_module(script.removesuffix(".py")).main
        capsys.readouterr()  # drop what earlier code printed
        with pytest.raises(SystemExit) as exit_info:
            main(args)
        code, err = exit_info.value.code, capsys.readouterr().err
    else:
        proc = subprocess.run([sys.executable, f"benchmarks/{script}", *args], cwd=repo,
                              capture_output=True, text=True,
                              env={**os.environ, "JAX_PLATFORMS": "cpu"})
        code, err = proc.returncode, proc.stderr
    assert code == 2, err
    lines = [x for x in err.strip().splitlines() if "import warp" not in x
             and "import mujoco_warp" not in x]
    assert len(lines) == 1 and all(w in lines[0] for w in words), err
    assert "Traceback" not in err
    assert not [p for p in absent if p.exists()]
