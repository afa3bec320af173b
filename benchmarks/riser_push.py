"""A sole sphere pushed into a stair riser: does the heightfield stop it, in MuJoCo and in MJX?

The stairs policies' soles end up 7-10 cm under the treads (RESULTS.md, "Legs inside the
terrain"). This isolates the contact: one free sphere of the sole's radius and friction, of
`--mass` kg, rests on the lower tread of a heightfield with one riser of `--riser` m (the
d10 stairs' 17 cm by default) rising over one cell (`terrain.CELL`), the way the terrain
generator writes a stair. A constant horizontal force pushes it at the riser for `--seconds`;
each engine (plain MuJoCo's `mj_step`, MJX's `mjx.step`) reports how far past the riser's top
edge the sphere's centre got (> 0: it went through the riser into the upper step) and where
it ended above the upper tread (> 0: on top of it, < 0: inside or under it), for each
contact time constant (solref[0]) in `--timeconst`. Physics options are the env's
(SimConfig: timestep, Newton iterations, line search); gravity on.

Then the contact each engine makes with a sphere already through the riser (centre just
past the top edge, 8 cm under the upper tread): its distance and normal. MJX's heightfield
collision keeps only the deepest prism contacts and turns any normal without an upward part
into the prism's top-face normal (its guard against "cracks"), so a sphere inside a step is
pushed up, out of the tread, where MuJoCo pushes it sideways.

    python benchmarks/riser_push.py --force 20 50 100 200 --timeconst 0.02 0.01 0.005
"""

from __future__ import annotations

import functools
import math
import pathlib
import sys

import mujoco
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta
REPO = HERE.parent

from mjx_biped import evaluation, terrain  # noqa: E402
from mjx_biped.config import SimConfig  # noqa: E402
from mjx_biped.robot import resolve  # noqa: E402

NCOL = 60  # heightfield columns: the riser at the middle, 0.6 m of tread either side
NROW = 5


def sole_geom() -> tuple[float, str]:
    """The robot's sole sphere radius (m) and friction, from the MJCF itself."""
    model = mujoco.MjModel.from_xml_path(str(REPO / "models/mjcf/scene.xml"))
    r = resolve(model)
    g = int(r.sole_geoms[0])
    return r.sole_radius, " ".join(f"{x:g}" for x in model.geom_friction[g])


