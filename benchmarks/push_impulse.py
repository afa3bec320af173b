"""How hard one push hits: the base's velocity change from one perturbation impulse.

Stage 3 and the paper's +-1000 N test push the base with a wrench whose six components are
each drawn from U(-p, p): forces in N and torques in N m with the same p, held for
`perturb.duration_steps` control steps (guide.perturb_step). This script prints what one
such push does to the robot in its spawn pose when nothing else acts (no ground, no
actuators): the change of the base's linear velocity (at its centre of mass) and angular
velocity, per wrench axis at full magnitude p, and over random draws with the torques and
without them. With the feet on the ground the contacts take part of it; this is the bound
the legs must undo. Deterministic (the draws from a fixed seed); no simulation, no timing.

    python benchmarks/push_impulse.py --magnitude 50 400 1000 --json out.json
"""

from __future__ import annotations

import pathlib
import sys

import mujoco
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import evaluation  # noqa: E402

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


def impulse_response(model: mujoco.MjModel, qpos: np.ndarray, body: int,
                     duration: float) -> np.ndarray:
    """(6, 6): row k is the change of `body`'s (linear velocity at its centre of mass,
    angular velocity), world frame, from a unit wrench component k (world-frame force at
    that centre of mass, then torque, as `xfrc_applied` takes them) held `duration` s on a
    model at rest at `qpos` with nothing else acting: M^-1 J^T w dt (the impulse's effect
    before anything else has moved)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    jac_lin, jac_ang = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacBodyCom(model, data, jac_lin, jac_ang, body)
    jac = np.vstack([jac_lin, jac_ang])  # wrench (6,) -> generalised force: jac.T @ w
    dqvel = np.linalg.solve(mass, jac.T) * duration  # (nv, 6): one column per unit axis
    return (jac @ dqvel).T


def draw_stats(response: np.ndarray, magnitude: float, n: int, seed: int,
               torques: bool = True) -> dict:
    """Mean and 95th percentile of |dv| (m/s) and |dw| (rad/s) over `n` pushes whose six
    components are drawn from U(-p, p) (the torques zeroed when `torques` is False)."""
    rng = np.random.default_rng(seed)
    wrench = rng.uniform(-magnitude, magnitude, size=(n, 6))
    if not torques:
        wrench[:, 3:] = 0.0
    change = wrench @ response
    dv, dw = np.linalg.norm(change[:, :3], axis=1), np.linalg.norm(change[:, 3:], axis=1)
    return {"dv_mean": float(dv.mean()), "dv_p95": float(np.percentile(dv, 95)),
            "dw_mean": float(dw.mean()), "dw_p95": float(np.percentile(dw, 95))}


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = evaluation.argument_parser(prog="push_impulse.py",
                                        description=__doc__.split("\n")[0])
    parser.add_argument("--magnitude", type=float, nargs="+", default=[50.0, 400.0, 1000.0],
                        metavar="P", help="push magnitudes p (N on forces, N m on torques)")
    parser.add_argument("--draws", type=evaluation.arg_positive_int, default=100_000,
                        help="random pushes per magnitude for the mean and 95th percentile")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                        help="EnvConfig settings (perturb.duration_steps=2, sim.control_hz=...)")
    args = parser.parse_args(argv)
    bad = [p for p in args.magnitude if not (np.isfinite(p) and p > 0)]
    if bad:
        parser.error(f"--magnitude takes pushes > 0 N, got {bad[0]}")
    import mjx_biped
    from mjx_biped import config as config_lib

    try:
        cfg = config_lib.with_overrides(config_lib.EnvConfig(), args.overrides)
        env = mjx_biped.make_env("flat", cfg)
    except ValueError as e:
        parser.error(str(e))
    cfg = env.cfg
    duration = cfg.perturb.duration_steps / cfg.sim.control_hz
    qpos = np.zeros(env.mj_model.nq)
    r = env.robot
    qpos[r.root_qpos: r.root_qpos + 7] = [0.0, 0.0, env.nominal_height, 1.0, 0.0, 0.0, 0.0]
    qpos[r.joint_qpos] = np.asarray(env.trajectory[0])
    response = impulse_response(env.mj_model, qpos, r.base_body, duration)
    meta, rows = run_meta(), []
    print(f"robot {r.mass:.1f} kg; a push lasts {cfg.perturb.duration_steps} control step(s) "
          f"= {duration * 1e3:.1f} ms; free robot in its spawn pose, nothing else acting")
    print(f"{'p':>6} {'axis':>4} {'|dv| m/s':>9} {'|dw| rad/s':>10}   (one axis at +p)")
    for p in args.magnitude:
        for k, axis in enumerate(AXES):
            change = response[k] * p
            row = {"kind": "axis", "magnitude": p, "axis": axis,
                   "dv": change[:3].tolist(), "dw": change[3:].tolist(),
                   "dv_norm": float(np.linalg.norm(change[:3])),
                   "dw_norm": float(np.linalg.norm(change[3:]))}
            rows.append(row)
            print(f"{p:6.0f} {axis:>4} {row['dv_norm']:9.3f} {row['dw_norm']:10.3f}")
    print(f"\nover {args.draws:,} random pushes, each component from U(-p, p):")
    print(f"{'p':>6} {'torques':>7} {'|dv| mean':>9} {'p95':>6} {'|dw| mean':>9} {'p95':>6}")
    for p in args.magnitude:
        for torques in (True, False):
            stats = draw_stats(response, p, args.draws, args.seed, torques)
            rows.append({"kind": "draws", "magnitude": p, "torques": torques,
                         "draws": args.draws, **stats})
            print(f"{p:6.0f} {'on' if torques else 'off':>7} {stats['dv_mean']:9.3f} "
                  f"{stats['dv_p95']:6.3f} {stats['dw_mean']:9.3f} {stats['dw_p95']:6.3f}")
    if args.json:
        write_rows(args.json, {**meta, "duration_s": duration, "mass_kg": r.mass}, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
