"""Walk parameter files from perturbed initial states, as tests/test_walk.py does.

For each file, time step and evaluation path: n walkers whose initial-condition
parameters are moved by ``offset`` of their ranges (``population.replica_offsets``,
the shipped gait's test uses n 8, offset 0.01, seed 7), walked 20 s in one batch
(on an incline with --slope, rise over run).
Prints how many walk the whole time and how many pass the paper's steady test, and
appends one JSON line per (file, dt, path) to --out.

    python experiments/human_gait/perturbed_starts.py FILE [FILE ...] \
        --dt 0.0005 0.00025 --kernels auto off --out results/perturbed.jsonl

The model options come from each file's [sim_options] table.
"""

import argparse
import sys
import time

from check_gait import append_row  # this folder's row writer


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="+")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.0005])
    ap.add_argument("--kernels", nargs="+", default=["auto", "off"],
                    help="step kernels (auto: the C kernel on a CPU; off: the XLA step)")
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--offset", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--slope", type=float, default=0.0,
                    help="walk on an incline of this rise over run (+ uphill)")
    ap.add_argument("--out", default=None, help="JSON lines file")
    args = ap.parse_args(argv)
    import math

    import numpy as np

    from reflex_mjx import api, params, population, sim

    table = params.default_table()
    off = population.replica_offsets(table, args.n, args.offset, seed=args.seed)
    phys = sim.default_phys(slope=math.atan(args.slope))
    for path in args.params:
        pop = np.clip(params.load(path)[None] + off, table.lo, table.hi)
        opts = params.load_sim_options(path)
        for dt in args.dt:
            cfg = sim.with_options(sim.SimConfig(), pipeline="fused", dt=dt, **opts)
            for k in args.kernels:
                t0 = time.time()
                out = api.simulate_batch(pop, duration=args.duration, cfg=cfg, phys=phys,
                                         step_kernel=k)
                fell = np.asarray(out["fell"]).astype(bool)
                steady = np.asarray(out["steady"]).astype(bool)
                row = {"params": path, "dt": dt, "kernel": k, "n": args.n,
                       "offset": args.offset, "seed": args.seed, "slope": args.slope,
                       "walk": int(np.sum(~fell)), "steady": int(np.sum(steady & ~fell)),
                       "t_walk": [round(float(t), 2) for t in np.asarray(out["t_walk"])],
                       "wall_s": round(time.time() - t0, 1)}
                print(f"{path} dt {dt} {k}: {row['walk']}/{args.n} walk, "
                      f"{row['steady']}/{args.n} steady, t_walk {row['t_walk']} "
                      f"({row['wall_s']:.0f} s)", flush=True)
                append_row(args.out, row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