def push_model(riser: float, timeconst: float, mass: float, radius: float = 0.0
               ) -> tuple[mujoco.MjModel, float]:
    """The one-riser heightfield and a free sole sphere (of the sole's radius unless
    `radius` > 0); the x of the riser's top edge."""
    sim = SimConfig()
    sole_radius, friction = sole_geom()
    radius = radius or sole_radius
    cell = terrain.CELL
    half = cell * (NCOL - 1) / 2
    xml = f"""<mujoco>
  <option timestep="{sim.timestep}" iterations="{sim.solver_iterations}"
          ls_iterations="{sim.ls_iterations}" solver="Newton" cone="pyramidal"/>
  <asset><hfield name="h" nrow="{NROW}" ncol="{NCOL}" size="{half} {cell * (NROW - 1) / 2}
          {riser} 0.1"/></asset>
  <worldbody>
    <geom type="hfield" hfield="h" solref="{timeconst} 1" friction="{friction}"/>
    <body pos="0 0 0.5"><freejoint/>
      <geom type="sphere" size="{radius}" mass="{mass}" solref="{timeconst} 1"
            friction="{friction}"/></body>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    heights = np.zeros((NROW, NCOL))
    heights[:, NCOL // 2:] = 1.0  # the riser rises over the cell before column NCOL // 2
    model.hfield_data[:] = heights.ravel()
    return model, -half + cell * (NCOL // 2)


def push(riser: float, timeconst: float, mass: float, force: float, seconds: float,
         engine: str, radius: float = 0.0) -> dict:
    """One push: the furthest the centre got past the riser's top edge and its end height
    above the upper tread (cm)."""
    model, edge = push_model(riser, timeconst, mass, radius)
    radius = float(model.geom_size[1, 0])
    data = mujoco.MjData(model)
    # At rest on the lower tread, 3 cm short of touching the riser's foot.
    data.qpos[:3] = [edge - terrain.CELL - radius - 0.03, 0.0, radius]
    data.xfrc_applied[1, 0] = force
    steps = int(round(seconds / model.opt.timestep))
    if engine == "mujoco":
        xyz = np.empty((steps, 3))
        for t in range(steps):
            mujoco.mj_step(model, data)
            xyz[t] = data.qpos[:3]
    else:
        from mujoco import mjx

        rollout = _mjx_rollout_fn(riser, timeconst, mass, steps, radius)
        xyz = np.asarray(rollout(mjx.put_data(model, data)))
    return {"past_edge_cm": round(100 * float(xyz[:, 0].max() - edge), 2),
            "end_above_tread_cm": round(100 * float(xyz[-1, 2] - radius - riser), 2),
            "through": bool(xyz[:, 0].max() > edge)}


@functools.cache
def _mjx_rollout_fn(riser: float, timeconst: float, mass: float, steps: int,  # noqa: ANN202
                    radius: float):
    """The jitted MJX rollout of one model: the force and start are in the data, its
    argument, so each (model, steps) compiles once for all the forces."""
    import jax
    from mujoco import mjx

    mx = mjx.put_model(push_model(riser, timeconst, mass, radius)[0])

    def rollout(dx):  # noqa: ANN001, ANN202
        def body(d, _):  # noqa: ANN001, ANN202
            d = mjx.step(mx, d)
            return d, d.qpos[:3]
        return jax.lax.scan(body, dx, None, length=steps)[1]
    return jax.jit(rollout)


def inside_contact(riser: float, timeconst: float, engine: str) -> list[dict]:
    """The contacts of a sphere whose centre is 0.15 cm past the top edge, 8 cm under the
    upper tread: distance (cm) and normal of each."""
    model, edge = push_model(riser, timeconst, 1.0)
    data = mujoco.MjData(model)
    data.qpos[:3] = [edge + 0.0015, 0.0, riser - 0.08]
    if engine == "mujoco":
        mujoco.mj_forward(model, data)
        return [{"dist_cm": round(100 * float(c.dist), 2),
                 "normal": np.round(c.frame[:3], 3).tolist()} for c in data.contact[:data.ncon]]
    import jax
    from mujoco import mjx

    d = jax.jit(mjx.forward)(mjx.put_model(model), mjx.put_data(model, data))
    c = d._impl.contact if hasattr(d, "_impl") else d.contact
    dist, frame = np.asarray(c.dist), np.asarray(c.frame).reshape(-1, 3, 3)
    return [{"dist_cm": round(100 * float(x), 2), "normal": np.round(f[0], 3).tolist()}
            for x, f in zip(dist, frame) if x < 0]


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_json

    parser = evaluation.argument_parser(prog="riser_push.py", description=__doc__.split("\n")[0])
    parser.add_argument("--force", type=evaluation.arg_newtons, nargs="+",
                        default=[20.0, 50.0, 100.0, 200.0], help="N, horizontal, constant")
    parser.add_argument("--timeconst", type=_arg_timeconst, nargs="+",
                        default=[0.02, 0.01, 0.005], help="s, contact solref[0]")
    parser.add_argument("--mass", type=_arg_positive, default=1.0, help="kg")
    parser.add_argument("--riser", type=_arg_positive, default=terrain.artifact_size("stairs", 10),
                        help="m (default: the d10 stairs' riser)")
    parser.add_argument("--seconds", type=_arg_positive, default=0.5)
    parser.add_argument("--radius", type=_arg_positive, nargs="+", default=None,
                        help="m, sphere radii to push (default: the sole's)")
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    args = parser.parse_args(argv)
    if args.json and not pathlib.Path(args.json).absolute().parent.is_dir():
        parser.error(f"--json: folder {pathlib.Path(args.json).absolute().parent} does not exist")
    out: dict = {"meta": run_meta(), "mass_kg": args.mass, "riser_m": args.riser,
                 "cell_m": terrain.CELL, "seconds": args.seconds, "pushes": [], "inside": {}}
    print(f"sphere of {args.mass:g} kg, riser {100 * args.riser:.1f} cm over one "
          f"{100 * terrain.CELL:g} cm cell, pushed {args.seconds:g} s")
    print(f"{'timeconst':>9} {'force N':>8} | {'mujoco: past edge, end above tread (cm)':>40} | "
          f"{'mjx: past edge, end above tread (cm)':>38}")
    radii = args.radius or [sole_geom()[0]]
    for radius in radii:
        if len(radii) > 1 or args.radius:
            print(f"sphere radius {100 * radius:g} cm")
        for tc in args.timeconst:
            for force in args.force:
                row = {"radius": radius, "timeconst": tc, "force": force}
                for engine in ("mujoco", "mjx"):
                    row[engine] = push(args.riser, tc, args.mass, force, args.seconds, engine,
                                       radius)
                out["pushes"].append(row)
                cells = [f"{row[e]['past_edge_cm']:8.2f} {row[e]['end_above_tread_cm']:8.2f} "
                         f"{'THROUGH' if row[e]['through'] else 'stopped':>8}"
                         for e in ("mujoco", "mjx")]
                print(f"{tc:9.3f} {force:8.0f} | {cells[0]:>40} | {cells[1]:>38}", flush=True)
    tc = args.timeconst[0]
    for engine in ("mujoco", "mjx"):
        out["inside"][engine] = inside_contact(args.riser, tc, engine)
        deepest = min(out["inside"][engine], key=lambda c: c["dist_cm"], default=None)
        print(f"through the riser, {engine}: {len(out['inside'][engine])} contacts, deepest "
              f"{deepest['dist_cm'] if deepest else 'none'} cm, its normal "
              f"{deepest['normal'] if deepest else '-'}")
    if args.json:
        write_json(args.json, out)
    return 0


def _arg_positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    return evaluation.arg_checked(text, float, lambda v: 0 < v < math.inf, "a number > 0")


def _arg_timeconst(text: str) -> float:
    """argparse type: a contact time constant, s; MuJoCo wants at least two timesteps."""
    floor = 2 * SimConfig().timestep
    return evaluation.arg_checked(text, float, lambda v: floor <= v < math.inf,
                                   f"a time constant in s >= {floor:.4f} (2 timesteps)")


if __name__ == "__main__":
    sys.exit(main())
