"""Terrain pictures: the render CLI writes a real image, and bad input exits 2."""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np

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


def test_terrain_cli_bad_input_exits_2(tmp_path):
    for args, words in ((["--terrain", "lava", "-o", str(tmp_path / "x.png")], "invalid choice"),
                        (["--terrain", "gaps", "--difficulty", "13", "-o",
                          str(tmp_path / "x.png")], "1..12"),
                        (["--terrain", "gaps", "-o", str(tmp_path / "no" / "x.png")],
                         "does not exist")):
        proc = subprocess.run([sys.executable, "-m", "mjx_biped.render", "terrain", *args],
                              capture_output=True, text=True)
        assert proc.returncode == 2
        assert words in proc.stderr and "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir())
