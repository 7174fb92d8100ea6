"""Walk one gait with one parameter set to each of several values, at each time step.

All values are one batched call per --dt (the C step kernel where a compiler is found:
a walker's outcome there does not depend on its batch, so each row is the walker alone
on that kernel). Prints, and writes as JSON lines, whether each walker fell or walked
steadily, how long it walked, its whole-walk speed (speed_mps), eq. 6's v_avg and CoT
(the batch summaries hold no stride speed; check_gait.py gives it).

    python experiments/speeds/param_sweep.py experiments/speeds/walk_0p8_candidate.toml \
        --param v_x0 --values 0.8 0.9 1.0 1.1 --out /tmp/vx0.jsonl
"""

import argparse
import json
import sys

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--param", required=True, help="parameter name (params table)")
    ap.add_argument("--values", type=float, nargs="+", required=True,
                    help="values in the parameter's own unit (SI, radians)")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.0005, 0.00025])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--step-kernel", default="auto")
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                    help="model option for every row, after the file's [sim_options]")
    ap.add_argument("--out", default=None, help="JSON lines file (appended)")
    args = ap.parse_args(argv)
    if args.duration <= 0 or any(d <= 0 for d in args.dt):
        ap.error("--duration and --dt must be positive")

    from reflex_mjx import api, cli, params, sim

    table = params.default_table()
    if args.param not in table.names:
        ap.error(f"unknown parameter {args.param!r}; known: {', '.join(table.names)}")
    i = table.names.index(args.param)
    lo, hi = float(table.lo[i]), float(table.hi[i])
    bad = [v for v in args.values if not lo <= v <= hi]
    if bad:
        ap.error(f"{args.param} values {bad} are outside its bounds [{lo:g}, {hi:g}]")
    base = np.asarray(params.load(args.params), np.float64)
    vecs = np.repeat(base[None], len(args.values), axis=0)
    vecs[:, i] = args.values
    opts = cli.file_options(args.params, sets=args.set)
    for dt in args.dt:  # each time step's rows are appended as soon as they exist
        cfg = sim.with_options(sim.SimConfig(), dt=dt, **opts)
        r = api.simulate_batch(vecs, args.duration, cfg, step_kernel=args.step_kernel)
        # one column per summary (speed_mps is (P, 2): its forward part)
        cols = {key: np.asarray(r[key]).reshape(len(vecs), -1)[:, 0]
                for key in ("fell", "steady", "t_walk", "speed_mps", "v_avg", "cot")}
        lines = [json.dumps({"params": args.params, "param": args.param, "value": val,
                             "dt": dt, **({"set": args.set} if args.set else {}),
                             **{key: float(c[k]) for key, c in cols.items()}})
                 for k, val in enumerate(args.values)]
        print("\n".join(lines), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
