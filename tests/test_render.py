"""Terrain pictures: the render CLI writes a real image, and bad input exits 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from mjx_biped import render


def test_terrain_view_shows_the_robot_and_the_terrain():
    frame, grid = render.terrain_view("hurdles", 10, width=160, height=100)
    assert frame.shape == (100, 160, 3)
    assert frame.std() > 10  # not a blank frame
    assert grid.levels.tolist() == [10]
    # the robot (grey-blue geoms) and the green terrain both appear
    greenish = (frame[..., 1] > frame[..., 0] + 10).mean()
    assert 0.1 < greenish < 0.99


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
