"""benchmarks/push_impulse.py: the base's velocity change from one perturbation push."""

from __future__ import annotations

import json
import pathlib
import sys

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import push_impulse  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

# One free box: 2 kg, principal inertia (0.2, 0.3, 0.4) kg m^2, no gravity, nothing to touch.
BOX = """<mujoco><option gravity="0 0 0"/><worldbody><body name="box" pos="0 0 1">
<freejoint/><geom type="box" size="0.1 0.1 0.1" contype="0" conaffinity="0"/>
<inertial pos="0 0 0" mass="2" diaginertia="0.2 0.3 0.4"/></body></worldbody></mujoco>"""


@pytest.fixture(scope="module")
def box() -> tuple[mujoco.MjModel, np.ndarray, int]:
    model = mujoco.MjModel.from_xml_string(BOX)
    return model, model.qpos0.copy(), model.body("box").id


def test_a_free_body_takes_impulse_over_mass_and_inertia(box) -> None:
    model, qpos, body = box
    dt = 0.01
    response = push_impulse.impulse_response(model, qpos, body, dt)
    expected = np.diag([dt / 2, dt / 2, dt / 2, dt / 0.2, dt / 0.3, dt / 0.4])
    np.testing.assert_allclose(response, expected, atol=1e-9)
    # Linear in the duration.
    np.testing.assert_allclose(push_impulse.impulse_response(model, qpos, body, 2 * dt),
                               2 * expected, atol=1e-9)


def test_draw_stats_scale_with_p_and_forces_alone_do_not_turn_a_box(box) -> None:
    model, qpos, body = box
    response = push_impulse.impulse_response(model, qpos, body, 0.01)
    small = push_impulse.draw_stats(response, 50.0, 2000, seed=3)
    large = push_impulse.draw_stats(response, 1000.0, 2000, seed=3)
    for key in small:
        assert large[key] == pytest.approx(20 * small[key])
    forces = push_impulse.draw_stats(response, 1000.0, 2000, seed=3, torques=False)
    assert forces["dw_mean"] == 0.0 and forces["dv_mean"] == pytest.approx(large["dv_mean"])
    # |U(-p, p)^3| has mean about 0.96 p: dv = that x dt / m.
    assert forces["dv_mean"] == pytest.approx(0.96 * 1000 * 0.01 / 2, rel=0.03)


def test_the_biped_at_1000_is_turned_by_the_torques_not_the_forces(tmp_path) -> None:
    out = tmp_path / "push.json"
    assert push_impulse.main(["--magnitude", "1000", "--draws", "2000", "--json",
                              str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["meta"]["duration_s"] == pytest.approx(1 / 120)
    rows = data["rows"]
    axis = {r["axis"]: r for r in rows if r["kind"] == "axis"}
    draws = {r["torques"]: r for r in rows if r["kind"] == "draws"}
    # A 42 kg robot: 1000 N for 8.3 ms is a few tenths of a m/s; 1000 N m about the
    # vertical spins its thin body at more than 10 rad/s.
    assert 0.15 < axis["fx"]["dv_norm"] < 0.5 and axis["tz"]["dw_norm"] > 10
    assert draws[True]["dw_mean"] > 10 * draws[False]["dw_mean"]
    assert draws[False]["dw_mean"] < 1.0


BAD_INPUT = [(["--magnitude", "0"], ["--magnitude", "> 0"]),
             (["perturb.nope=1"], ["perturb.nope", "duration_steps"]),
             (["--draws", "0"], ["--draws"])]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_a_usage_error(tmp_path, args, words, as_script, capsys) -> None:
    out = tmp_path / "x.json"
    assert_benchmark_usage_error("push_impulse.py", args + ["--json", str(out)], words,
                                 [out], None if as_script else capsys)
