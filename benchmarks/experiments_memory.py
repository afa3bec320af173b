"""How one experiments process's memory grows over the cells it trains (resident set after
each cell), with the compiled programs released between cells (the default) or kept.

Tiny cells (8 envs, 3,200 steps, blind flat), so it measures what the programs and
caches keep, not a run's batch:

    python benchmarks/experiments_memory.py --presets no-curriculum no-stage-2 no-stage-1 \
        [--keep-compiled] --json out.json
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # throughput.run_meta / write_json

from mjx_biped import experiments  # noqa: E402

TINY = ["ppo.num_envs=8", "ppo.batch_size=8", "ppo.num_minibatches=4", "ppo.num_timesteps=3000",
        "num_evals=2", "eval_trials=4", "env.depth.enabled=false",
        "env.path_obs.lookahead=0,0.5,1"]


def resident_mb() -> float:
    """This process's resident set now (Linux /proc), in MB."""
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    rows = experiments.rows_of(["ablations", "perturbations"])
    parser.add_argument("--presets", nargs="+", choices=experiments.presets_of(rows),
                        default=["no-curriculum", "no-stage-2", "no-stage-1"])
    parser.add_argument("--keep-compiled", action="store_true",
                        help="do not release the compiled programs between cells (as before)")
    parser.add_argument("--json", default=None, metavar="OUT.json")
    return parser


def main(argv: list[str] | None = None) -> int:
    import throughput

    parser = build_parser()
    args = parser.parse_args(argv)
    if not pathlib.Path("/proc/self/status").exists():
        parser.error("the resident set is read from /proc/self/status: Linux only")
    if args.keep_compiled:
        experiments.release_compiled = lambda: None
    rows = []
    with tempfile.TemporaryDirectory() as results:
        for preset in args.presets:
            experiments.main(["ablations", "perturbations", "--terrain", "flat", "--presets",
                              preset, "--results", results, "--trials", "2", *TINY])
            rows.append({"preset": preset, "resident_mb": round(resident_mb())})
            print(f"after {preset}: {rows[-1]['resident_mb']} MB resident", flush=True)
            if args.json:
                throughput.write_json(args.json, {"meta": {**throughput.run_meta(),
                                                           "keep_compiled": args.keep_compiled},
                                                  "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
