"""The default depth camera sees both feet and the terrain two steps ahead on a guided walk.

A few moments of benchmarks/depth_coverage.py's measurement (the full one, every 20 Hz
image of the walk, is in the DepthConfig docstring and benchmarks/RESULTS.md).
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

import numpy as np
import pytest

from mjx_biped import render

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import depth_coverage  # noqa: E402

TIMES = (0.6, 0.9, 1.2, 1.5, 1.8, 2.1, 2.4)  # s into the guided walk on flat d1


@pytest.fixture(scope="module")
def walk():
    env = render.depth_env("flat", 1)
    return env, depth_coverage.walk_moments(env, TIMES)


def test_default_camera_sees_both_feet_and_two_steps_ahead(walk):
    env, moments = walk
    cov = depth_coverage.measure(env, moments)
    assert len(cov.times) == len(TIMES)
    assert cov.feet.all(), f"foot pixels per moment: {cov.foot_pixels.tolist()}"
    assert cov.reach.min() >= depth_coverage.AHEAD, cov.reach
    # the feet are behind the base in this walk: the view has to reach back to them
    assert cov.foot_ahead.min() < -0.3


def test_old_camera_missed_a_foot(walk):
    """The measurement tells cameras apart: 65 deg down with 100 deg lost the rear foot."""
    env, moments = walk
    old = dataclasses.replace(env.cfg.depth, pitch_deg=65.0, vfov_deg=100.0)
    assert not depth_coverage.measure(env, moments, old).feet.all()


def test_ray_march_hits_agree_with_mj_ray(walk):
    """What the measurement counts (march for the terrain, mj_multiRay for the robot) is what
    plain MuJoCo's ray caster sees for every ray (terrain included)."""
    env, moments = walk
    cfg = env.cfg.depth
    for m in moments[:2]:
        _, _, geom, dist = depth_coverage.moment_hits(env, m, cfg)
        _, _, ref_geom, ref_dist = depth_coverage.moment_hits(env, m, cfg, reference=True)
        assert np.mean(geom == ref_geom) > 0.99
        both = np.isfinite(dist) & np.isfinite(ref_dist)
        assert np.mean(np.abs(dist[both] - ref_dist[both]) < 0.01) > 0.99
