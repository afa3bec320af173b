"""Terrain and depth pictures: the render CLI writes real images, and bad input exits 2."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from mjx_biped import config as config_lib
from mjx_biped import render, terrain


def test_terrain_view_shows_the_robot_and_the_terrain():
    frame, grid = render.terrain_view("hurdles", 10, width=160, height=100)
    assert frame.shape == (100, 160, 3)
    assert frame.std() > 10  # not a blank frame
    assert grid.levels.tolist() == [10]
    # the robot (grey-blue geoms), the green walkway and the dark brown pit floor all appear
    rgb = frame.astype(int)
    greenish = (rgb[..., 1] > rgb[..., 0] + 10).mean()
    assert 0.1 < greenish < 0.99
    pit = ((rgb[..., 0] > rgb[..., 1] + 5) & (rgb.sum(-1) < 300)).mean()
    assert 0.2 < pit < 0.9


def test_pit_floor_is_render_only():
    """The render model's pit slab collides with nothing and sits just above the pit depth."""
    import mjx_biped

    env = mjx_biped.make_env("gaps", config_lib.with_overrides(
        config_lib.EnvConfig(), ["depth.enabled=false"]), n_levels=1, n_variants=1, levels=(10,))
    model = render.tile_model(env, 0)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, render.PIT_GEOM)
    assert g >= 0 and model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
    top = model.geom_pos[g, 2] + model.geom_size[g, 2]
    assert np.isclose(top, terrain.PIT_DEPTH + render.PIT_FLOOR_LIFT)
    assert mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM, render.PIT_GEOM) == -1


def test_terrain_cli_writes_a_png(tmp_path):
    out = tmp_path / "stairs.png"
    assert render.main(["terrain", "--terrain", "stairs", "--difficulty", "3", "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically, nothing left behind


def test_terrain_cli_bad_input_exits_2(tmp_path, capsys):
    cases = ((["--terrain", "lava", "-o", str(tmp_path / "x.png")], "invalid choice"),
             (["--terrain", "gaps", "--difficulty", "13", "-o", str(tmp_path / "x.png")],
              "1..12"),
             (["--terrain", "gaps", "-o", str(tmp_path / "no" / "x.png")], "does not exist"))
    # The first through `python -m mjx_biped.render` itself, the rest in this process (the
    # same main, without 3 s of imports each).
    proc = subprocess.run([sys.executable, "-m", "mjx_biped.render", "terrain", *cases[0][0]],
                          check=False, capture_output=True, text=True)
    assert proc.returncode == 2
    assert cases[0][1] in proc.stderr and "Traceback" not in proc.stderr
    for args, words in cases[1:]:
        with pytest.raises(SystemExit) as exit_info:
            render.main(["terrain", *args])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2
        assert words in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


# ---- depth pictures: one stairs env and its compiled guided walk, shared by the tests below
# (render.depth_env caches the env, and the env's jitted reset/advance/render with it).
DEPTH_ARGS = ("stairs", 3)


@pytest.fixture(scope="module")
def walk() -> render.DepthMoments:
    return render.depth_rollout(render.depth_env(*DEPTH_ARGS), (0.05, 0.5, 1.0), width=64,
                                height=48)


def test_depth_rollout_walks_and_sees(walk):
    env = render.depth_env(*DEPTH_ARGS)
    d = env.cfg.depth
    assert walk.depth.shape == (3, d.height, d.width) == (3, 48, 48)
    assert walk.depth.min() >= 0.0 and walk.depth.max() <= 1.0
    # the images change as the guide carries the robot along: legs swing, steps come closer
    assert np.abs(np.diff(walk.depth, axis=0)).max(axis=(1, 2)).min() > 0.05
    assert walk.frames.shape == (3, 48, 64, 3) and walk.frames.dtype == np.uint8
    assert walk.frames.std() > 10
    np.testing.assert_allclose(walk.times, [0.05, 0.5, 1.0], atol=1 / 120)
    assert np.all(np.diff(walk.progress) > 0.2) and not walk.ended.any()
    # the robot's own legs are in view: the bottom rows hold pixels nearer than the ground
    assert walk.depth[:, -8:].min() < 0.25
    # and its feet (outlined in the picture) once it walks
    assert walk.feet.shape == walk.depth.shape and walk.feet.dtype == bool
    assert walk.feet[1:].any(axis=(1, 2)).all()


def test_depth_cli_writes_a_png(tmp_path, walk):
    out = tmp_path / "depth.png"
    args = ["depth", "--terrain", DEPTH_ARGS[0], "--difficulty", str(DEPTH_ARGS[1]),
            "--moments", "2", "-o", str(out)]
    assert render.main(args) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert not list(tmp_path.glob(".*tmp*"))


@pytest.mark.parametrize("bad, words", [(["--difficulty", "0"], "1..12"),
                                        (["--difficulty", "13"], "1..12"),
                                        (["--moments", "0"], "positive integer")])
def test_depth_cli_bad_input_exits_2(tmp_path, capsys, bad, words):
    with pytest.raises(SystemExit) as e:
        render.main(["depth", "--terrain", "gaps", *bad, "-o", str(tmp_path / "x.png")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
