"""How far a robot that cannot see the path gets by walking straight: the blind ceiling.

A blind policy (no depth camera, no `env.path_obs`) has nothing in its state that says where
a curved path bends or which way. Walking perfectly straight along its spawn heading, its
base leaves the walking surface at the first bend; this script measures where, as the
percentage of the path length that the evaluation reports, for each layout and difficulty
over `--variants` terrain samples. Deterministic geometry (no simulation, no timing).

    python benchmarks/blind_ceiling.py --terrain flat --difficulty 1 5 8 10 12 --json out.json
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_rows

from mjx_biped import evaluation, terrain  # noqa: E402

STEP = 0.01  # m between the points tested along the straight line


def straight_line_pct(grid: terrain.TerrainGrid, level: int, variant: int) -> float:
    """Percent of the path length at which the straight line from the spawn (along its yaw)
    first leaves the walking surface (100 where it reaches the path's end first)."""
    x0, y0, yaw = (float(v) for v in grid.spawn[level, variant])
    n = int(grid.path_n[level, variant])
    path = grid.path[level, variant][:n]
    length = float(grid.path_length[level, variant])
    s = np.arange(0.0, 2.0 * length, STEP)
    xy = np.stack([x0 + s * np.cos(yaw), y0 + s * np.sin(yaw)], axis=-1)
    off = grid.height_at(xy[:, 0], xy[:, 1]) < terrain.PIT_DEPTH / 2
    progress, _ = terrain.path_progress(path, xy)
    reached = progress >= length - 1e-6
    stop = np.argmax(off | reached)  # the first point either off the surface or at the end
    return 100.0 * min(float(progress[stop]) / length, 1.0)


def main(argv: list[str] | None = None) -> int:
    from throughput import run_meta, write_rows

    parser = evaluation.argument_parser(prog="blind_ceiling.py",
                                        description=__doc__.split("\n")[0])
    parser.add_argument("--terrain", choices=terrain.TERRAINS, nargs="+", default=["flat"])
    parser.add_argument("--difficulty", type=evaluation.arg_difficulty, nargs="+",
                        default=[1, 5, 8, 10, 12])
    parser.add_argument("--layout", choices=("eval", "train"), nargs="+",
                        default=["eval", "train"])
    parser.add_argument("--variants", type=evaluation.arg_positive_int, default=16)
    parser.add_argument("--seed", type=evaluation.arg_seed, default=0)
    parser.add_argument("--json", default=None, help="write the rows here (atomically)")
    args = parser.parse_args(argv)
    meta, rows = run_meta(), []
    print(f"{'terrain':8} {'layout':6} {'d':>3} {'mean %':>7} {'min %':>6} {'max %':>6}")
    for kind in args.terrain:
        for layout in args.layout:
            for d in args.difficulty:
                grid = terrain.build_grid(kind, 1, args.variants, args.seed, layout=layout,
                                          levels=[d])
                pct = np.array([straight_line_pct(grid, 0, v) for v in range(args.variants)])
                rows.append({"terrain": kind, "layout": layout, "difficulty": d,
                             "variants": args.variants, "mean_pct": float(pct.mean()),
                             "min_pct": float(pct.min()), "max_pct": float(pct.max()),
                             "pct": pct.round(2).tolist()})
                print(f"{kind:8} {layout:6} {d:3d} {pct.mean():7.1f} {pct.min():6.1f} "
                      f"{pct.max():6.1f}", flush=True)
                if args.json:
                    write_rows(args.json, meta, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
